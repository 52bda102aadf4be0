"""The benchmark's direct transcription on a small case: it converges, beats NMTF, and the plant reaches the target.

A coarse grid and one short move keep this fast; ``nmtf bench`` runs the real cases on finer grids.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from nmtf_controller import nmtf
from puma_plant.params import Drive, load_drive_preset, load_puma600

from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.metrics import move_metrics

pytest.importorskip("casadi", reason="the 'optimal' extra (CasADi) is not installed: pip install .[optimal]")

from orchestrator import optimum  # imported after the skip: it is only used with CasADi

ARM = load_puma600()
Q0 = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
QF = tuple(math.radians(a) for a in (35.0, -40.0, 160.0))
LAM = 100.0
N = 20


@cache
def _nmtf():
    cfg = nmtf.default_config(ARM, QF, lam=LAM)
    rec = run_inprocess(ARM, ARM, cfg, Q0, (0.0, 0.0, 0.0), 0.6)
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(QF), LAM, np.array(ARM.u_max))
    return rec, m


@cache
def _solve(n: int, lam: float | None = LAM):
    rec, m = _nmtf()
    problem = optimum.Problem(ARM, Q0, QF, lam)
    if lam is None:
        return optimum.solve(problem, n, optimum.guess_from_solution(_solve(n)))
    return optimum.solve(problem, n, optimum.guess_from_samples(rec.t, rec.q, rec.qd, rec.u, m.time_to_rest, n))


def test_converges_and_costs_no_more_than_nmtf():
    sol = _solve(N)
    assert sol.success, sol.status
    _, m = _nmtf()
    assert sol.objective < m.cost_to_rest
    # the objective counts u_max (p + m) where the input is u_max (p - m): equal up to IPOPT's interior margin
    assert sol.objective == pytest.approx(sol.cost(LAM), rel=1e-6)
    assert np.all(np.abs(sol.u) <= np.array(ARM.u_max) + 1e-6)


def test_grid_refinement_changes_little():
    coarse, fine = _solve(N), _solve(2 * N)
    assert fine.success
    assert fine.objective == pytest.approx(coarse.objective, rel=2e-3)


def test_the_optimal_input_brings_the_plant_to_the_target():
    sol = _solve(N)
    for step in (optimum.PLANT_MAX_STEP, 1e-4):
        rp = optimum.replay(sol, step, hold=0.05)
        assert rp.end_error_deg < 1e-4 and rp.end_speed_deg_s < 1e-3
    rp = optimum.replay(sol, hold=0.05)
    m = move_metrics(rp.t, rp.q, rp.qd, rp.u, np.array(QF), LAM, np.array(ARM.u_max))
    assert m.time_to_rest == pytest.approx(sol.T, abs=1e-9)
    assert m.cost_to_rest == pytest.approx(sol.cost(LAM), rel=1e-9)


def test_minimum_time_is_faster_and_costlier():
    tf, mt = _solve(N), _solve(N, None)
    assert mt.success
    assert mt.T < tf.T and mt.cost(LAM) > tf.objective
    assert mt.objective == pytest.approx(mt.T)


def test_the_optimum_on_a_real_drive_is_reached_by_that_plant_and_costs_more() -> None:
    """Issue 28: the optimum knows the plant's friction and motor inertia (``puma560_like``, Coulomb smoothed below
    0.01 rad/s, lag not modelled): its input, replayed open loop on the plant's own stick-slip drive, ends at the
    target, and it costs more and takes longer than the ideal arm's optimum of the same move."""
    preset = load_drive_preset("puma560_like")
    real = Drive(viscous=preset.viscous, coulomb=preset.coulomb, armature=preset.armature)
    ideal = _solve(N)
    problem = optimum.Problem(ARM, Q0, QF, LAM, drive=real)
    sol = optimum.solve(problem, N, optimum.guess_from_solution(ideal))
    assert sol.success, sol.status
    assert sol.T > ideal.T and sol.cost(LAM) > ideal.cost(LAM)
    rp = optimum.replay(sol, hold=0.05)
    assert rp.end_error_deg < 0.05 and rp.end_speed_deg_s < math.degrees(0.01)  # at rest, as the metrics judge it
    rigid = optimum.replay(optimum.Solution(optimum.Problem(ARM, Q0, QF, LAM), sol.N, sol.substeps, sol.T,
                                            sol.objective, sol.x, sol.u, sol.status, sol.success, sol.iterations,
                                            sol.seconds), hold=0.05)
    assert rigid.end_error_deg > 10 * rp.end_error_deg  # the same input on the ideal arm misses: the drive matters
