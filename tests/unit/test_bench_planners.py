"""Planners of the benchmark: the global bounds are torque-feasible everywhere; the profiles respect them."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from puma_plant import dynamics
from puma_plant.params import load_puma600

from orchestrator.bench import planners

ARM = load_puma600()
FULL = ARM.with_payload(ARM.full_load_mass)
Q0 = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
QF = tuple(math.radians(a) for a in (0.0, -60.0, 210.0))


@cache
def _worst_case():
    return planners.full_load_worst_case(ARM)


def _torque(model, q, qd, qdd) -> np.ndarray:
    (d11, d12, d13, d22, d23, d33), f = dynamics.mass_and_bias(model, tuple(q), tuple(qd))
    d = np.array([[d11, d12, d13], [d12, d22, d23], [d13, d23, d33]])
    return d @ np.asarray(qdd) + np.array(f)


@pytest.mark.parametrize("rho", [0.1, 0.5, 0.9])
def test_global_limits_are_torque_feasible_anywhere_with_full_load(rho):
    wc = _worst_case()
    lim = planners.global_limits(wc, rho)
    assert np.all(planners.worst_torque(wc, lim) <= np.array(ARM.u_max) + 1e-9)
    model = dynamics.ArmModel.from_params(FULL)
    rng = np.random.default_rng(3)
    for _ in range(3000):  # random poses, and velocity/acceleration corners of the box
        q = rng.uniform(ARM.q_min, ARM.q_max)
        qd = lim.v * rng.choice([-1.0, 1.0], 3) * rng.uniform(0.9, 1.0, 3)
        qdd = lim.a * rng.choice([-1.0, 1.0], 3)
        assert np.all(np.abs(_torque(model, q, qd, qdd)) <= np.array(ARM.u_max))


def test_limits_use_the_whole_budget_somewhere():
    wc = _worst_case()
    lim = planners.global_limits(wc, 0.5)
    assert max(planners.worst_torque(wc, lim) / np.array(ARM.u_max)) == pytest.approx(1.0 - planners.GRID_MARGIN)


def test_trapezoid_is_synchronised_and_within_limits():
    lim = planners.best_global_limits(Q0, QF, _worst_case())
    ref = planners.trapezoid(Q0, QF, lim)
    ts = np.linspace(0.0, ref.duration, 2001)
    samples = [ref.sample(t) for t in ts]
    q, qd, qdd = (np.array([s[i] for s in samples]) for i in range(3))
    np.testing.assert_allclose(q[0], Q0, atol=1e-12)
    np.testing.assert_allclose(q[-1], QF, atol=1e-12)
    assert np.all(np.abs(qd) <= lim.v + 1e-9) and np.all(np.abs(qdd) <= lim.a + 1e-9)
    # straight line: every joint is at the same fraction of its move
    frac = (q - np.array(Q0)) / (np.array(QF) - np.array(Q0))
    np.testing.assert_allclose(frac, frac[:, :1].repeat(3, axis=1), atol=1e-12)
    # one joint reaches its acceleration or velocity limit
    assert np.isclose(np.abs(qdd).max(axis=0) / lim.a, 1.0).any() or np.isclose(np.abs(qd).max(axis=0) / lim.v,
                                                                                   1.0, rtol=1e-3).any()


def test_toppra_is_faster_and_within_the_exact_torque_bounds():
    pytest.importorskip("toppra", reason="the 'peers' extra (toppra) is not installed: pip install .[peers]")
    ref = planners.toppra_reference(Q0, QF, ARM, segments=100)
    trap = planners.trapezoid(Q0, QF, planners.best_global_limits(Q0, QF, _worst_case()))
    assert ref.duration < 0.5 * trap.duration
    model = dynamics.ArmModel.from_params(ARM)
    peak = np.zeros(3)
    for t in np.linspace(0.0, ref.duration, 400, endpoint=False):
        q, qd, qdd = ref.sample(t)
        peak = np.maximum(peak, np.abs(_torque(model, q, qd, qdd)))
        frac = (q - np.array(Q0)) / (np.array(QF) - np.array(Q0))
        np.testing.assert_allclose(frac, frac[0], atol=1e-9)  # the straight line
    ratio = peak / np.array(ARM.u_max)
    assert ratio.max() > 0.95 and np.all(ratio < 1.05)  # at the bound (between-grid error of a few %)
    np.testing.assert_allclose(ref.sample(ref.duration)[0], QF)


def test_ruckig_respects_the_global_limits_and_reaches_the_target():
    pytest.importorskip("ruckig", reason="the 'peers' extra (ruckig) is not installed: pip install .[peers]")
    lim = planners.best_global_limits(Q0, QF, _worst_case())
    ref = planners.ruckig_reference(Q0, QF, lim)
    trap = planners.trapezoid(Q0, QF, lim)
    assert trap.duration <= ref.duration < trap.duration + 2 * planners.JERK_TIME + 1e-9
    ts = np.linspace(0.0, ref.duration, 1001)
    qd = np.array([ref.sample(t)[1] for t in ts])
    qdd = np.array([ref.sample(t)[2] for t in ts])
    assert np.all(np.abs(qd) <= lim.v * (1 + 1e-9)) and np.all(np.abs(qdd) <= lim.a * (1 + 1e-9))
    np.testing.assert_allclose(ref.sample(ref.duration - 1e-12)[0], QF, atol=1e-9)
    planned, sampled = planners.ruckig_update_seconds(Q0, QF, lim, 1e-3)
    assert len(planned) >= 1 and len(planned) + len(sampled) == pytest.approx(ref.duration / 1e-3, abs=2)
