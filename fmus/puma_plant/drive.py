"""What a real arm's drives add to the rigid links: joint friction, motor inertia, actuator lag and encoders (pure
math, no FMI). With every item at 0 (:data:`IDEAL`) nothing here runs and the plant is the paper's, bit for bit.

The joint equations become

    (D(q) + diag(J_m)) q'' + h(q, q') + g(q) = u_a + tau_ext + tau_f
    T_j u_a,j' = u_j - u_a,j                                         (first-order actuator lag; T_j = 0: u_a = u)
    tau_f,j = -b_j q_j' - F_j sign(q_j')       while joint j slips,
    |tau_f,j| <= F_j, q_j' = 0, q_j'' = 0     while it sticks

with the motor inertia J_m reflected through the gears (the armature), viscous friction b and Coulomb friction F.

Friction is integrated by a stick-slip scheme made for a fixed-step solver (Karnopp's idea, sticking as a
constraint rather than a steep smooth curve, so nothing is stiff and nothing chatters at the plant's 1 ms step):

1. At the start of each RK4 substep, a joint at rest (q' exactly 0) with F > 0 is *stuck*. The stuck joints are
   held (q'' = 0); the torque that holds each is computed from the others' accelerations, and the joint whose
   holding torque exceeds its Coulomb level the most breaks away, in the direction of the net torque, until every
   joint still stuck is held within its level.
2. Over the substep a slipping joint's Coulomb torque keeps the sign it had at the start (the sign of q', or of the
   breakaway torque), so the right-hand side is smooth within the step and RK4 keeps its order.
3. A slipping joint whose velocity changed sign during the substep is set at rest at its end: it sticks, and the
   next substep decides again whether it breaks away (it reverses only if the torque beats its Coulomb level).

So a joint at rest under a torque below its Coulomb level stays at rest exactly, and a joint above it accelerates
by exactly (torque - F) / inertia. The actuator lag is integrated exactly: over a substep the lagged torque is an
exponential towards the command, and the dynamics see its mean over the substep.

Encoders quantise the angle to whole multiples of their resolution; a drive that has no tachometer reports the
backward difference of the quantised angle over the communication step as the velocity.
"""

from __future__ import annotations

import math
import types

from . import dynamics, time_grid
from .params import ZERO, Drive, State, Vec3


def lagged(u_a: Vec3, u: Vec3, time_constant: Vec3, h: float) -> tuple[Vec3, Vec3]:
    """The applied torque after h and its mean over [0, h] for the command u held from the applied torque u_a
    (exact solution of T u_a' = u - u_a; T = 0: the command itself).

    Parameters
    ----------
    u_a : tuple of 3 float
        The applied torque at the start, N m.
    u : tuple of 3 float
        The command held over [0, h], N m.
    time_constant : tuple of 3 float
        Each joint's lag T, s (0: none).
    h : float
        s, > 0.

    Returns
    -------
    end : tuple of 3 float
        The applied torque after h, N m.
    mean : tuple of 3 float
        Its mean over [0, h], N m.
    """
    end, mean = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for j in range(3):
        T = time_constant[j]
        if T <= 0.0:
            end[j] = mean[j] = u[j]
            continue
        decay = math.exp(-h / T)
        end[j] = u[j] + (u_a[j] - u[j]) * decay
        mean[j] = u[j] + (u_a[j] - u[j]) * T / h * (1.0 - decay)
    return (end[0], end[1], end[2]), (mean[0], mean[1], mean[2])


def with_armature(d: dynamics.Sym3, armature: Vec3) -> dynamics.Sym3:
    """D + diag(J_m), upper triangles (any number type).

    Parameters
    ----------
    d : tuple of 6
        Upper triangle (d11, d12, d13, d22, d23, d33) of D(q), kg m^2.
    armature : tuple of 3 float
        Each joint's motor inertia reflected through the gears, kg m^2.

    Returns
    -------
    tuple of 6
        Upper triangle of D + diag(J_m), kg m^2.
    """
    return d[0] + armature[0], d[1], d[2], d[3] + armature[1], d[4], d[5] + armature[2]


def _full(d: dynamics.Sym3, armature: Vec3) -> list[list[float]]:
    d11, d12, d13, d22, d23, d33 = with_armature(d, armature)
    return [[d11, d12, d13], [d12, d22, d23], [d13, d23, d33]]


