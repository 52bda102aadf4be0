"""The closed loop of controller and plant in one process, without FMI: the reference for the co-simulation.

At t_k = k dt the controller reads the plant's q, q' and its torque is held over [t_k, t_k + dt]
(the paper's sampled-data loop, no added delay). The plant's actuator fault and the master's external torque
act as in the co-simulation (``puma_plant.actuator``), and ``start_inputs`` plays a host that leaves the
controller's inputs at their start values until the first step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from nmtf_controller import nmtf, plus
from puma_plant import actuator, drive, dynamics, time_grid
from puma_plant.params import IDEAL, Drive, Puma600


@dataclass(frozen=True)
class Record:
    """Samples at t_k: q, qd (rad, rad/s) at t_k; u (N m) and mode held over [t_k, t_k+1]."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    final_state: nmtf.NmtfState | plus.PlusState


def run_inprocess(
    plant: Puma600,
    believed: Puma600,
    cfg: nmtf.ControllerConfig,
    q0: tuple[float, float, float],
    qd0: tuple[float, float, float],
    t_end: float,
    max_step: float = 1e-3,
    plus_ctx: plus.PlusContext | None = None,
    fault: actuator.ActuatorFault = actuator.NO_FAULT,
    pulse: actuator.TorquePulse = actuator.NO_PULSE,
    start_inputs: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    arm_drive: Drive = IDEAL,
) -> Record:
    """Simulate the sampled closed loop to t_end; ``believed`` is the controller's model of the arm.

    With ``plus_ctx`` (``plus.make_context(cfg, PlusConfig(...), believed)``) the controller is NMTF+, whose
    first plan is made here, before t = 0; otherwise the paper's law. ``start_inputs`` = (q, qd): what the
    controller measures at initialisation (a host that does not propagate the plant's initial outputs gives it
    the inputs' start values); None: the plant's initial state. ``arm_drive``: the plant's friction, motor inertia,
    actuator lag and encoders (``puma_plant.drive``); the controller reads what the drive reports.

    Parameters
    ----------
    plant : Puma600
        The simulated arm, payload included.
    believed : Puma600
        The controller's model of the arm.
    cfg : nmtf.ControllerConfig
        The controller; its ``sample_period`` (s) is the loop's step dt.
    q0 : tuple of 3 float
        The plant's initial angles, rad.
    qd0 : tuple of 3 float
        Its initial velocities, rad/s.
    t_end : float
        The end time, s: samples at t_k = k dt <= t_end.
    max_step : float, optional
        The plant's longest RK4 substep, s.
    plus_ctx : plus.PlusContext, optional
        NMTF+; None: the paper's law.
    fault : actuator.ActuatorFault, optional
        The plant's actuator fault; default none.
    pulse : actuator.TorquePulse, optional
        The external torque fed into tau_ext, held over each sample that starts inside its window; default none.
    start_inputs : tuple of 2 tuple of 3 float, optional
        (q, qd), rad and rad/s.
    arm_drive : Drive, optional
        Default: the ideal drive.

    Returns
    -------
    Record
        One row per sample t_k, and the controller's final state.
    """
    q_init, qd_init = start_inputs if start_inputs is not None else (q0, qd0)
    plant_model = dynamics.ArmModel.from_params(plant)
    ctrl_model = dynamics.ArmModel.from_params(believed)
    if plus_ctx is None:
        p_final = nmtf.final_params(ctrl_model, cfg)
        state = nmtf.initial_state(ctrl_model, q_init)

        def law(state, q, qd):
            return nmtf.step(ctrl_model, cfg, p_final, state, q, qd)
    else:
        state = plus.first_plan(plus_ctx, q_init, qd_init)

        def law(state, q, qd):
            return plus.step(plus_ctx, state, q, qd)
    dt = cfg.sample_period
    n = time_grid.samples(t_end, dt)
    x = (*q0, *qd0)
    t = np.arange(n) * dt
    q, qd, u, mode = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3), dtype=int)
    real = not arm_drive.ideal
    y = drive.measured(arm_drive, x, None, dt, plant.q_min, plant.q_max) if real else x
    applied = (0.0, 0.0, 0.0)  # the lag's state at the start: the plant FMU's u before the first step (its start value)
    for k in range(n):
        qk, qdk = y[:3], y[3:]
        uk, state = law(state, qk, qdk)
        q[k], qd[k], u[k], mode[k] = qk, qdk, uk, state.mode
        held = tuple(min(max(v, -m), m) for v, m in zip(uk, plant.u_max, strict=True))
        x, applied = actuator.advance(plant_model, x, held, k * dt, dt, max_step, fault, pulse.at(k * dt), arm_drive,
                                      applied)
        x, _ = dynamics.clamp_to_range(x, plant.q_min, plant.q_max)
        y = drive.measured(arm_drive, x, y, dt, plant.q_min, plant.q_max) if real else x
    return Record(t, q, qd, u, mode, state)
