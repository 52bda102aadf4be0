"""What reaches the joints: the saturated command, an actuator fault and an external torque (pure math, no FMI).

The plant integrates ``D(q) q'' + h(q, q') + g(q) = u_a + tau_ext`` with the actuator torque
``u_a[j] = s_j(t) sat(u[j])``: ``s_j(t)`` is the fault's ``scale`` on the faulty joint while the fault lasts
(``start <= t < start + duration``) and 1 otherwise; ``scale = 0`` is a dropout. ``tau_ext`` is an external
torque at the joints (a collision, a cable, a hand), not limited by the actuator. A step that crosses the fault's
start or end is integrated piecewise, so the fault acts exactly over its window whatever the step.

Both default to nothing: with no fault and ``tau_ext = 0`` :func:`advance` is ``dynamics.integrate`` itself.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from . import drive as drives
from . import dynamics
from .params import IDEAL, Drive

Vec3 = tuple[float, float, float]
NO_TORQUE: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ActuatorFault:
    """Joint ``joint`` (1-3; 0: no fault) delivers ``scale`` times its command over [start, start + duration)."""

    joint: int = 0
    start: float = 0.0  # s
    duration: float = 0.0  # s
    scale: float = 0.0  # share of the commanded torque delivered; 0: a dropout

    def __post_init__(self) -> None:
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    def problem(self) -> str | None:
        """Why these values are not a fault (None where they are).

        Returns
        -------
        str or None
            The first problem: a joint not in 0..3, a start, duration or scale not finite and >= 0, or a scale above 1.
        """
        if self.joint not in (0, 1, 2, 3):
            return f"fault.joint = {self.joint!r} must be 0 (none) or a joint 1..3"
        for name in ("start", "duration", "scale"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                return f"fault.{name} = {v!r} must be finite and >= 0"
        if self.scale > 1.0:
            return f"fault.scale = {self.scale!r} must be in [0, 1] (the share of the command delivered)"
        return None

    @property
    def end(self) -> float:
        """When the fault ends: its window is [start, end).

        Returns
        -------
        float
            start + duration, s.
        """
        return self.start + self.duration

    @property
    def declared(self) -> bool:
        """A fault that acts at all (a joint, a window, and less than the full command).

        Returns
        -------
        bool
            joint != 0, duration > 0 and scale != 1.
        """
        return self.joint != 0 and self.duration > 0.0 and self.scale != 1.0

    def active(self, t: float) -> bool:
        """Whether the fault acts at time t: declared, and start <= t < end.

        Parameters
        ----------
        t : float
            Simulation time, s.

        Returns
        -------
        bool
        """
        return self.declared and self.start <= t < self.end

    def delivered(self, u: Vec3, t: float) -> Vec3:
        """The actuator torque at time t for the (saturated) command u.

        Parameters
        ----------
        u : tuple of 3 float
            The saturated command, N m.
        t : float
            Simulation time, s.

        Returns
        -------
        tuple of 3 float
            N m: u itself where the fault does not act at t, else u with the faulty joint's entry times ``scale``.
        """
        if not self.active(t):
            return u
        j = self.joint - 1
        out = list(u)
        out[j] = self.scale * u[j]
        return out[0], out[1], out[2]

    def describe(self) -> str:
        """The fault in words, for the plant's log.

        Returns
        -------
        str
            E.g. "joint 2 delivers no torque (a dropout) over [0.5, 0.75) s".
        """
        what = "no torque (a dropout)" if self.scale == 0.0 else f"{self.scale:g} of its command"
        return f"joint {self.joint} delivers {what} over [{self.start!r}, {self.end!r}) s"


NO_FAULT = ActuatorFault()


def pieces(fault: ActuatorFault, t: float, h: float) -> list[tuple[float, float]]:
    """[t, t + h] cut at the fault's start and end: (start, length) of each piece (one piece of exactly h where the
    step crosses neither).

    Parameters
    ----------
    fault : ActuatorFault
        The fault; one that is not declared never cuts.
    t : float
        The step's start, s.
    h : float
        The step's length, s.

    Returns
    -------
    list of tuple of 2 float
        (start, length) of each piece, in time order, s.
    """
    inner = [c for c in (fault.start, fault.end) if t < c < t + h] if fault.declared else []
    if not inner:
        return [(t, h)]
    cuts = [t, *inner, t + h]
    return [(a, b - a) for a, b in itertools.pairwise(cuts)]


def advance(model: dynamics.ArmModel, x: tuple[float, ...], u: Vec3, t: float, h: float, max_step: float,
            fault: ActuatorFault = NO_FAULT, tau_ext: Vec3 = NO_TORQUE, drive: Drive = IDEAL,
            u_a: Vec3 = NO_TORQUE) -> tuple[tuple[float, ...], Vec3]:
    """Integrate the state over [t, t + h] under the saturated command u, the fault, tau_ext and the drive's
    friction, armature and actuator lag (``drive.advance``; ``u_a``: the applied torque at t, the lag's state).

    With no fault, tau_ext = 0 and the ideal drive it is ``dynamics.integrate(model, x, u, h, max_step)``, bit for
    bit.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3) at t, rad and rad/s.
    u : tuple of 3 float
        The saturated command held over the step, N m.
    t : float
        The step's start, s.
    h, max_step : float
        The step and the longest RK4 substep, s.
    fault : ActuatorFault, optional
        Default: none.
    tau_ext : tuple of 3 float, optional
        External joint torque held over the step, N m; default 0.
    drive : Drive, optional
        The joints' friction, armature and actuator lag (its encoders play no part here); default: the ideal drive.
    u_a : tuple of 3 float, optional
        The applied torque at t (the lag's state), N m; default 0.

    Returns
    -------
    x : tuple of 6 float
        The state at t + h.
    u_applied : tuple of 3 float
        The actuator torque at its end (what ``u_applied`` reports: the lag's state, or without a lag the last
        piece's command), N m.
    """
    ideal = drive.ideal_dynamics
    if ideal and not fault.declared and tau_ext == NO_TORQUE:
        return dynamics.integrate(model, x, u, h, max_step), u
    applied = u
    for start, length in pieces(fault, t, h):
        command = fault.delivered(u, start + 0.5 * length)
        if ideal:
            applied = command
            total = (applied[0] + tau_ext[0], applied[1] + tau_ext[1], applied[2] + tau_ext[2])
            x = dynamics.integrate(model, x, total, length, max_step)
        else:
            x, applied = drives.advance(model, drive, x, u_a, command, tau_ext, length, max_step)
            u_a = applied
    return x, applied


@dataclass(frozen=True, slots=True)
class TorquePulse:
    """An external torque ``torque`` (N m) on joint ``joint`` (1-3; 0: none) over [start, start + duration): what a
    master feeds into the plant's ``tau_ext``, held over each communication step that starts inside the window."""

    joint: int = 0
    start: float = 0.0  # s
    duration: float = 0.0  # s
    torque: float = 0.0  # N m

    def at(self, t: float) -> Vec3:
        """tau_ext for the step that starts at t.

        Parameters
        ----------
        t : float
            The communication step's start, s.

        Returns
        -------
        tuple of 3 float
            ``torque`` on ``joint`` where start <= t < start + duration, else 0; N m.
        """
        if self.joint == 0 or not self.start <= t < self.start + self.duration:
            return NO_TORQUE
        out = [0.0, 0.0, 0.0]
        out[self.joint - 1] = self.torque
        return out[0], out[1], out[2]


NO_PULSE = TorquePulse()