def _rk4(rate, x, h: float) -> list:
    """The classical Runge-Kutta combination of ``rate(state)`` over h from x (the drive's substeps, exact or
    smoothed; the rigid arm's own RK4 is ``dynamics.rk4_step``, written out for its hot path)."""
    k1 = rate(x)
    k2 = rate(tuple(x[i] + 0.5 * h * k1[i] for i in range(6)))
    k3 = rate(tuple(x[i] + 0.5 * h * k2[i] for i in range(6)))
    k4 = rate(tuple(x[i] + h * k3[i] for i in range(6)))
    return [x[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in range(6)]


def accelerations(model: dynamics.ArmModel, drive: Drive, x: State, tau: Vec3, signs: Vec3,
                  stuck: tuple[int, ...]) -> tuple[Vec3, list[float]]:
    """q'' with the ``stuck`` joints held and the others slipping (Coulomb torque -F_j signs_j, viscous -b_j q_j'),
    and the torque needed to hold each joint (its friction; 0 for those slipping).

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction (viscous b, Coulomb F) and armature J_m.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    tau : tuple of 3 float
        Joint torque (actuator + external), N m.
    signs : tuple of 3 float
        Each joint's Coulomb sign over the substep: -1, 0 or 1.
    stuck : tuple of int
        The joints held, 0-based.

    Returns
    -------
    qdd : tuple of 3 float
        rad/s^2; 0 for the stuck joints.
    holding : list of 3 float
        The friction torque that holds each stuck joint, N m; 0 for those slipping.
    """
    d, f = dynamics.mass_and_bias(model, x[:3], x[3:])
    m = _full(d, drive.armature)
    net = [tau[j] - f[j] - drive.viscous[j] * x[3 + j] - drive.coulomb[j] * signs[j] for j in range(3)]
    free = [j for j in range(3) if j not in stuck]
    acc = [0.0, 0.0, 0.0]
    if free:
        solved = dynamics.solve_spd([[m[i][j] for j in free] for i in free], [net[i] for i in free])
        for i, v in zip(free, solved, strict=True):
            acc[i] = v
    holding = [0.0, 0.0, 0.0]
    for j in stuck:  # the friction that keeps joint j at rest: D_jF a_F + f_j - tau_j
        holding[j] = sum(m[j][i] * acc[i] for i in free) + f[j] - tau[j]
    return (acc[0], acc[1], acc[2]), holding


def _stick_or_slip(model: dynamics.ArmModel, drive: Drive, x: State, tau: Vec3) -> tuple[Vec3, tuple[int, ...]]:
    """The Coulomb signs for the substep and the joints that stay stuck (step 1 of the module's scheme)."""
    signs = [math.copysign(1.0, x[3 + j]) if x[3 + j] != 0.0 else 0.0 for j in range(3)]
    stuck = [j for j in range(3) if x[3 + j] == 0.0 and drive.coulomb[j] > 0.0]
    while stuck:
        _, holding = accelerations(model, drive, x, tau, (signs[0], signs[1], signs[2]), tuple(stuck))
        excess = [(abs(holding[j]) - drive.coulomb[j], j) for j in stuck]
        worst, j = max(excess)
        if worst <= 0.0:
            break
        stuck.remove(j)
        signs[j] = -math.copysign(1.0, holding[j])  # it slips the way the torque beyond its holding pushes it
    return (signs[0], signs[1], signs[2]), tuple(stuck)


def acceleration(model: dynamics.ArmModel, drive: Drive, x: State, tau: Vec3) -> Vec3:
    """q'' at the state x under the joint torque tau, friction and armature included (a stuck joint's is 0).

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction (viscous b, Coulomb F) and armature J_m.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    tau : tuple of 3 float
        Joint torque (actuator + external), N m.

    Returns
    -------
    tuple of 3 float
        rad/s^2.
    """
    signs, stuck = _stick_or_slip(model, drive, x, tau)
    return accelerations(model, drive, x, tau, signs, stuck)[0]


def substep(model: dynamics.ArmModel, drive: Drive, x: State, tau: Vec3, h: float) -> State:
    """One RK4 substep of the arm with friction and armature under the joint torque tau (actuator + external).

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction (viscous b, Coulomb F) and armature J_m.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    tau : tuple of 3 float
        Joint torque held over the substep, N m.
    h : float
        The substep, s.

    Returns
    -------
    tuple of 6 float
        The state after h: a stuck joint held exactly, one whose velocity reversed at rest.
    """
    signs, stuck = _stick_or_slip(model, drive, x, tau)

    def rate(s: State) -> State:
        a, _ = accelerations(model, drive, s, tau, signs, stuck)
        return (s[3], s[4], s[5], a[0], a[1], a[2])

    out = _rk4(rate, x, h)
    for j in range(3):
        if j in stuck:
            out[3 + j] = 0.0  # held exactly (RK4 of q'' = 0 from rest)
            out[j] = x[j]
        elif drive.coulomb[j] > 0.0 and signs[j] != 0.0 and out[3 + j] * signs[j] < 0.0:
            out[3 + j] = 0.0  # its velocity reversed within the step: it sticks (step 3)
    return (out[0], out[1], out[2], out[3], out[4], out[5])


def advance(model: dynamics.ArmModel, drive: Drive, x: State, u_a: Vec3, u: Vec3, tau_ext: Vec3, h: float,
            max_step: float) -> tuple[State, Vec3]:
    """The state and the applied (lagged) torque after h under the command u (already saturated and faulted) held
    from the applied torque u_a, in equal substeps of at most max_step.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction, armature and actuator lag.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    u_a : tuple of 3 float
        The applied torque at the start (the lag's state), N m.
    u : tuple of 3 float
        The command, N m.
    tau_ext : tuple of 3 float
        External joint torque held over h, N m.
    h, max_step : float
        The step and the longest substep, s.

    Returns
    -------
    x : tuple of 6 float
        The state after h.
    u_a : tuple of 3 float
        The applied torque after h, N m.
    """
    n = time_grid.substeps(h, max_step)
    dt = h / n
    for _ in range(n):
        u_a, mean = lagged(u_a, u, drive.time_constant, dt)
        x = substep(model, drive, x, (mean[0] + tau_ext[0], mean[1] + tau_ext[1], mean[2] + tau_ext[2]), dt)
    return x, u_a


def quantised(q: Vec3, resolution: Vec3, q_min: Vec3 | None = None, q_max: Vec3 | None = None) -> Vec3:
    """The encoders' angles: the nearest whole multiple of each resolution (0: exact), within [q_min, q_max] where
    given (at an end stop, the nearest multiple inside the range).

    Parameters
    ----------
    q : tuple of 3 float
        Joint angles, rad.
    resolution : tuple of 3 float
        Each encoder's count, rad (0: exact).
    q_min, q_max : tuple of 3 float, optional
        The joint ranges, rad; None: no bound on that side.

    Returns
    -------
    tuple of 3 float
        rad.
    """
    out = []
    for j in range(3):
        r = resolution[j]
        if r <= 0.0:
            out.append(q[j])
            continue
        k = math.floor(q[j] / r + 0.5)
        if q_max is not None and k * r > q_max[j]:
            k = math.floor(q_max[j] / r)
        if q_min is not None and k * r < q_min[j]:
            k = math.ceil(q_min[j] / r)
        out.append(k * r)
    return out[0], out[1], out[2]


def differenced(q_now: Vec3, q_before: Vec3, h: float) -> Vec3:
    """The velocity a drive without tachometer reports: (q_k - q_(k-1)) / h of its (quantised) readings.

    Parameters
    ----------
    q_now, q_before : tuple of 3 float
        The readings now and one communication step before, rad.
    h : float
        The communication step, s.

    Returns
    -------
    tuple of 3 float
        rad/s.
    """
    return (q_now[0] - q_before[0]) / h, (q_now[1] - q_before[1]) / h, (q_now[2] - q_before[2]) / h


def measured(drive: Drive, x: State, before: tuple[float, ...] | None, h: float, q_min: Vec3, q_max: Vec3
             ) -> State:
    """What the drive reports for the state x: the encoders' angles (within the joint ranges) and the exact
    velocity, or the backward difference of the angles over h from the report ``before`` (0 where there is none
    yet, as at power-up).

    Parameters
    ----------
    drive : Drive
        The encoders' resolution and the velocity output.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    before : tuple of float or None
        The previous report (its angles first, rad); None at power-up.
    h : float
        The communication step, s (for the difference only).
    q_min, q_max : tuple of 3 float
        The joint ranges, rad.

    Returns
    -------
    tuple of 6 float
        The reported (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    """
    q = quantised(x[:3], drive.resolution, q_min, q_max)
    if drive.velocity_output == "exact":
        return (q[0], q[1], q[2], x[3], x[4], x[5])
    qd = ZERO if before is None else differenced(q, (before[0], before[1], before[2]), h)
    return (q[0], q[1], q[2], qd[0], qd[1], qd[2])


# ---- the drive smoothed for an optimiser (the benchmark's optimum) --------------------------------------------

SMOOTH_SPEED = 0.01  # rad/s: the Coulomb sign is tanh(q' / this), the speed under which metrics call a joint at rest


def smooth_acceleration(model: dynamics.ArmModel, drive: Drive, x, tau, tanh=math.tanh,
                        mass_and_bias=dynamics.mass_and_bias, eps: float = SMOOTH_SPEED):
    """q'' of the arm with friction and armature, the Coulomb sign smoothed to tanh(q' / eps), for a solver that
    needs derivatives: (D + diag(J_m)) q'' = tau - h - g - b q' - F tanh(q' / eps). Written for any number type
    (``tanh`` and ``mass_and_bias`` given for it: CasADi's and ``rebound``'s for symbols). Away from rest
    (|q'| >> eps) it is the plant's slipping motion; below eps the Coulomb torque fades to 0 instead of sticking.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction and armature (its lag and encoders play no part).
    x : sequence of 6
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s, of any number type.
    tau : sequence of 3
        Joint torque, N m.
    tanh : callable, optional
        tanh for the number type; default ``math.tanh``.
    mass_and_bias : callable, optional
        ``dynamics.mass_and_bias`` for the number type; default the float one.
    eps : float, optional
        The smoothing speed, rad/s; default ``SMOOTH_SPEED`` (0.01 rad/s).

    Returns
    -------
    tuple of 3
        q'', rad/s^2.
    """
    d, f = mass_and_bias(model, x[:3], x[3:])
    inv = dynamics.invert_symmetric(with_armature(d, drive.armature))
    net = tuple(tau[j] - f[j] - drive.viscous[j] * x[3 + j] - drive.coulomb[j] * tanh(x[3 + j] / eps)
                for j in range(3))
    return dynamics._matvec(inv, net)


def smooth_rk4_step(model: dynamics.ArmModel, drive: Drive, x, tau, h, tanh=math.tanh,
                    mass_and_bias=dynamics.mass_and_bias):
    """One RK4 step of :func:`smooth_acceleration`'s arm under the torque tau held over h.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction and armature (its lag and encoders play no part).
    x : sequence of 6
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s, of any number type.
    tau : sequence of 3
        Joint torque, N m.
    h : float
        The step, s.
    tanh : callable, optional
        tanh for the number type; default ``math.tanh``.
    mass_and_bias : callable, optional
        ``dynamics.mass_and_bias`` for the number type; default the float one.

    Returns
    -------
    tuple of 6
        The state after h (the Coulomb sign smoothed with eps = ``SMOOTH_SPEED``).
    """

    def rate(s):
        a = smooth_acceleration(model, drive, s, tau, tanh, mass_and_bias)
        return (s[3], s[4], s[5], a[0], a[1], a[2])

    return tuple(_rk4(rate, x, h))


def smooth_inverse_dynamics(model: dynamics.ArmModel, drive: Drive, q, qd, qdd, tanh=math.tanh,
                            mass_and_bias=dynamics.mass_and_bias, eps: float = SMOOTH_SPEED):
    """The torque that gives q'' at (q, q') on :func:`smooth_acceleration`'s arm:
    (D + diag(J_m)) q'' + h + g + b q' + F tanh(q' / eps).

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    drive : Drive
        Each joint's friction and armature (its lag and encoders play no part).
    q, qd, qdd : sequence of 3
        Angles (rad), velocities (rad/s) and accelerations (rad/s^2), of any number type.
    tanh : callable, optional
        tanh for the number type; default ``math.tanh``.
    mass_and_bias : callable, optional
        ``dynamics.mass_and_bias`` for the number type; default the float one.
    eps : float, optional
        The smoothing speed, rad/s; default ``SMOOTH_SPEED`` (0.01 rad/s).

    Returns
    -------
    tuple of 3
        N m.
    """
    d, f = mass_and_bias(model, q, qd)
    a = dynamics._matvec(with_armature(d, drive.armature), qdd)
    return tuple(a[j] + f[j] + drive.viscous[j] * qd[j] + drive.coulomb[j] * tanh(qd[j] / eps) for j in range(3))


def smoothed(drive: Drive):
    """The dynamics API a controller's model uses (``rk4_step``, ``inverse_dynamics``, ``inverse_mass_matrix``,
    ``gravity``, each taking the ``ArmModel`` first, as ``puma_plant.dynamics``'s do), for the arm with ``drive``'s
    friction and armature, smoothed as :func:`smooth_acceleration` says; ``dynamics`` itself for a rigid drive.

    Parameters
    ----------
    drive : Drive
        The arm's drive.

    Returns
    -------
    module or types.SimpleNamespace
        ``dynamics`` where ``drive.rigid``; else a namespace of those four functions.
    """

    if drive.rigid:
        return dynamics

    return types.SimpleNamespace(
        rk4_step=lambda model, x, u, h: smooth_rk4_step(model, drive, x, u, h),
        inverse_dynamics=lambda model, q, qd, qdd: smooth_inverse_dynamics(model, drive, q, qd, qdd),
        inverse_mass_matrix=lambda model, q: dynamics.invert_symmetric(
            with_armature(dynamics.mass_matrix(model, q), drive.armature)),
        gravity=dynamics.gravity)
