"""``nmtf sweep --optimum``: every point gets its move's coupled time-fuel optimum, which bounds its J from below,
and summary.json the distributions of J/J_opt and T/T_opt."""

from __future__ import annotations

import json

import pytest

from orchestrator import scenario, study, sweep

pytest.importorskip("casadi", reason="the optimum needs the 'optimal' extra (CI installs it)")


def test_each_point_is_measured_against_its_moves_optimum(fmus, tmp_path) -> None:
    s = scenario.load("random-200", ["random.moves=2"])
    got = sweep.run_sweep(s, tmp_path, fmus, workers=2, optimum=True)
    assert len(got) == 2
    for point in got:
        opt = point["optimum"]
        assert opt["success"] and opt["J_opt"] > 0 and opt["T_opt"] > 0
        assert opt["J_ratio"] >= 1.0 - 1e-3  # nothing beats the optimum of the same problem
        assert opt["J_ratio"] == pytest.approx(point["metrics"]["cost_to_rest"] / opt["J_opt"])
    study.write_study(tmp_path, s, got)
    summary = json.loads((tmp_path / "summary.json").read_text())
    ratios = summary["against_the_optimum"]
    assert ratios["points"] == 2 and ratios["J_ratio"]["count"] == 2
    assert ratios["J_ratio"]["worst"] == max(p["optimum"]["J_ratio"] for p in got)
    again = sweep.run_sweep(s, tmp_path, fmus, workers=2)  # without --optimum: another study, run again
    assert all("optimum" not in p for p in again)
