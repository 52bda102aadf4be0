"""NMTF+'s payload estimate: the weighted least-squares fit of the payload mass over every sample interval up
to the hand-off (item 4 of :mod:`nmtf_controller.plus`'s docstring)."""

from __future__ import annotations

import math

from puma_plant.params import Puma600

from ..nmtf import PI
from .state import PlusContext, PlusState

EXCITATION_MIN = 1e-3  # sum of b' W b before the payload estimate is trusted (W = diag(1 / u_max^2))
NEAR_STOP = math.radians(0.1)  # the estimator skips intervals that end this close to an end stop


def _estimate(ctx: PlusContext, state: PlusState, x: tuple[float, ...]) -> tuple[float, float, float]:
    """The estimator sums and the payload after the interval from state.x_prev to x under the torque the
    plant held over it (the last output, or the one before it with an input delay; through the lag where the model
    knows one)."""
    if (state.x_prev is None or not ctx.pcfg.estimate_payload or state.mode == (PI, PI, PI)
            or _near_stop(ctx.arm, x)):
        return state.s_bb, state.s_br, state.payload  # after the hand-off nothing uses the estimate
    xp, dt = state.x_prev, ctx.cfg.sample_period
    q = (0.5 * (xp[0] + x[0]), 0.5 * (xp[1] + x[1]), 0.5 * (xp[2] + x[2]))
    qd = (0.5 * (xp[3] + x[3]), 0.5 * (xp[4] + x[4]), 0.5 * (xp[5] + x[5]))
    qdd = ((x[3] - xp[3]) / dt, (x[4] - xp[4]) / dt, (x[5] - xp[5]) / dt)
    m0, m1 = ctx.basis
    t0 = ctx.dyn.inverse_dynamics(m0, q, qd, qdd)
    t1 = ctx.dyn.inverse_dynamics(m1, q, qd, qdd)
    s_bb, s_br = state.s_bb, state.s_br
    held = state.applied_mean if ctx.lag else state.u_prev2 if ctx.pcfg.input_delay else state.u_prev
    for j in range(3):
        w = ctx.weights[j]
        b = (t1[j] - t0[j]) / ctx.unit
        s_bb += w * b * b
        s_br += w * b * (held[j] - t0[j])
    if s_bb < EXCITATION_MIN:
        return s_bb, s_br, state.payload
    return s_bb, s_br, min(max(s_br / s_bb, 0.0), ctx.arm.payload_mass_max)


def _near_stop(arm: Puma600, x: tuple[float, ...]) -> bool:
    """A joint at (or next to) its end stop: the motion there is not the torque's alone."""
    return any(x[j] - arm.q_min[j] < NEAR_STOP or arm.q_max[j] - x[j] < NEAR_STOP for j in range(3))
