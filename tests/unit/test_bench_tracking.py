"""Computed-torque tracking on the plant: exact model, so it follows a feasible reference closely."""

from __future__ import annotations

import math

import numpy as np
from puma_plant import dynamics
from puma_plant.params import load_puma600

from orchestrator.bench import planners, tracking
from orchestrator.metrics import move_metrics

ARM = load_puma600()
Q0 = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
QF = tuple(math.radians(a) for a in (40.0, -35.0, 155.0))  # a short move


def test_holds_a_pose_with_the_gravity_torque():
    model = dynamics.ArmModel.from_params(ARM)
    u, sat = tracking.computed_torque(model, Q0, (0.0, 0.0, 0.0), Q0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                      tracking.Gains(), ARM.u_max)
    np.testing.assert_allclose(u, dynamics.gravity(model, Q0), atol=1e-12)
    assert sat == (False, False, False)


def test_saturates_at_the_bounds():
    model = dynamics.ArmModel.from_params(ARM)
    u, sat = tracking.computed_torque(model, Q0, (0.0, 0.0, 0.0), QF, (0.0, 0.0, 0.0), (1e6, -1e6, 1e6),
                                      tracking.Gains(), ARM.u_max)
    assert [abs(v) for v in u] == list(ARM.u_max) and all(sat)


def test_tracks_a_feasible_trapezoid_and_comes_to_rest():
    lim = planners.best_global_limits(Q0, QF, planners.full_load_worst_case(ARM))
    ref = planners.trapezoid(Q0, QF, lim)
    rec = tracking.track(ARM, ARM, ref, Q0, (0.0, 0.0, 0.0), 1e-3, ref.duration + 0.3)
    err = max(float(np.abs(rec.q[k] - ref.sample(t)[0]).max()) for k, t in enumerate(rec.t))
    assert err < math.radians(0.05)  # sampling (zero-order hold) is the only model error
    assert not rec.saturated.any()
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(QF), 100.0, np.array(ARM.u_max))
    assert ref.duration - 0.01 <= m.time_to_rest <= ref.duration + 0.05
    assert max(m.overshoot_pct) < 1.0
