"""python-control's own linearisation of the arm, the independent reference for the rule's analytic Jacobian."""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np
from puma_plant import dynamics


def plant_system(model: dynamics.ArmModel) -> ct.NonlinearIOSystem:
    """The arm as a python-control ``nlsys``: states (q, q'), inputs u, outputs the states."""

    def update(_t, x, u, _params):
        return np.array([x[3], x[4], x[5], *dynamics.forward_dynamics(model, tuple(x[:3]), tuple(x[3:]), tuple(u))])

    return ct.nlsys(update, None, states=[f"q{j}" for j in (1, 2, 3)] + [f"qd{j}" for j in (1, 2, 3)],
                    inputs=[f"u{j}" for j in (1, 2, 3)], outputs=6, name="puma")


def linearise_with_control(model: dynamics.ArmModel, q_target: Sequence[float], eps: float = 1e-7) -> ct.StateSpace:
    """python-control's linearisation (forward differences of step ``eps``) at (q_f, 0, g(q_f))."""
    xeq = np.array([*q_target, 0.0, 0.0, 0.0])
    ueq = np.array(dynamics.gravity(model, tuple(q_target)))
    return ct.linearize(plant_system(model), xeq, ueq, eps=eps)
