"""Every run says how good it was: the paper's own figures for its cases, the coupled optimum for any move."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator import mapping, scenario, verdict
from orchestrator.cosim import master
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.metrics import move_metrics


def test_the_papers_figures_only_for_its_cases_as_shipped():
    fig = verdict.paper_figures(scenario.load("case-ii"))
    assert fig == {"table": "IV", "settling_time_2pct": 0.19, "overshoot_pct": [5.0, 0.0, 1.3]}
    assert verdict.paper_figures(scenario.load("case-i"))["settling_time_2pct"] == 0.11
    assert verdict.paper_figures(scenario.load("case-ii@500")) is None  # not the paper's run any more
    assert verdict.paper_figures(scenario.load("case-ii", ["plant.payload_mass=2.25"])) is None
    assert verdict.paper_figures(scenario.load("case-ii-full-load")) is None  # Fig. 8 only: no table row


def _record(s):
    cfg = mapping.controller_config(s)
    rec = run_inprocess(mapping.plant_arm(s), mapping.believed_arm(s), cfg, s.move.q0, s.move.qd0, 1.0)
    columns = {f"{b}[{j + 1}]": a[:, j] for b, a in (("q", rec.q), ("qd", rec.qd), ("u", rec.u)) for j in range(3)}
    out = master.Recording(t=rec.t, columns=columns)
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(s.move.q_target), s.controller.lam,
                     np.array(mapping.plant_arm(s).u_max), rec.mode)
    return out, m


def test_the_optimum_is_solved_once_per_move_then_read_back(tmp_path, monkeypatch):
    pytest.importorskip("casadi", reason="the optimum needs the 'optimal' extra (CI installs it)")
    monkeypatch.setenv("PUMA_NMTF_CACHE", str(tmp_path))
    s = scenario.load("case-i")
    rec, m = _record(s)
    first = verdict.optimum_figures(s, rec, m)
    assert first["success"] and first["N"] == 2 * verdict.GRID
    assert 1.0 < first["J_ratio"] < 10.0 and first["J_ratio"] == pytest.approx(m.cost_to_rest / first["J_opt"])
    assert first["J_opt"] < m.cost_to_rest and math.isfinite(first["T_opt"])
    monkeypatch.setattr(verdict, "_solve", lambda *_: pytest.fail("solved again"))
    assert verdict.optimum_figures(s, rec, m) == first  # from the cache
    other = scenario.load("case-i@500")  # another lambda: another optimum
    with pytest.raises(pytest.fail.Exception, match="solved again"):
        verdict.optimum_figures(other, rec, m)


def test_without_casadi_the_verdict_says_how_to_get_the_optimum(monkeypatch):
    s = scenario.load("case-ii")
    monkeypatch.setattr(verdict.importlib.util, "find_spec", lambda name: None)
    assert verdict.optimum_figures(s, None, None) is None
    _, m = _record(s)
    text = "\n".join(verdict.lines(m, verdict.paper_figures(s), None))
    assert "pip install -e \".[optimal]\"" in text and "paper (Table IV)" in text and "0.19 s" in text


def test_a_run_cheaper_than_the_cached_optimum_solves_it_again_and_keeps_the_better(tmp_path, monkeypatch) -> None:
    """The cache holds the best optimum found: a run that beats it shows a local optimum, and the move is solved
    again warm-started from that run."""
    pytest.importorskip("casadi", reason="the optimum needs the 'optimal' extra (CI installs it)")
    from types import SimpleNamespace

    from orchestrator import scenario, verdict

    monkeypatch.setenv("PUMA_NMTF_CACHE", str(tmp_path))
    s = scenario.load("case-ii")
    solves = []

    def solve(_s, _rec, m):
        solves.append(m.cost_to_rest)
        return {"J_opt": 0.9 * m.cost_to_rest, "T_opt": 0.2, "N": 200, "success": True, "status": "ok"}

    monkeypatch.setattr(verdict, "_solve", solve)
    run = SimpleNamespace(t=None)
    first = verdict.optimum_figures(s, run, SimpleNamespace(cost_to_rest=100.0, time_to_rest=0.3))
    again = verdict.optimum_figures(s, run, SimpleNamespace(cost_to_rest=95.0, time_to_rest=0.3))  # not cheaper
    cheaper = verdict.optimum_figures(s, run, SimpleNamespace(cost_to_rest=70.0, time_to_rest=0.3))
    later = verdict.optimum_figures(s, run, SimpleNamespace(cost_to_rest=100.0, time_to_rest=0.3))
    assert solves == [100.0, 70.0]
    assert first["J_opt"] == again["J_opt"] == 90.0 and cheaper["J_opt"] == later["J_opt"] == 63.0
    assert later["J_ratio"] == pytest.approx(100.0 / 63.0)
