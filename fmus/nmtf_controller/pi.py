"""The terminal PI stage of Section II-D and its default gain rule.

Per joint: u = sat(kp e_p + kd e_v + I), I' = ki_p e_p + ki_v e_v, with e_p = q_f - q, e_v = q_f' - q'
(footnote 5: P + I on position and velocity error, plus D). The integrator is updated once per sample
(forward Euler) and starts at the holding torque g_j(q_f), so the hand-off is bumpless; it is clamped
(anti-windup) while the output saturates in the direction of the error.

The default gain rule (used when no gains are given) places each joint's three poles at -omega for its
own inertia D_jj(q_f) and gravity stiffness dg_j/dq_j(q_f), then shrinks omega until the *coupled*
linearised plant, sampled with a zero-order hold at the sample period under the same discrete PI,
is stable with margin (spectral radius <= 0.999). It needs numpy and scipy only.
"""

from __future__ import annotations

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


def gravity_stiffness(model: dynamics.ArmModel, q: Vec3, step: float = 1e-6) -> np.ndarray:
    """G = dg/dq at q (N m/rad) by central differences of the closed-form g."""
    G = np.zeros((3, 3))
    for i in range(3):
        qp, qm = list(q), list(q)
        qp[i] += step
        qm[i] -= step
        G[:, i] = (np.array(dynamics.gravity(model, qp)) - np.array(dynamics.gravity(model, qm))) / (2 * step)
    return G


def _full(s: tuple[float, ...]) -> np.ndarray:
    a, b, c, d, e, f = s
    return np.array([[a, b, c], [b, d, e], [c, e, f]])


def sampled_closed_loop(model: dynamics.ArmModel, q_target: Vec3, g: PIGains, dt: float) -> np.ndarray:
    """Closed-loop matrix of [dq, dq', I] for the plant linearised at (q_f, 0, g(q_f)), ZOH at dt."""
    D = _full(dynamics.mass_matrix(model, q_target))
    Dinv = np.linalg.inv(D)
    G = gravity_stiffness(model, q_target)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Dinv @ G, np.zeros((3, 3))]])
    B = np.vstack([np.zeros((3, 3)), Dinv])
    M = expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    Ad, Bd = M[:6, :6], M[:6, 6:]
    K = np.hstack([np.diag(g.kp), np.diag(g.kd)])  # u = -K x + I  (e = -x)
    Ki = np.hstack([np.diag(g.ki_p), np.diag(g.ki_v)])
    top = np.hstack([Ad - Bd @ K, Bd])
    bottom = np.hstack([-dt * Ki, np.eye(3)])
    return np.vstack([top, bottom])


def spectral_radius(m: np.ndarray) -> float:
    return float(max(abs(np.linalg.eigvals(m))))


def triple_pole_gains(model: dynamics.ArmModel, q_target: Vec3, omega: float) -> PIGains:
    """Per-joint gains placing the decoupled joint's poles at -omega (triple)."""
    d = dynamics.mass_matrix(model, q_target)
    inertia = (d[0], d[3], d[5])
    G = gravity_stiffness(model, q_target)
    kd = tuple(3.0 * m * omega for m in inertia)
    kp = tuple(3.0 * m * omega**2 - G[j, j] for j, m in enumerate(inertia))
    ki = tuple(m * omega**3 for m in inertia)
    return PIGains(kp=kp, ki_p=ki, ki_v=(0.0, 0.0, 0.0), kd=kd)  # type: ignore[arg-type]


def default_gains(model: dynamics.ArmModel, q_target: Vec3, sample_period: float) -> PIGains:
    """Gains by the documented rule: omega = min(60 rad/s, 0.08/dt), shrunk until the sampled loop is stable."""
    omega = min(60.0, 0.08 / sample_period)
    for _ in range(60):
        g = triple_pole_gains(model, q_target, omega)
        if spectral_radius(sampled_closed_loop(model, q_target, g, sample_period)) <= 0.999:
            return g
        omega *= 0.85
    raise ValueError(
        f"no stable default PI gains at q_target = {[round(math.degrees(v), 3) for v in q_target]} deg "
        f"and sample_period = {sample_period} s"
    )
