"""Closed-form Lagrangian dynamics of PUMA 600 joints 1-3: D(q) q'' + h(q, q') + g(q) = u.

The expressions were derived from Paul's trace formula
``D_ij = sum_p tr(dT_p/dq_j J_p dT_p/dq_i^T)`` with each link's 4x4 pseudo-inertia J_p about its own
frame origin (``tools/derive_dynamics.py`` re-derives them with sympy), and lumped into the few
constants of :class:`ArmModel`. The Coriolis/centrifugal vector comes from the Christoffel symbols of
D: ``h = D'(q, q') q' - 1/2 [q'^T dD/dq_i q']_i``. D depends on q2 and q3 only.

Everything here is plain Python floats (no numpy) so one step costs a few microseconds;
the controller's internal model calls the same functions. Units: rad, rad/s, N m, kg, m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import time_grid
from .params import Puma600

Vec3 = tuple[float, float, float]
MIN_STEP = 1e-6  # s: the shortest integration step the plant accepts (integrator.max_step, plant.max_step)
Sym3 = tuple[float, float, float, float, float, float]  # (m11, m12, m13, m22, m23, m33)


@dataclass(frozen=True, slots=True)
class ArmModel:
    """Lumped inertial constants of the arm with its payload folded into link 3."""

    c0: float  # D11 constant part, kg m^2
    c1: float  # D11 cos(2 q2)
    c2: float  # D11 sin(2 q2)
    c3: float  # D11 cos(2 (q2 + q3))
    kc: float  # a2 m3 x3: D11, D22, D23 terms in cos q3
    ks: float  # a2 m3 z3: same in sin q3
    e1: float  # D12 sin q2
    e2: float  # D12 cos q2
    e3: float  # D12, D13 sin(q2 + q3)
    e4: float  # D12, D13 cos(q2 + q3)
    f0: float  # D22 constant part
    f1: float  # D23 constant part and D33
    g2c: float  # g2 cos q2 coefficient (N m)
    g2s: float  # g2 sin q2 coefficient
    g3c: float  # g2, g3 cos(q2 + q3) coefficient
    g3s: float  # g2, g3 sin(q2 + q3) coefficient

    @classmethod
    def from_params(cls, p: Puma600) -> ArmModel:
        """Lump the link data (and the point-mass payload on z3) into the closed-form constants.

        Parameters
        ----------
        p : Puma600
            The arm's parameters (``params.load_puma600``) with the payload it carries.

        Returns
        -------
        ArmModel
            The constants: kg m^2 for the inertia terms (c0 .. f1), N m for the gravity ones (g2c .. g3s).
        """
        l1, l2, l3 = p.links
        d2, a2 = l2.d, l2.a
        jxx1, _, jzz1 = l1.second_moments
        jxx2, jyy2, jzz2 = l2.second_moments
        jxx3, jyy3, jzz3 = l3.second_moments
        m2 = l2.mass
        mx2, my2, mz2 = (m2 * c for c in l2.com)
        # payload: point mass on z3 at `offset` adds to link 3's mass, first moment and int z^2 dm
        mp, off = p.payload.mass, p.payload.offset
        m3 = l3.mass + mp
        mx3, my3 = l3.mass * l3.com[0], l3.mass * l3.com[1]
        mz3 = l3.mass * l3.com[2] + mp * off
        jzz3 = jzz3 + mp * off * off
        m23 = m2 + m3
        g0 = p.gravity
        return cls(
            c0=jxx1 + jzz1 + 0.5 * (jxx2 + jyy2) + jzz2 + 0.5 * (jxx3 + jzz3) + jyy3
            + 0.5 * a2 * a2 * m23 + a2 * mx2 + 2.0 * d2 * (my3 + mz2) + d2 * d2 * m23,
            c1=0.5 * (jxx2 - jyy2) + 0.5 * a2 * a2 * m23 + a2 * mx2,
            c2=-a2 * my2,
            c3=0.5 * (jxx3 - jzz3),
            kc=a2 * mx3,
            ks=a2 * mz3,
            e1=a2 * (my3 + mz2) + a2 * d2 * m23 + d2 * mx2,
            e2=d2 * my2,
            e3=d2 * mx3,
            e4=-d2 * mz3,
            f0=jxx2 + jyy2 + jxx3 + jzz3 + a2 * a2 * m23 + 2.0 * a2 * mx2,
            f1=jxx3 + jzz3,
            g2c=-g0 * (a2 * m23 + mx2),
            g2s=g0 * my2,
            g3c=-g0 * mx3,
            g3s=-g0 * mz3,
        )


def _terms(m: ArmModel, q2: float, q3: float, w1: float, w2: float, w3: float) -> tuple[float, ...]:
    """D(q) upper triangle and f = h + g, fused in one pass (the hot path of every step)."""
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s23, c23 = s2 * c3 + c2 * s3, c2 * c3 - s2 * s3
    s223, c223 = s2 * c23 + c2 * s23, c2 * c23 - s2 * s23  # sin, cos of 2 q2 + q3
    sin2q2, cos2q2 = 2.0 * s2 * c2, c2 * c2 - s2 * s2
    sin2q23 = 2.0 * s23 * c23
    kc, ks, e3, e4 = m.kc, m.ks, m.e3, m.e4
    # D(q)
    d11 = (m.c0 + m.c1 * cos2q2 + m.c2 * sin2q2 + m.c3 * (c23 * c23 - s23 * s23)
           + kc * (c3 + c223) + ks * (s3 + s223))
    d13 = e3 * s23 + e4 * c23
    d12 = m.e1 * s2 + m.e2 * c2 + d13
    d23 = m.f1 + kc * c3 + ks * s3
    d22 = m.f0 + 2.0 * (d23 - m.f1)
    # nonzero partial derivatives of D (D does not depend on q1)
    p13 = e3 * c23 - e4 * s23  # dD13/dq2 = dD13/dq3 = dD12/dq3
    p12_2 = m.e1 * c2 - m.e2 * s2 + p13  # dD12/dq2
    p23_3 = -kc * s3 + ks * c3  # dD23/dq3; dD22/dq3 = 2 p23_3
    p11_3 = -2.0 * m.c3 * sin2q23 - kc * (s3 + s223) + ks * (c3 + c223)
    p11_2 = -2.0 * m.c1 * sin2q2 + 2.0 * m.c2 * cos2q2 - 2.0 * m.c3 * sin2q23 - 2.0 * kc * s223 + 2.0 * ks * c223
    # h = D' w - 1/2 [w^T dD/dq_i w]_i, with D' = dD/dq2 w2 + dD/dq3 w3
    dd12 = p12_2 * w2 + p13 * w3
    dd13 = p13 * (w2 + w3)
    dd23 = p23_3 * w3
    h1 = (p11_2 * w2 + p11_3 * w3) * w1 + dd12 * w2 + dd13 * w3
    h2 = (dd12 * w1 + 2.0 * dd23 * w2 + dd23 * w3
          - (0.5 * p11_2 * w1 * w1 + p12_2 * w1 * w2 + p13 * w1 * w3))
    h3 = dd13 * w1 + dd23 * w2 - (0.5 * p11_3 * w1 * w1 + p13 * w1 * (w2 + w3) + p23_3 * (w2 * w2 + w2 * w3))
    # g(q)
    g3 = m.g3c * c23 + m.g3s * s23
    g2 = m.g2c * c2 + m.g2s * s2 + g3
    return d11, d12, d13, d22, d23, m.f1, h1, h2 + g2, h3 + g3


def invert_symmetric(d: Sym3) -> Sym3:
    """Inverse of a symmetric 3x3 matrix given and returned as its upper triangle.

    Parameters
    ----------
    d : tuple of 6 float
        Upper triangle (d11, d12, d13, d22, d23, d33) of a nonsingular matrix (D(q): kg m^2).

    Returns
    -------
    tuple of 6 float
        Upper triangle of its inverse, in the inverse unit (for D: 1/(kg m^2)).
    """
    d11, d12, d13, d22, d23, d33 = d
    a11 = d22 * d33 - d23 * d23
    a12 = d13 * d23 - d12 * d33
    a13 = d12 * d23 - d13 * d22
    r = 1.0 / (d11 * a11 + d12 * a12 + d13 * a13)
    return (a11 * r, a12 * r, a13 * r, (d11 * d33 - d13 * d13) * r, (d12 * d13 - d11 * d23) * r,
            (d11 * d22 - d12 * d12) * r)


def solve_spd(a: list[list[float]], b: list[float]) -> list[float]:
    """x of a x = b for a small symmetric positive definite a (n <= 3: a principal block of D or of D^-1), by
    Gaussian elimination without pivoting.

    Parameters
    ----------
    a : list of n list of n float
        The matrix (not modified).
    b : list of n float
        The right-hand side (not modified).

    Returns
    -------
    list of n float
        x, in the unit of b over that of a (for D and a torque: rad/s^2).
    """
    n = len(b)
    a = [row[:] for row in a]
    b = b[:]
    for k in range(n):
        for r in range(k + 1, n):
            factor = a[r][k] / a[k][k]
            for c in range(k, n):
                a[r][c] -= factor * a[k][c]
            b[r] -= factor * b[k]
    x = [0.0] * n
    for k in reversed(range(n)):
        x[k] = (b[k] - sum(a[k][c] * x[c] for c in range(k + 1, n))) / a[k][k]
    return x


def _matvec(s: Sym3, v: Vec3) -> Vec3:
    a11, a12, a13, a22, a23, a33 = s
    x, y, z = v
    return a11 * x + a12 * y + a13 * z, a12 * x + a22 * y + a23 * z, a13 * x + a23 * y + a33 * z


def mass_matrix(m: ArmModel, q: Vec3) -> Sym3:
    """The inertia matrix D(q).

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q : tuple of 3 float
        Joint angles, rad.

    Returns
    -------
    tuple of 6 float
        Its upper triangle (d11, d12, d13, d22, d23, d33), kg m^2.
    """
    return _terms(m, q[1], q[2], 0.0, 0.0, 0.0)[:6]  # type: ignore[return-value]


def inverse_mass_matrix(m: ArmModel, q: Vec3) -> Sym3:
    """Upper triangle of D(q)^-1.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q : tuple of 3 float
        Joint angles, rad.

    Returns
    -------
    tuple of 6 float
        (a11, a12, a13, a22, a23, a33), 1/(kg m^2).
    """
    return invert_symmetric(mass_matrix(m, q))


def gravity(m: ArmModel, q: Vec3) -> Vec3:
    """g(q): the gravity torques, the static holding torque at q.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q : tuple of 3 float
        Joint angles, rad.

    Returns
    -------
    tuple of 3 float
        N m.
    """
    return _terms(m, q[1], q[2], 0.0, 0.0, 0.0)[6:]  # type: ignore[return-value]


def gravity_gradient(m: ArmModel, q: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """G = dg/dq (N m/rad), rows i = dg_i/dq: the gravity stiffness, symmetric (g is a gradient), zero for q1.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q : tuple of 3 float
        Joint angles, rad.

    Returns
    -------
    tuple of 3 tuple of 3 float
        Row i is (dg_i/dq1, dg_i/dq2, dg_i/dq3), N m/rad; row 1 and column 1 are 0.
    """
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
    p3 = -m.g3c * s23 + m.g3s * c23
    p2 = -m.g2c * s2 + m.g2s * c2 + p3
    return (0.0, 0.0, 0.0), (0.0, p2, p3), (0.0, p3, p3)


def bias(m: ArmModel, q: Vec3, qd: Vec3) -> Vec3:
    """f(q, q') = h(q, q') + g(q), N m.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    tuple of 3 float
        N m.
    """
    return _terms(m, q[1], q[2], qd[0], qd[1], qd[2])[6:]  # type: ignore[return-value]


def coriolis(m: ArmModel, q: Vec3, qd: Vec3) -> Vec3:
    """h(q, q'), N m: Coriolis and centrifugal torques.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    tuple of 3 float
        N m.
    """
    f, g = bias(m, q, qd), gravity(m, q)
    return f[0] - g[0], f[1] - g[1], f[2] - g[2]


def mass_and_bias(m: ArmModel, q: Vec3, qd: Vec3) -> tuple[Sym3, Vec3]:
    """D(q) and f(q, q') = h + g in one pass over the trigonometry.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    d : tuple of 6 float
        Upper triangle (d11, d12, d13, d22, d23, d33) of D(q), kg m^2.
    f : tuple of 3 float
        h(q, q') + g(q), N m.
    """
    t = _terms(m, q[1], q[2], qd[0], qd[1], qd[2])
    return t[:6], t[6:]  # type: ignore[return-value]


def inverse_dynamics(m: ArmModel, q: Vec3, qd: Vec3, qdd: Vec3) -> Vec3:
    """u = D(q) q'' + h(q, q') + g(q): the torque that gives the acceleration q''.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd, qdd : tuple of 3 float
        Angles (rad), velocities (rad/s) and accelerations (rad/s^2).

    Returns
    -------
    tuple of 3 float
        N m.
    """
    d, f = mass_and_bias(m, q, qd)
    a = _matvec(d, qdd)
    return a[0] + f[0], a[1] + f[1], a[2] + f[2]


def forward_dynamics(m: ArmModel, q: Vec3, qd: Vec3, u: Vec3) -> Vec3:
    """q'' = D(q)^-1 (u - h(q, q') - g(q)): the acceleration the torque u gives.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).
    u : tuple of 3 float
        Joint torques, N m.

    Returns
    -------
    tuple of 3 float
        rad/s^2.
    """
    return _accel(m, q[1], q[2], qd[0], qd[1], qd[2], u)


def _accel(m: ArmModel, q2: float, q3: float, w1: float, w2: float, w3: float, u: Vec3) -> Vec3:
    d11, d12, d13, d22, d23, d33, f1, f2, f3 = _terms(m, q2, q3, w1, w2, w3)
    a11 = d22 * d33 - d23 * d23
    a12 = d13 * d23 - d12 * d33
    a13 = d12 * d23 - d13 * d22
    r = 1.0 / (d11 * a11 + d12 * a12 + d13 * a13)
    x, y, z = (u[0] - f1) * r, (u[1] - f2) * r, (u[2] - f3) * r
    a22 = d11 * d33 - d13 * d13
    a23 = d12 * d13 - d11 * d23
    a33 = d11 * d22 - d12 * d12
    return a11 * x + a12 * y + a13 * z, a12 * x + a22 * y + a23 * z, a13 * x + a23 * y + a33 * z


def potential_energy(m: ArmModel, q: Vec3) -> float:
    """Gravitational potential energy (J) up to a constant; g(q) is its gradient.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q : tuple of 3 float
        Joint angles, rad.

    Returns
    -------
    float
        J, with z measured from the shoulder height (frame 0's origin): the plant's ``energy.potential``.
    """
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
    return m.g2c * s2 - m.g2s * c2 + m.g3c * s23 - m.g3s * c23


def kinetic_energy(m: ArmModel, q: Vec3, qd: Vec3) -> float:
    """1/2 q'^T D(q) q', J.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    float
        J.
    """
    w = _matvec(mass_matrix(m, q), qd)
    return 0.5 * (w[0] * qd[0] + w[1] * qd[1] + w[2] * qd[2])


State = tuple[float, float, float, float, float, float]  # (q1, q2, q3, qd1, qd2, qd3)


def rk4_step(m: ArmModel, x: State, u: Vec3, h: float) -> State:
    """One classical Runge-Kutta step with u held constant (written out: hot path).

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    u : tuple of 3 float
        N m.
    h : float
        Step length, s.

    Returns
    -------
    tuple of 6 float
        The state after h.
    """
    q1, q2, q3, w1, w2, w3 = x
    hh = 0.5 * h
    a1 = _accel(m, q2, q3, w1, w2, w3, u)
    v2 = (w1 + hh * a1[0], w2 + hh * a1[1], w3 + hh * a1[2])
    a2 = _accel(m, q2 + hh * w2, q3 + hh * w3, *v2, u)
    v3 = (w1 + hh * a2[0], w2 + hh * a2[1], w3 + hh * a2[2])
    a3 = _accel(m, q2 + hh * v2[1], q3 + hh * v2[2], *v3, u)
    v4 = (w1 + h * a3[0], w2 + h * a3[1], w3 + h * a3[2])
    a4 = _accel(m, q2 + h * v3[1], q3 + h * v3[2], *v4, u)
    h6 = h / 6.0
    return (
        q1 + h6 * (w1 + 2.0 * (v2[0] + v3[0]) + v4[0]),
        q2 + h6 * (w2 + 2.0 * (v2[1] + v3[1]) + v4[1]),
        q3 + h6 * (w3 + 2.0 * (v2[2] + v3[2]) + v4[2]),
        w1 + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
        w2 + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
        w3 + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]),
    )


def integrate(m: ArmModel, x: State, u: Vec3, h: float, max_step: float) -> State:
    """Advance the state over h with u held (zero-order hold), in equal RK4 substeps of at most max_step.

    Parameters
    ----------
    m : ArmModel
        The arm's lumped constants (``ArmModel.from_params``), payload included.
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    u : tuple of 3 float
        N m.
    h, max_step : float
        s.

    Returns
    -------
    tuple of 6 float
        The state after h.
    """
    n = time_grid.substeps(h, max_step)
    dt = h / n
    for _ in range(n):
        x = rk4_step(m, x, u, dt)
    return x


def clamp_to_range(x: State, q_min: Vec3, q_max: Vec3) -> tuple[State, tuple[int, ...]]:
    """Stop any joint past its range at the limit (inelastic end stop); return the joints (0-based) hit.

    Parameters
    ----------
    x : tuple of 6 float
        (q1, q2, q3, qd1, qd2, qd3), rad and rad/s.
    q_min, q_max : tuple of 3 float
        The joint ranges, rad.

    Returns
    -------
    x : tuple of 6 float
        The state with each joint hit at its limit and its velocity 0 (``x`` itself where none is hit).
    hit : tuple of int
        The joints hit, 0-based, ascending; () for none.
    """
    q, qd, hit = list(x[:3]), list(x[3:]), []
    for j in range(3):
        if q[j] < q_min[j] or q[j] > q_max[j]:
            q[j] = min(max(q[j], q_min[j]), q_max[j])
            qd[j] = 0.0
            hit.append(j)
    if not hit:
        return x, ()
    return (q[0], q[1], q[2], qd[0], qd[1], qd[2]), tuple(hit)
