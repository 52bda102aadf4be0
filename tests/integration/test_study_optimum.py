"""``nmtf sweep --optimum``: every point gets its move's coupled time-fuel optimum, which bounds its J from below,
and summary.json the distributions of J/J_opt and T/T_opt."""

from __future__ import annotations

import json

import pytest

from orchestrator import scenario
from orchestrator.study import loop, write

pytest.importorskip("casadi", reason="the optimum needs the 'optimal' extra (CI installs it)")


def test_each_point_is_measured_against_its_moves_optimum(fmus, tmp_path) -> None:
    s = scenario.load("random-200", ["random.moves=2"])
    got = loop.run_sweep(s, tmp_path, fmus, workers=2, optimum=True)
    assert len(got) == 2
    for point in got:
        opt = point["optimum"]
        assert opt["success"] and opt["J_opt"] > 0 and opt["T_opt"] > 0
        assert opt["J_ratio"] >= 1.0 - 1e-3  # nothing beats the optimum of the same problem
        assert opt["J_ratio"] == pytest.approx(point["metrics"]["cost_to_rest"] / opt["J_opt"])
    write.write_study(tmp_path, s, got)
    summary = json.loads((tmp_path / "summary.json").read_text())
    ratios = summary["against_the_optimum"]
    assert ratios["points"] == 2 and ratios["J_ratio"]["count"] == 2
    assert ratios["J_ratio"]["worst"] == max(p["optimum"]["J_ratio"] for p in got)
    again = loop.run_sweep(s, tmp_path, fmus, workers=2)  # without --optimum: another study, run again
    assert all("optimum" not in p for p in again)


def test_the_headline_study_summarises_each_law_as_its_rows_of_the_table_say(fmus, tmp_path) -> None:
    """Issue 29: laws-random-200 (here its first 2 moves) gives per-law summaries whose medians are those of the
    per-law subsets of its table, and per-law CDFs."""
    import csv
    import statistics

    s = scenario.load("laws-random-200", ["random.moves=2"])
    got = loop.run_sweep(s, tmp_path, fmus, workers=2, optimum=True)
    files = write.write_study(tmp_path, s, got)
    summary = json.loads((tmp_path / "summary.json").read_text())
    with (tmp_path / "laws-random-200_table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [g["label"] for g in summary["groups"]] == ["controller.law=nmtf", "controller.law=nmtf+"]
    for g in summary["groups"]:
        mine = [r for r in rows if r["point"].startswith(g["label"] + ",")]
        assert len(mine) == g["points"] == 2
        for column, key in (("J/J_opt", ("against_the_optimum", "J_ratio")), ("J to rest (N m s)",
                                                                             ("metrics", "cost_to_rest"))):
            assert g[key[0]][key[1]]["median"] == pytest.approx(statistics.median(float(r[column]) for r in mine),
                                                                rel=1e-12)
    nmtf, plus = (g["against_the_optimum"]["J_ratio"]["median"] for g in summary["groups"])
    assert plus < nmtf  # NMTF+ is nearer the optimum on these moves
    assert {p.name for p in files} >= {"laws-random-200_cdf.png", "report.html"}
