"""The conventional ways to move the arm that the paper argues against, as references for computed torque.

1. **Global-bound trapezoid** (:func:`global_limits`, :func:`trapezoid`). Per-joint velocity and acceleration
   limits v_i, a_i chosen once so that *any* state of the box |q'_i| <= v_i, |q''_i| <= a_i is torque-feasible
   anywhere in the joint ranges with the full payload:

       max_q [ sum_i |D_ji(q)| a_i + |h_j(q, q')|max + |g_j(q)| ] <= u_max_j   for every joint j,

   with |h_j| bounded by sum_i |C_jii| v_i^2 + sum_{i<k} |C_jik + C_jki| v_i v_k (C the Coriolis form
   h_j = q'^T C_j q'), evaluated on a 1 deg grid of (q2, q3) over the joint ranges (D, h and g do not
   depend on q1) with ``puma_plant.dynamics`` itself (vectorised, see ``puma_plant.rebound``), with a 0.1 % margin
   on u_max for maxima between grid points (a 1 deg grid misses a trigonometric maximum by < 4e-5 relative).
   The limits have the
   shapes a_i = s_a A_i, v_i = s_v sqrt(A_i * 1 rad), A_i = u_max_i / max_q D_ii(q); the split of the torque
   left after gravity between the acceleration and the velocity terms is one number rho (rho = 1: all to
   acceleration): s_v^2 = (1 - rho) S_v with S_v the largest s_v^2 feasible with s_a = 0, then the largest
   feasible s_a. rho is picked per move, the one of 0.02 ... 0.98 giving the shortest profile: a choice in the
   baseline's favour. The profile is the phase-synchronised trapezoid along the straight joint-space line
   q = q0 + s (qf - q0): every joint starts, cruises and stops together.
2. **TOPP-RA** (:func:`toppra_reference`): the time-optimal parametrisation of the same straight line under the
   exact torque bounds of the arm as it is (``toppra.constraint.JointTorqueConstraint`` with
   ``puma_plant.dynamics`` as the inverse dynamics, interpolation discretisation, 200 path segments, constant
   path acceleration between grid points).
3. **Ruckig** (:func:`ruckig_reference`): jerk-limited time-optimal state-to-state profiles with the global
   limits of 1. and a jerk limit a_i / ``jerk_time`` (default 20 ms to full acceleration), time-synchronised
   (Ruckig's default): the motion users get from today's online trajectory generators.

A :class:`Reference` evaluates q, q', q'' at any time (at rest at the target after its duration). TOPP-RA needs
the ``peers`` extra (``pip install .[peers]``: toppra, ruckig); the trapezoid needs nothing.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from puma_plant import dynamics
from puma_plant.params import Puma600
from puma_plant.rebound import numpy_dynamics

try:  # the peers extra; the rows that need it are skipped without it (``cases.have``)
    import ruckig
except ImportError:
    ruckig = None

Vec3 = tuple[float, float, float]
Sample = tuple[np.ndarray, np.ndarray, np.ndarray]  # q, q', q'' at one time

GRID_DEG = 1.0  # deg, grid of (q2, q3) for the worst-case torques
RHOS = tuple(np.round(np.arange(0.02, 0.99, 0.02), 2))
JERK_TIME = 0.02  # s: Ruckig's jerk limit is a_i / JERK_TIME
TOPPRA_SEGMENTS = 200


@dataclass(frozen=True)
class Reference:
    """A planned motion: ``sample(t)`` gives (q, q', q'') as arrays; after ``duration`` the target at rest."""

    name: str
    duration: float  # s
    sample: Callable[[float], Sample]
    plan_seconds: float  # wall time the planner took (offline, once per move)
    info: dict = field(default_factory=dict)


# ---- worst-case torques over the joint ranges ----------------------------------------------------------------

PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # (i, k) of the Coriolis bound terms |v_i| |v_k|
GRID_MARGIN = 1e-3  # the limits use u_max (1 - GRID_MARGIN): covers the maxima falling between grid points


@dataclass(frozen=True)
class WorstCase:
    """Per grid pose (last axis): |D_ji|, the Coriolis bound coefficients, |g_j| (full payload), and the torque
    per unit of the two limit scales."""

    abs_d: np.ndarray  # (3, 3, n)
    coriolis: np.ndarray  # (3, 6, n): |h_j| <= sum_p coriolis[j, p] |v_i| |v_k|, (i, k) = PAIRS[p]
    abs_g: np.ndarray  # (3, n)
    u_max: np.ndarray  # (3,)
    max_dii: np.ndarray  # (3,)
    acc_unit: np.ndarray  # (3, n): A_j(q), torque of the acceleration terms per unit s_a
    vel_unit: np.ndarray  # (3, n): B_j(q), torque bound of the velocity terms per unit s_v^2

    @property
    def a_hat(self) -> np.ndarray:
        return self.u_max / self.max_dii

    @property
    def v_hat(self) -> np.ndarray:
        return np.sqrt(self.a_hat)


def _velocity_bound(coriolis: np.ndarray, v: np.ndarray) -> np.ndarray:
    return sum(coriolis[:, p] * (v[i] * v[k]) for p, (i, k) in enumerate(PAIRS))


def worst_case(arm: Puma600, grid_deg: float = GRID_DEG) -> WorstCase:
    """Evaluate D, the Coriolis form and g on a grid of (q2, q3) covering the joint ranges."""
    nd = numpy_dynamics()
    m = dynamics.ArmModel.from_params(arm)
    (_, lo2, lo3), (_, hi2, hi3) = arm.q_min, arm.q_max
    step = math.radians(grid_deg)
    q2 = np.append(np.arange(lo2, hi2, step), hi2)
    q3 = np.append(np.arange(lo3, hi3, step), hi3)
    g2, g3 = (a.ravel() for a in np.meshgrid(q2, q3))
    zero = np.zeros_like(g2)
    t = [np.broadcast_to(v, g2.shape) for v in nd._terms(m, g2, g3, zero, zero, zero)]
    d = np.array([[t[0], t[1], t[2]], [t[1], t[3], t[4]], [t[2], t[4], t[5]]])
    g = np.array(t[6:9])

    def h(w: tuple[float, float, float]) -> np.ndarray:
        return np.array(nd._terms(m, g2, g3, *(np.full_like(g2, v) for v in w))[6:9]) - g

    unit = [tuple(1.0 if k == i else 0.0 for k in range(3)) for i in range(3)]
    hi = [h(e) for e in unit]  # C_jii
    cor = np.zeros((3, len(PAIRS), g2.size))
    for p, (i, k) in enumerate(PAIRS):
        if i == k:
            cor[:, p] = np.abs(hi[i])
        else:
            both = h(tuple(unit[i][n] + unit[k][n] for n in range(3)))
            cor[:, p] = np.abs(both - hi[i] - hi[k])  # |C_jik + C_jki|
    u_max = np.array(arm.u_max) * (1.0 - GRID_MARGIN)
    max_dii = d[[0, 1, 2], [0, 1, 2]].max(axis=1)
    a_hat = u_max / max_dii
    acc = np.einsum("jin,i->jn", np.abs(d), a_hat)
    vel = _velocity_bound(cor, np.sqrt(a_hat))
    return WorstCase(np.abs(d), cor, np.abs(g), u_max, max_dii, acc, vel)


@dataclass(frozen=True)
class GlobalLimits:
    """Joint velocity (rad/s) and acceleration (rad/s^2) limits valid everywhere with the full payload."""

    v: np.ndarray
    a: np.ndarray
    rho: float  # share of the torque left after gravity given to the acceleration terms


def global_limits(wc: WorstCase, rho: float) -> GlobalLimits:
    """The limits for one split rho in (0, 1) (module docstring)."""
    room = wc.u_max[:, None] - wc.abs_g
    if np.any(room <= 0.0):
        raise ValueError("gravity alone exceeds a torque bound somewhere in the joint ranges")
    sv2 = (1.0 - rho) * float(np.min(room / wc.vel_unit))
    sa = float(np.min((room - sv2 * wc.vel_unit) / wc.acc_unit))
    return GlobalLimits(v=math.sqrt(sv2) * wc.v_hat, a=sa * wc.a_hat, rho=float(rho))


def worst_torque(wc: WorstCase, lim: GlobalLimits) -> np.ndarray:
    """The bound on |u_j| over the grid and the box |q'| <= v, |q''| <= a, per joint (3,): at most u_max."""
    acc = np.einsum("jin,i->jn", wc.abs_d, lim.a)
    return (acc + _velocity_bound(wc.coriolis, lim.v) + wc.abs_g).max(axis=1)


@cache
def full_load_worst_case(arm: Puma600) -> WorstCase:
    """The worst case of ``arm`` carrying its full load (cached per arm)."""
    return worst_case(arm.with_payload(arm.full_load_mass))


# ---- synchronised trapezoid along the straight line ----------------------------------------------------------

def _line_limits(q0: np.ndarray, qf: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """Limits on the path parameter s in [0, 1] from per-joint limits: (s' max, s'' max)."""
    d = np.abs(qf - q0)
    moving = d > 0.0
    return float(np.min(v[moving] / d[moving])), float(np.min(a[moving] / d[moving]))


def trapezoid_times(vs: float, as_: float) -> tuple[float, float]:
    """(acceleration time, total time) of the rest-to-rest trapezoid in s over [0, 1]."""
    if vs * vs >= as_:  # triangle: the velocity limit is never reached
        ta = math.sqrt(1.0 / as_)
        return ta, 2.0 * ta
    ta = vs / as_
    return ta, 1.0 / vs + ta


def _line_reference(q0: np.ndarray, qf: np.ndarray, s_of_t: Callable[[float], tuple[float, float, float]]):
    d = qf - q0

    def sample(t: float) -> Sample:
        s, sd, sdd = s_of_t(t)
        return q0 + s * d, sd * d, sdd * d

    return sample


def trapezoid(q0: Vec3, qf: Vec3, limits: GlobalLimits) -> Reference:
    """The phase-synchronised trapezoid from q0 to qf at rest under ``limits``."""
    t_start = time.perf_counter()
    q0a, qfa = np.array(q0, float), np.array(qf, float)
    vs, as_ = _line_limits(q0a, qfa, limits.v, limits.a)
    ta, total = trapezoid_times(vs, as_)
    peak = as_ * ta
    cruise = total - 2.0 * ta

    def s_of_t(t: float) -> tuple[float, float, float]:
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= total:
            return 1.0, 0.0, 0.0
        if t < ta:
            return 0.5 * as_ * t * t, as_ * t, as_
        if t <= ta + cruise:
            return 0.5 * as_ * ta * ta + peak * (t - ta), peak, 0.0
        r = total - t
        return 1.0 - 0.5 * as_ * r * r, as_ * r, -as_

    ref = _line_reference(q0a, qfa, s_of_t)
    return Reference("trapezoid", total, ref, time.perf_counter() - t_start,
                     {"v": limits.v.tolist(), "a": limits.a.tolist(), "rho": limits.rho})


def best_global_limits(q0: Vec3, qf: Vec3, wc: WorstCase) -> GlobalLimits:
    """The split rho in RHOS whose synchronised trapezoid from q0 to qf is shortest."""
    q0a, qfa = np.array(q0, float), np.array(qf, float)
    best = None
    for rho in RHOS:
        lim = global_limits(wc, float(rho))
        total = trapezoid_times(*_line_limits(q0a, qfa, lim.v, lim.a))[1]
        if best is None or total < best[0]:
            best = (total, lim)
    return best[1]  # type: ignore[index]


# ---- TOPP-RA -------------------------------------------------------------------------------------------------

def toppra_reference(q0: Vec3, qf: Vec3, arm: Puma600, segments: int = TOPPRA_SEGMENTS) -> Reference:
    """Time-optimal parametrisation of the straight line under the exact torque bounds (needs toppra)."""
    import toppra as ta  # here: the peers extra, 1 s to import, for the TOPP-RA rows alone

    logging.getLogger("toppra").setLevel(logging.WARNING)
    model = dynamics.ArmModel.from_params(arm)

    def inv_dyn(q, qd, qdd):
        (d11, d12, d13, d22, d23, d33), f = dynamics.mass_and_bias(model, tuple(q), tuple(qd))
        x, y, z = qdd
        return np.array([d11 * x + d12 * y + d13 * z + f[0], d12 * x + d22 * y + d23 * z + f[1],
                         d13 * x + d23 * y + d33 * z + f[2]])

    t_start = time.perf_counter()
    path = ta.SplineInterpolator([0.0, 1.0], np.array([q0, qf], float))
    u_max = np.array(arm.u_max)
    torque = ta.constraint.JointTorqueConstraint(inv_dyn, np.column_stack([-u_max, u_max]), np.zeros(3),
                                              discretization_scheme=ta.constraint.DiscretizationType.Interpolation)
    instance = ta.algorithm.TOPPRA([torque], path, gridpoints=np.linspace(0.0, 1.0, segments + 1),
                           parametrizer="ParametrizeConstAccel")
    traj = instance.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError("TOPP-RA found no parametrisation")
    elapsed = time.perf_counter() - t_start
    total = float(traj.duration)
    qfa = np.array(qf, float)
    zero = np.zeros(3)

    def sample(t: float) -> Sample:
        if t >= total:
            return qfa, zero, zero
        tt = max(t, 0.0)
        return traj(tt, 0), traj(tt, 1), traj(tt, 2)

    return Reference("TOPP-RA", total, sample, elapsed, {"segments": segments})


# ---- Ruckig --------------------------------------------------------------------------------------------------

def _ruckig_input(q0: Vec3, qf: Vec3, limits: GlobalLimits, jerk_time: float):
    inp = ruckig.InputParameter(3)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q0), [0.0] * 3, [0.0] * 3
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(qf), [0.0] * 3, [0.0] * 3
    inp.max_velocity = limits.v.tolist()
    inp.max_acceleration = limits.a.tolist()
    inp.max_jerk = (limits.a / jerk_time).tolist()
    return inp


def ruckig_reference(q0: Vec3, qf: Vec3, limits: GlobalLimits, jerk_time: float = JERK_TIME) -> Reference:
    """Ruckig's jerk-limited, time-synchronised profile under ``limits`` (needs ruckig)."""
    t_start = time.perf_counter()
    inp = _ruckig_input(q0, qf, limits, jerk_time)
    traj = ruckig.Trajectory(3)
    result = ruckig.Ruckig(3).calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise RuntimeError(f"Ruckig failed: {result}")
    elapsed = time.perf_counter() - t_start
    total = float(traj.duration)
    qfa, zero = np.array(qf, float), np.zeros(3)

    def sample(t: float) -> Sample:
        if t >= total:
            return qfa, zero, zero
        p, v, a = traj.at_time(max(t, 0.0))
        return np.array(p), np.array(v), np.array(a)

    return Reference("Ruckig", total, sample, elapsed,
                     {"jerk_time": jerk_time, "jerk": (limits.a / jerk_time).tolist()})


def ruckig_update_seconds(q0: Vec3, qf: Vec3, limits: GlobalLimits, sample_period: float,
                          jerk_time: float = JERK_TIME) -> tuple[list[float], list[float]]:
    """Wall time of ``Ruckig.update`` run online, one call per sample, over the whole move: (calls that computed
    a trajectory, calls that only sampled it). Ruckig plans again only when its input changes."""
    otg = ruckig.Ruckig(3, sample_period)
    inp, out = _ruckig_input(q0, qf, limits, jerk_time), ruckig.OutputParameter(3)
    planned, sampled, result = [], [], ruckig.Result.Working
    while result == ruckig.Result.Working:
        t0 = time.perf_counter()
        result = otg.update(inp, out)
        (planned if out.new_calculation else sampled).append(time.perf_counter() - t0)
        out.pass_to_input(inp)
    return planned, sampled


def ruckig_replan_seconds(q0: Vec3, qf: Vec3, limits: GlobalLimits, sample_period: float,
                          jerk_time: float = JERK_TIME) -> list[float]:
    """Wall time of ``Ruckig.calculate`` from the current state of the move at every sample: the cost of
    planning again each sample (a target that moves, a disturbance to react to)."""
    otg, inp = ruckig.Ruckig(3), _ruckig_input(q0, qf, limits, jerk_time)
    traj = ruckig.Trajectory(3)
    otg.calculate(inp, traj)
    plan = ruckig.Trajectory(3)
    out = []
    for k in range(int(traj.duration / sample_period)):
        p, v, a = traj.at_time(k * sample_period)
        inp.current_position, inp.current_velocity, inp.current_acceleration = p, v, a
        t0 = time.perf_counter()
        otg.calculate(inp, plan)
        out.append(time.perf_counter() - t0)
    return out
