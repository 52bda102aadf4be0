"""The hand-off box certified on the nonlinear arm: the sampled PI loop run from every corner of the box.

The rule (``nmtf_controller.pi_design``) fits the box on the loop linearised at the target. Here the PI stage of
``nmtf_controller.pi`` itself (``pi_update``, anti-windup included) runs, sampled at dT (and one sample late under
``jacobi``), on the nonlinear arm ``puma_plant.dynamics`` (RK4, the plant FMU's integrator), from each of the 64
corners of the box: every joint at +-b_p from its target, moving at +-b_v, every integrator at the holding torque,
as the joints hand off together. The corners run side by side (the dynamics on numpy arrays,
``puma_plant.rebound``). A box passes when no corner asks for more than u_max (the PI never saturates after the
hand-off) and every corner comes to rest and stays there (the run ends once all have rested for five closed-loop
time constants, or after thirty).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from nmtf_controller import pi
from nmtf_controller.pi_design import Design
from puma_plant import dynamics, rebound, time_grid
from puma_plant.params import Puma600

from ..metrics import is_rest

SETTLE_TIME_CONSTANTS = 30.0  # the run lasts at most this many closed-loop time constants 1 / min(omega_j), >= 1 s
HOLD_TIME_CONSTANTS = 5.0  # ... and ends once every corner has been at rest this long (at least HOLD_MIN)
HOLD_MIN = 0.2  # s
MAX_STEP = 1e-3  # s: the plant FMU's default RK4 substep
MAX_SUBSTEPS = 20_000  # RK4 substeps (of all 64 corners at once, ~0.5 ms each here: about 10 s) the check may take,
# ten times what the shipped scenarios need (1,000-2,000); beyond it the box is not certified and the check says so
# at once instead of running for hours (a 2 s sample period asked for 20 million, 0.5 s for 50,000: 25 s)


@dataclass(frozen=True)
class CornerRun:
    """The worst of the 64 corners: peak |u_j| (N m), whether all ended at rest, and when the last got there."""

    peak_torque: tuple[float, float, float]
    u_max: tuple[float, float, float]
    at_rest: bool
    time_to_rest: float  # s, of the slowest corner (nan if one never rests)
    duration: float  # s simulated
    refused: str = ""  # why the check was not run (its work bound): the box is then not certified

    @property
    def ok(self) -> bool:
        return not self.refused and self.at_rest and all(p < u for p, u in zip(self.peak_torque, self.u_max,
                                                                               strict=True))

    def as_dict(self) -> dict:
        return {"ok": self.ok, "peak_torque_N_m": list(self.peak_torque), "u_max_N_m": list(self.u_max),
                "at_rest": self.at_rest, "time_to_rest_s": self.time_to_rest, "duration_s": self.duration,
                "refused": self.refused or None}


def corners(b_p, b_v) -> tuple[np.ndarray, np.ndarray]:
    """(dq, dq') of the 64 corners: arrays of shape (3, 64)."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=6))).T  # (6, 64)
    return signs[:3] * np.asarray(b_p)[:, None], signs[3:] * np.asarray(b_v)[:, None]


def run_corners(d: Design, plant: Puma600, believed: Puma600) -> CornerRun:
    """The PI loop of design ``d`` (the controller believing ``believed``) on ``plant`` from the 64 corners."""
    dt, g = d.sample_period, d.gains
    f = rebound.numpy_dynamics()
    model = dynamics.ArmModel.from_params(plant)
    qf = np.array(d.q_target)[:, None]
    dq, dqd = corners(d.b_p, d.b_v)
    q, qd = qf + dq, dqd
    holding = dynamics.gravity(dynamics.ArmModel.from_params(believed), d.q_target)
    integ = [[holding[j]] * q.shape[1] for j in range(3)]
    u_max = np.array(plant.u_max)[:, None]
    duration = max(1.0, SETTLE_TIME_CONSTANTS / min(d.omega))
    hold = max(HOLD_MIN, HOLD_TIME_CONSTANTS / min(d.omega))
    steps, sub = math.ceil(duration / dt), time_grid.substeps(dt, MAX_STEP)
    if steps * sub > MAX_SUBSTEPS:
        return CornerRun((math.nan,) * 3, tuple(float(u) for u in plant.u_max), False, math.nan, 0.0,
                         f"the corner check would take {steps * sub:,} RK4 substeps ({duration:.3g} s of the loop at "
                         f"sample period {dt:g} s, {MAX_STEP:g} s substeps), more than its bound of "
                         f"{MAX_SUBSTEPS:,} (design.corners.MAX_SUBSTEPS)")  # type: ignore[arg-type]
    h = dt / sub
    held = np.array(integ)  # jacobi: the torque the plant holds over the first sample (the last bang is not known:
    # the holding torque, as at the hand-off)
    peak = np.zeros(3)
    rest_since = np.full(q.shape[1], math.nan)
    for k in range(steps):
        e_p, e_v = (qf - q).tolist(), (-qd).tolist()
        u = np.empty_like(q)
        for j in range(3):
            lo, hi = -plant.u_max[j], plant.u_max[j]
            for c, (ep, ev, i) in enumerate(zip(e_p[j], e_v[j], integ[j], strict=True)):
                raw = pi.pi_output(j, g, ep, ev, i)
                u[j, c], integ[j][c] = pi.pi_update(j, g, ep, ev, i, raw, lo, hi, dt)
                peak[j] = max(peak[j], abs(raw))
        applied = np.clip(held if d.coupling == "jacobi" else u, -u_max, u_max)
        held = u
        x = (*q, *qd)
        for _ in range(sub):
            x = f.rk4_step(model, x, tuple(applied), h)
        q, qd = np.array(x[:3]), np.array(x[3:])
        rest = np.all(is_rest(q - qf, qd), axis=0)
        rest_since = np.where(rest, np.where(np.isnan(rest_since), (k + 1) * dt, rest_since), math.nan)
        if not np.any(np.isnan(rest_since)) and (k + 1) * dt - np.max(rest_since) >= hold:
            break
    at_rest = bool(np.all(~np.isnan(rest_since)))
    return CornerRun(tuple(float(p) for p in peak), tuple(float(u) for u in plant.u_max), at_rest,  # type: ignore[arg-type]
                     float(np.max(rest_since)) if at_rest else math.nan, (k + 1) * dt)
