"""python-control's independent check of the gain rule's design, run before every co-simulation.

The rule (``nmtf_controller.pi_design``) builds its loop from its own matrix exponential and its own loop matrix.
Here python-control builds the same sampled coupled loop from the continuous linearisation on its own
(``c2d`` with a zero-order hold, the controller as a discrete ``ss``, ``feedback``; for ``jacobi`` a one-sample
delay in series) and ``damp`` gives its poles. The design passes only if python-control finds the loop stable on
every plant the rule checked (believed payload, no payload, full load) and its poles are the rule's, and if the
PI loop on the nonlinear (believed) arm, run from every corner of the hand-off box (:mod:`.corners`), stays within
u_max and comes to rest.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import replace

import control as ct
import numpy as np
from nmtf_controller import pi_design, pi_loop
from nmtf_controller.choices import COUPLINGS
from nmtf_controller.pi import PIGains
from nmtf_controller.pi_design import Design
from nmtf_controller.pi_loop import Linearisation
from puma_plant import dynamics
from puma_plant.params import Puma600

from .corners import run_corners
from .verification import ControlVerification, PlantVerdict

POLE_TOLERANCE = 1e-6  # largest distance between python-control's and the rule's sorted poles


def controller_system(gains: PIGains, dt: float) -> ct.StateSpace:
    """The discrete PI of ``nmtf_controller.pi`` (unsaturated) on y = (dq, dq'): state I - g(q_f), output u - g."""
    K = np.hstack([np.diag(gains.kp), np.diag(gains.kd)])
    Ki = np.hstack([np.diag(gains.ki_p), np.diag(gains.ki_v)])
    return ct.ss(np.eye(3), -dt * Ki, np.eye(3), -K, dt)


def closed_loop(lin: Linearisation, gains: PIGains, dt: float, coupling: str = "gauss-seidel") -> ct.StateSpace:
    """The sampled coupled loop as python-control builds it: states (dq, dq', I) (+ the held u for jacobi)."""
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
    plant = ct.c2d(ct.ss(lin.A, lin.B, np.eye(6), np.zeros((6, 3))), dt, method="zoh")
    if coupling == "jacobi":
        plant = plant * ct.ss(np.zeros((3, 3)), np.eye(3), np.eye(3), np.zeros((3, 3)), dt)  # u held a sample late
    return ct.feedback(plant, controller_system(gains, dt), sign=1)


def _sorted(poles: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.round(np.asarray(poles, dtype=complex), 12))


def verify(d: Design, arm: Puma600) -> ControlVerification:
    """python-control's closed loop for ``d``'s gains on the believed plant and on the no-payload and
    full-load plants: stable, with the rule's poles (within ``POLE_TOLERANCE``)."""
    models = dict(pi_loop.payload_models(arm))
    checks = ((d.check.believed, dynamics.ArmModel.from_params(arm)),
              *((c, models[c.payload]) for c in d.check.extremes))
    plants, problems = [], []
    for c, model in checks:
        lin = pi_loop.linearise(model, d.q_target)
        _, _, poles = ct.damp(closed_loop(lin, d.gains, d.sample_period, d.coupling), doprint=False)
        rho = float(np.max(np.abs(poles)))
        distance = float(np.max(np.abs(_sorted(poles) - _sorted(c.poles)))) if len(poles) == len(c.poles) else math.inf
        plants.append(PlantVerdict(c.payload, rho, distance))
        if rho >= 1.0:
            problems.append(f"python-control: the sampled coupled loop is unstable with payload {c.payload:g} kg "
                            f"(spectral radius {rho:.5f})")
        if distance > POLE_TOLERANCE:
            problems.append(f"python-control: its poles with payload {c.payload:g} kg differ from the rule's by "
                            f"{distance:.3g}")
    run = run_corners(d, arm, arm)
    if run.refused:
        problems.append(f"nonlinear arm: the hand-off box is not certified: {run.refused}")
    elif not run.at_rest:
        problems.append("nonlinear arm: from a corner of the hand-off box the PI loop does not come to rest within "
                        f"{run.duration:.3g} s")
    for j, (peak, u) in enumerate(zip(run.peak_torque, run.u_max, strict=True)):
        if peak >= u:
            problems.append(f"nonlinear arm: from a corner of the hand-off box joint {j + 1}'s PI asks for "
                            f"{peak:.1f} N m, u_max {u:g} N m")
    return ControlVerification(f"python-control {ct.__version__}", tuple(plants), tuple(problems), run.as_dict())


def design_pi(arm: Puma600, q_target: Sequence[float], sample_period: float, coupling: str = "gauss-seidel",
              b_p: Sequence[float] | None = None, b_v: Sequence[float] | None = None,
              counts: Sequence[float] | None = None) -> Design:
    """The rule's design (``nmtf_controller.pi_design.design_pi``) with python-control's verification attached.

    Returns
    -------
    Design
        ``ok`` only if both the rule's check and python-control's pass. Remembered per process.
    """
    qf, dt = tuple(float(v) for v in q_target), float(sample_period)
    told = None if counts is None else tuple(float(c) for c in counts)
    return _verified(arm, qf, dt, coupling, *pi_design.requested_box(arm, qf, dt, b_p, b_v), told)


@functools.lru_cache(maxsize=32)
def _verified(arm, q_target, sample_period, coupling, b_p, b_v, counts=None) -> Design:
    d = pi_design.design_pi(arm, q_target, sample_period, coupling, b_p, b_v, counts=counts)
    return replace(d, verification=verify(d, arm))
