"""The terminal PI stage of Section II-D and its default gain rule.

Per joint: u = sat(kp e_p + kd e_v + I), I' = ki_p e_p + ki_v e_v, with e_p = q_f - q, e_v = q_f' - q'
(footnote 5: P + I on position and velocity error, plus D). The integrator is updated once per sample
(forward Euler) and starts at the holding torque g_j(q_f), so the hand-off is bumpless; it is clamped
(anti-windup) while the output saturates in the direction of the error.

The gains and the hand-off box (the paper gives no values for either) come from the one gain rule,
:mod:`.pi_design`; this module holds the stage itself and the linear loop it closes. It needs numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from puma_plant import dynamics

from .choices import check_coupling

Vec3 = tuple[float, float, float]

@dataclass(frozen=True, slots=True)
class PIGains:
    """Gains per joint: kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad)."""

    kp: Vec3
    ki_p: Vec3
    ki_v: Vec3
    kd: Vec3


def pi_output(j: int, g: PIGains, e_p: float, e_v: float, integ: float) -> float:
    """Unsaturated PI + D torque of joint j (0-based), N m.

    Parameters
    ----------
    j : int
        Joint, 0-based.
    g : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    e_p : float
        q_f - q, rad.
    e_v : float
        q_f' - q', rad/s.
    integ : float
        The integrator I, N m.

    Returns
    -------
    float
        kp e_p + kd e_v + I, N m.
    """
    return g.kp[j] * e_p + g.kd[j] * e_v + integ


def pi_update(
    j: int, g: PIGains, e_p: float, e_v: float, integ: float, u_raw: float, u_min: float, u_max: float, dt: float,
    dead_band: float = 0.0,
) -> tuple[float, float]:
    """Saturated torque and the next integrator value (clamped while winding further into saturation, and held
    while |e_p| <= ``dead_band``).

    Parameters
    ----------
    j : int
        Joint, 0-based.
    g : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    e_p : float
        q_f - q, rad.
    e_v : float
        q_f' - q', rad/s.
    integ : float
        The integrator I, N m.
    u_raw : float
        :func:`pi_output`, N m.
    u_min, u_max : float
        Torque bounds, N m.
    dt : float
        Sample period, s.
    dead_band : float, optional
        rad: the integrator holds while |e_p| <= this (an encoder's count: an angle within it is the best the
        encoder resolves, and integrating the count's rounding only hunts); 0 (the default): never.

    Returns
    -------
    u : float
        u_raw clipped to [u_min, u_max], N m.
    integ : float
        The integrator after one forward-Euler sample, also clipped to [u_min, u_max], N m.
    """
    u = min(max(u_raw, u_min), u_max)
    rate = g.ki_p[j] * e_p + g.ki_v[j] * e_v
    if ((u_raw >= u_max and rate > 0.0) or (u_raw <= u_min and rate < 0.0)
            or (dead_band > 0.0 and abs(e_p) <= dead_band)):
        rate = 0.0
    return u, min(max(integ + dt * rate, u_min), u_max)


def full(s: tuple[float, ...]) -> np.ndarray:
    """The 3x3 matrix of a symmetric upper triangle (d11, d12, d13, d22, d23, d33).

    Parameters
    ----------
    s : tuple of 6 float
        The upper triangle (any unit).

    Returns
    -------
    numpy.ndarray
        Shape (3, 3), symmetric.
    """
    a, b, c, d, e, f = s
    return np.array([[a, b, c], [b, d, e], [c, e, f]])


def linearised(model: dynamics.ArmModel, q_target: Vec3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """D, G and the state-space (A, B) of the plant linearised at (q_f, q' = 0, u = g(q_f)).

    State (dq, dq'), input du: dq'' = D^-1 (du - G dq); the Coriolis terms are quadratic in q' and vanish.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants, payload included.
    q_target : tuple of 3 float
        Target angles q_f, rad.

    Returns
    -------
    D : numpy.ndarray
        D(q_f), (3, 3), kg m^2.
    G : numpy.ndarray
        dg/dq(q_f), (3, 3), N m/rad.
    A : numpy.ndarray
        (6, 6): [[0, I], [-D^-1 G, 0]], 1/s^2 in the lower left.
    B : numpy.ndarray
        (6, 3): [[0], [D^-1]], rad/s^2 per N m.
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

    Parameters
    ----------
    Ad, Bd : numpy.ndarray
        The plant sampled at dt, (6, 6) and (6, 3).
    g : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    scale : sequence of 3 float or complex
        Factor on each joint's controller output.

    Returns
    -------
    numpy.ndarray
        (9, 9) for gauss-seidel, (12, 12) for jacobi; complex where ``scale`` is.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    check_coupling(coupling)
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


def spectral_radius(m: np.ndarray) -> float:
    """The largest |eigenvalue| of m: a sampled loop is stable where it is < 1.

    Parameters
    ----------
    m : numpy.ndarray
        A square matrix.

    Returns
    -------
    float
        max_i |lambda_i(m)|.
    """
    return float(max(abs(np.linalg.eigvals(m))))
