"""The terminal PI stage of Section II-D and its default gain rule.

Per joint: u = sat(kp e_p + kd e_v + I), I' = ki_p e_p + ki_v e_v, with e_p = q_f - q, e_v = q_f' - q'
(footnote 5: P + I on position and velocity error, plus D). The integrator is updated once per sample
(forward Euler) and starts at the holding torque g_j(q_f), so the hand-off is bumpless; it is clamped
(anti-windup) while the output saturates in the direction of the error.

The default gain rule (used when no gains are given) places each joint's three poles at -omega for its
own inertia D_jj(q_f) and gravity stiffness dg_j/dq_j(q_f), and picks omega from the *coupled*
linearised plant sampled with a zero-order hold at the sample period under the same discrete PI
(see ``default_gains``). It needs numpy and scipy only.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from puma_plant import dynamics
from scipy.linalg import expm

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PIGains:
    """Gains per joint: kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad)."""

    kp: Vec3
    ki_p: Vec3
    ki_v: Vec3
    kd: Vec3


def pi_output(j: int, g: PIGains, e_p: float, e_v: float, integ: float) -> float:
    """Unsaturated PI + D torque of joint j (0-based), N m."""
    return g.kp[j] * e_p + g.kd[j] * e_v + integ


def pi_update(
    j: int, g: PIGains, e_p: float, e_v: float, integ: float, u_raw: float, u_min: float, u_max: float, dt: float
) -> tuple[float, float]:
    """Saturated torque and the next integrator value (clamped while winding further into saturation)."""
    u = min(max(u_raw, u_min), u_max)
    rate = g.ki_p[j] * e_p + g.ki_v[j] * e_v
    if (u_raw >= u_max and rate > 0.0) or (u_raw <= u_min and rate < 0.0):
        rate = 0.0
    return u, min(max(integ + dt * rate, u_min), u_max)


def full(s: tuple[float, ...]) -> np.ndarray:
    """The 3x3 matrix of a symmetric upper triangle (d11, d12, d13, d22, d23, d33)."""
    a, b, c, d, e, f = s
    return np.array([[a, b, c], [b, d, e], [c, e, f]])


def linearised(model: dynamics.ArmModel, q_target: Vec3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """D, G and the state-space (A, B) of the plant linearised at (q_f, q' = 0, u = g(q_f)).

    State (dq, dq'), input du: dq'' = D^-1 (du - G dq); the Coriolis terms are quadratic in q' and vanish.
    """
    D = full(dynamics.mass_matrix(model, q_target))
    G = np.array(dynamics.gravity_gradient(model, q_target))
    Dinv = np.linalg.inv(D)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Dinv @ G, np.zeros((3, 3))]])
    B = np.vstack([np.zeros((3, 3)), Dinv])
    return D, G, A, B


def loop_matrix(Ad: np.ndarray, Bd: np.ndarray, g: PIGains, dt: float, coupling: str = "gauss-seidel",
                scale=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Closed-loop matrix of the sampled plant (Ad, Bd) under the discrete PI of :func:`pi_update` (unsaturated).

    States (dq, dq', I) and, for ``jacobi``, the torque deviation the plant holds (the previous sample's output).
    Joint j's controller output is multiplied by scale[j] (a gain or phase perturbation, for margins).
    """
    K = np.zeros((3, 6))
    K[:, :3], K[:, 3:] = np.diag(g.kp), np.diag(g.kd)  # u = -K x + I  (e = -x)
    Ki = np.zeros((3, 6))
    Ki[:, :3], Ki[:, 3:] = np.diag(g.ki_p), np.diag(g.ki_v)
    sc = np.asarray(scale)
    n = 9 if coupling == "gauss-seidel" else 12
    M = np.zeros((n, n), dtype=complex if np.iscomplexobj(sc) else float)
    BS = Bd * sc  # Bd @ diag(scale)
    if coupling == "gauss-seidel":
        M[:6, :6] = Ad - BS @ K
        M[:6, 6:9] = BS
    else:
        M[:6, :6] = Ad
        M[:6, 9:12] = Bd
        M[9:12, :6] = -(sc[:, None] * K)
        M[9:12, 6:9] = np.diag(sc)
    M[6:9, :6] = -dt * Ki
    M[6:9, 6:9] = np.eye(3)
    return M


def sampled_closed_loop(model: dynamics.ArmModel, q_target: Vec3, g: PIGains, dt: float) -> np.ndarray:
    """Closed-loop matrix of [dq, dq', I] for the plant linearised at (q_f, 0, g(q_f)), ZOH at dt, no delay."""
    _, _, A, B = linearised(model, q_target)
    M = expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    return loop_matrix(M[:6, :6], M[:6, 6:], g, dt)


def spectral_radius(m: np.ndarray) -> float:
    return float(max(abs(np.linalg.eigvals(m))))


def triple_pole_gains(model: dynamics.ArmModel, q_target: Vec3, omega: float | Vec3) -> PIGains:
    """Per-joint gains placing each decoupled joint's three poles at -omega_j (rad/s).

    The joint model is D_jj(q_f) e'' + dg_j/dq_j(q_f) e = u: inertia with the other joints locked.
    """
    omegas = (omega,) * 3 if isinstance(omega, int | float) else tuple(omega)
    d = dynamics.mass_matrix(model, q_target)
    inertia = (d[0], d[3], d[5])
    G = dynamics.gravity_gradient(model, q_target)
    kd = tuple(float(3.0 * m * w) for m, w in zip(inertia, omegas, strict=True))
    kp = tuple(float(3.0 * m * w**2 - G[j][j]) for j, (m, w) in enumerate(zip(inertia, omegas, strict=True)))
    ki = tuple(float(m * w**3) for m, w in zip(inertia, omegas, strict=True))
    return PIGains(kp=kp, ki_p=ki, ki_v=(0.0, 0.0, 0.0), kd=kd)  # type: ignore[arg-type]


_RATIOS = tuple(itertools.product((0.5, 0.7, 1.0), repeat=3))
_MARGIN = 1.15  # the chosen bandwidths must stay stable when scaled by this factor up and down


def default_gains(model: dynamics.ArmModel, q_target: Vec3, sample_period: float) -> PIGains:
    """Gains by the documented rule (module docstring): triple poles at -omega_j for D_jj(q_f).

    Candidates omega_j = omega r_j, omega on a geometric grid up to min(100 rad/s, 0.1 / sample_period),
    r_j in {0.5, 0.7, 1}. The fastest candidate (largest product of the omega_j) whose coupled, sampled
    loop is stable, with every omega_j scaled by 1.15 and by 1 / 1.15 as well, is taken.
    Raises ValueError when no candidate passes. Remembered per process (a pure function of its arguments,
    about 3 ms each; every instance of one configuration derives the same gains).
    """
    return _default_gains(model, (float(q_target[0]), float(q_target[1]), float(q_target[2])), float(sample_period))


@functools.lru_cache(maxsize=32)
def _default_gains(model: dynamics.ArmModel, q_target: Vec3, sample_period: float) -> PIGains:

    def stable(omegas: tuple[float, ...]) -> bool:
        gains = triple_pole_gains(model, q_target, omegas)  # type: ignore[arg-type]
        return spectral_radius(sampled_closed_loop(model, q_target, gains, sample_period)) < 1.0

    cap = min(100.0, 0.1 / sample_period)
    candidates = {
        tuple(float(omega) * k for k in r) for omega in np.geomspace(cap / 50.0, cap, 20) for r in _RATIOS
    }
    for omegas in sorted(candidates, key=lambda w: (-math.prod(w), w)):
        if stable(omegas) and all(stable(tuple(w * f for w in omegas)) for f in (_MARGIN, 1.0 / _MARGIN)):
            return triple_pole_gains(model, q_target, omegas)  # type: ignore[arg-type]
    raise ValueError(
        f"no stable default PI gains with margin at q_target = {[round(math.degrees(v), 3) for v in q_target]} deg "
        f"and sample_period = {sample_period} s"
    )
