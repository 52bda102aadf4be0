"""The closed-form dynamics of ``puma_plant.dynamics`` against independent facts.

* pinocchio (``pinocchio_model.py``) built from the same ``Puma600`` data: D = crba, h = rnea(q, q', 0) - g,
  g = computeGeneralizedGravity, q'' = aba, and the kinetic and potential energies;
* the paper's printed ``d11`` (with its typo corrected), ``h211`` (reconstructed) and ``g2`` (Kim & Shin 1985,
  eq. (22) and below; ``docs/model.md``), and the d11 = 4.2381 kg m^2 reference value;
* physics: D symmetric positive definite, no dependence on q1, energy conservation without torque, the power
  balance dE/dt = q'.u;
* the integrator against a tight scipy reference under bang-bang torques.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_model import PinocchioArm, link_inertia, payload_inertia, pseudo_inertia_matrix
from puma_plant import dynamics as dyn
from puma_plant.params import Puma600, load_puma600
from scipy.integrate import solve_ivp

BASE = load_puma600()
# (id, parameters): no load, the paper's full load at the default wrist-centre offset, and a non-default offset
CASES = [
    ("no-load", BASE),
    ("full-load", BASE.with_payload(BASE.full_load_mass)),
    ("full-load-offset-0.30", BASE.with_payload(BASE.full_load_mass, 0.30)),
]
CASE_PARAMS = [pytest.param(p, id=name) for name, p in CASES]


def _synthetic() -> Puma600:
    """Same DH structure, generic data: every centre-of-mass component nonzero, distinct second moments (each
    >= m cbar^2, so physically consistent), other d2, a2, g. Terms that vanish for the PUMA data (m2 y2, m3 x3,
    ...) must still agree with pinocchio."""
    l1, l2, l3 = BASE.links
    links = (
        replace(l1, mass=3.1, com=(0.02, -0.03, 0.07), second_moments=(0.004, 0.006, 0.02)),
        replace(l2, d=0.12, a=0.40, mass=14.0, com=(-0.2, 0.015, 0.03), second_moments=(0.8, 0.05, 0.09)),
        replace(l3, mass=9.0, com=(0.01, -0.02, 0.2), second_moments=(0.011, 0.009, 0.55)),
    )
    return replace(BASE, links=links, gravity=9.7).with_payload(1.3, -0.1)


ORACLE_PARAMS = [*CASE_PARAMS, pytest.param(_synthetic(), id="synthetic-generic-data")]

ATOL_PIN = 1e-10  # the tolerance for D, h, g against pinocchio


def full(sym) -> np.ndarray:
    """3x3 matrix from the upper triangle (m11, m12, m13, m22, m23, m33)."""
    a, b, c, d, e, f = sym
    return np.array([[a, b, c], [b, d, e], [c, e, f]])


def random_states(p: Puma600, n: int, seed: int, qd_max: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """n joint positions uniform over the joint ranges and velocities uniform in +-qd_max rad/s."""
    rng = np.random.default_rng(seed)
    return rng.uniform(p.q_min, p.q_max, (n, 3)), rng.uniform(-qd_max, qd_max, (n, 3))


def t3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


# --------------------------------------------------------------------------------------------------------------
# The oracle itself: the pinocchio model must be the arm the paper describes


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH T = Rz(theta) Tz(d) Tx(a) Rx(alpha), written out as 4x4 products."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    rz = np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    tz = np.eye(4)
    tz[2, 3] = d
    tx = np.eye(4)
    tx[0, 3] = a
    rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]])
    return rz @ tz @ tx @ rx


def test_oracle_frames_are_the_standard_dh_chain():
    arm = PinocchioArm(BASE)
    qs, _ = random_states(BASE, 50, seed=11)
    for q in qs:
        t = np.eye(4)
        for qi, link, frame in zip(q, BASE.links, arm.dh_frames(q), strict=True):
            t = t @ _dh(qi, link.d, link.a, link.alpha)
            np.testing.assert_allclose(frame, t, rtol=0, atol=1e-14)
    # at q = 0 the elbow (frame 3 origin) sits at (a2, d2, 0): upper arm along x0, shoulder offset along y0
    np.testing.assert_allclose(arm.dh_frames(np.zeros(3))[2][:3, 3], [0.432, 0.1495, 0.0], atol=1e-15)


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_oracle_inertias_equal_pinocchios_pseudo_inertia_conversion(p):
    """link_inertia (parallel-axis by hand) == pinocchio's own conversion of Paul's 4x4 pseudo-inertia."""
    for i, link in enumerate(p.links, start=1):
        j = pseudo_inertia_matrix(link)
        mine = link_inertia(link)
        if i == 3:  # the point-mass payload at (0, 0, offset) adds m r r^T, m r, m to the pseudo-inertia
            r = np.array([0.0, 0.0, p.payload.offset, 1.0])
            j = j + p.payload.mass * np.outer(r, r)
            mine = mine + payload_inertia(p)
        ref = pin.Inertia.FromPseudoInertia(pin.PseudoInertia.FromMatrix(j))
        np.testing.assert_allclose(mine.matrix(), ref.matrix(), rtol=0, atol=1e-14)


# --------------------------------------------------------------------------------------------------------------
# D, h, g against pinocchio


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_d_h_g_equal_pinocchio(p):
    """D = crba, h = rnea(q, q', 0) - g, g = computeGeneralizedGravity on 300 random states in range."""
    arm, model = PinocchioArm(p), dyn.ArmModel.from_params(p)
    qs, qds = random_states(p, 300, seed=1)
    for q, qd in zip(qs, qds, strict=True):
        qt, qdt = t3(q), t3(qd)
        np.testing.assert_allclose(full(dyn.mass_matrix(model, qt)), arm.mass_matrix(q), rtol=0, atol=ATOL_PIN)
        np.testing.assert_allclose(dyn.gravity(model, qt), arm.gravity(q), rtol=0, atol=ATOL_PIN)
        np.testing.assert_allclose(dyn.coriolis(model, qt, qdt), arm.coriolis(q, qd), rtol=0, atol=ATOL_PIN)
        # the fused entry points agree with the separate ones
        d, f = dyn.mass_and_bias(model, qt, qdt)
        assert d == dyn.mass_matrix(model, qt)
        assert f == dyn.bias(model, qt, qdt)
        np.testing.assert_allclose(f, arm.coriolis(q, qd) + arm.gravity(q), rtol=0, atol=ATOL_PIN)


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_gravity_gradient_is_the_derivative_of_pinocchios_gravity(p):
    """G = dg/dq (the PI design's gravity stiffness) against central differences of pinocchio's g, at 50 random
    configurations in range (where q1 matters nothing and q2, q3 everything)."""
    arm, model = PinocchioArm(p), dyn.ArmModel.from_params(p)
    qs, _ = random_states(p, 50, seed=3)
    h = 1e-6
    for q in qs:
        numeric = np.empty((3, 3))
        for i in range(3):
            dq = np.zeros(3)
            dq[i] = h
            numeric[:, i] = (arm.gravity(q + dq) - arm.gravity(q - dq)) / (2.0 * h)
        np.testing.assert_allclose(np.array(dyn.gravity_gradient(model, t3(q))), numeric, rtol=0, atol=1e-6)


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_forward_dynamics_equals_aba(p):
    """q'' = D^-1 (u - h - g) against pinocchio's articulated-body algorithm, torques within the bounds."""
    arm, model = PinocchioArm(p), dyn.ArmModel.from_params(p)
    qs, qds = random_states(p, 200, seed=2)
    us = np.random.default_rng(3).uniform(-1.0, 1.0, (200, 3)) * np.array(p.u_max)
    for q, qd, u in zip(qs, qds, us, strict=True):
        ref = pin.aba(arm.model, arm.data, q, qd, u)
        got = dyn.forward_dynamics(model, t3(q), t3(qd), t3(u))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_energies_equal_pinocchio(p):
    """kinetic_energy = pinocchio's; potential_energy equals pinocchio's up to one constant."""
    arm, model = PinocchioArm(p), dyn.ArmModel.from_params(p)
    qs, qds = random_states(p, 100, seed=4)
    q0 = np.zeros(3)
    offset = arm.potential_energy(q0) - dyn.potential_energy(model, t3(q0))
    for q, qd in zip(qs, qds, strict=True):
        assert dyn.kinetic_energy(model, t3(q), t3(qd)) == pytest.approx(arm.kinetic_energy(q, qd), abs=1e-10)
        assert dyn.potential_energy(model, t3(q)) + offset == pytest.approx(arm.potential_energy(q), abs=1e-10)


# --------------------------------------------------------------------------------------------------------------
# Structure of D


def _grid(p: Puma600, n: int = 91) -> list[tuple[float, float, float]]:
    q2s = np.linspace(p.q_min[1], p.q_max[1], n)
    q3s = np.linspace(p.q_min[2], p.q_max[2], n)
    return [(0.0, float(a), float(b)) for a in q2s for b in q3s]


@pytest.mark.parametrize("p", CASE_PARAMS)
def test_mass_matrix_symmetric_positive_definite(p):
    """Over a 91 x 91 grid of (q2, q3) spanning the ranges and 300 random states; D^-1 D = I."""
    model = dyn.ArmModel.from_params(p)
    qs, _ = random_states(p, 300, seed=5)
    poses = _grid(p) + [t3(q) for q in qs]
    ds = np.array([full(dyn.mass_matrix(model, q)) for q in poses])
    np.testing.assert_array_equal(ds, np.transpose(ds, (0, 2, 1)))
    eig = np.linalg.eigvalsh(ds)
    assert eig.min() > 0.05, f"smallest eigenvalue of D over the ranges: {eig.min()}"
    inv = np.array([full(dyn.inverse_mass_matrix(model, q)) for q in poses])
    np.testing.assert_allclose(inv @ ds, np.broadcast_to(np.eye(3), ds.shape), rtol=0, atol=1e-12)


@pytest.mark.parametrize("p", ORACLE_PARAMS)
def test_dynamics_do_not_depend_on_q1(p):
    """Rotating the whole arm about the vertical z0 changes nothing: closed form at q1 == pinocchio at q1'."""
    arm, model = PinocchioArm(p), dyn.ArmModel.from_params(p)
    qs, qds = random_states(p, 50, seed=6)
    q1_other = np.random.default_rng(7).uniform(p.q_min[0], p.q_max[0], 50)
    for q, qd, q1 in zip(qs, qds, q1_other, strict=True):
        moved = np.array([q1, q[1], q[2]])
        np.testing.assert_allclose(full(dyn.mass_matrix(model, t3(q))), arm.mass_matrix(moved), atol=ATOL_PIN)
        np.testing.assert_allclose(dyn.coriolis(model, t3(q), t3(qd)), arm.coriolis(moved, qd), atol=ATOL_PIN)
        np.testing.assert_allclose(dyn.gravity(model, t3(q)), arm.gravity(moved), atol=ATOL_PIN)
        assert dyn.gravity(model, t3(q))[0] == 0.0  # no gravity torque on the vertical waist axis


# --------------------------------------------------------------------------------------------------------------
# The paper's printed terms, in its J_jik notation: J_j is link j's 4x4 pseudo-inertia about its frame origin,
# J_j11 = int x^2 dm, J_j14 = m xbar, J_j34 = m zbar, J_j44 = m. The payload point mass is folded into J_3.


def _paper_j(p: Puma600) -> dict[str, float]:
    l1, l2, l3 = p.links
    j1, j2 = pseudo_inertia_matrix(l1), pseudo_inertia_matrix(l2)
    r = np.array([0.0, 0.0, p.payload.offset, 1.0])
    j3 = pseudo_inertia_matrix(l3) + p.payload.mass * np.outer(r, r)
    out = {"d2": l2.d, "a2": l2.a, "g": p.gravity, "m2": l2.mass, "x2": l2.com[0]}
    for n, j in ((1, j1), (2, j2), (3, j3)):
        for i in range(4):
            for k in range(4):
                out[f"J{n}{i + 1}{k + 1}"] = float(j[i, k])
    out["m3"] = out["J344"]
    out["z3"] = out["J334"] / out["J344"]
    return out


def paper_d11(p: Puma600, q, typo: bool = False) -> float:
    """Printed d11; ``typo=True`` keeps the printed J334 d2^2, else the corrected J344 d2^2 (= m3 d2^2)."""
    J = _paper_j(p)
    d2, a2 = J["d2"], J["a2"]
    c2, s2, c23, s23 = math.cos(q[1]), math.sin(q[1]), math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
    return (J["J111"] + J["J133"] + J["J233"] + 2 * J["J234"] * d2 + J["J244"] * d2**2 + J["J322"] + J["J333"]
            + (J["J334"] if typo else J["J344"]) * d2**2
            + (J["J211"] + 2 * J["J214"] * a2 + J["J244"] * a2**2 + J["J344"] * a2**2) * c2**2 + J["J222"] * s2**2
            + (J["J311"] - J["J333"]) * c23**2 + 2 * J["J334"] * a2 * c2 * s23)


def paper_h211(p: Puma600, q) -> float:
    """h211, the q1'^2 coefficient of h2, reconstructed as -1/2 dd11/dq2 of the corrected d11.

    The OCR prints ``(J211 + J222 + 2 J214 a2 + J244 J244 S2 + J344 a2^2) S2 C2 + (J311 - J333) C23 S23
    - J334 a2 (C2 C23 - S2 S23)``: the first bracket must read ``J211 - J222 + 2 J214 a2 + J244 a2^2 + J344 a2^2``
    (sign of J222; ``J244 J244 S2`` is ``J244 a2^2``); the other two terms are printed correctly.
    """
    J = _paper_j(p)
    a2 = J["a2"]
    c2, s2, c23, s23 = math.cos(q[1]), math.sin(q[1]), math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
    return ((J["J211"] - J["J222"] + 2 * J["J214"] * a2 + J["J244"] * a2**2 + J["J344"] * a2**2) * s2 * c2
            + (J["J311"] - J["J333"]) * c23 * s23 - J["J334"] * a2 * (c2 * c23 - s2 * s23))


def paper_g2(p: Puma600, q) -> float:
    """Printed g2 = -(a2 m3 + a2 m2 + m2 x2) C2 g - m3 z3 S23 g (printed correctly)."""
    J = _paper_j(p)
    a2, g, m2, m3 = J["a2"], J["g"], J["m2"], J["m3"]
    return -(a2 * m3 + a2 * m2 + m2 * J["x2"]) * math.cos(q[1]) * g - m3 * J["z3"] * math.sin(q[1] + q[2]) * g


@pytest.mark.parametrize("p", CASE_PARAMS)
def test_paper_g2_holds_exactly(p):
    model = dyn.ArmModel.from_params(p)
    qs, _ = random_states(p, 200, seed=8)
    for q in map(t3, qs):
        assert dyn.gravity(model, q)[1] == pytest.approx(paper_g2(p, q), rel=0, abs=1e-12)


@pytest.mark.parametrize("p", CASE_PARAMS)
def test_paper_d11_with_typo_corrected_holds_exactly(p):
    model = dyn.ArmModel.from_params(p)
    J = _paper_j(p)
    qs, _ = random_states(p, 200, seed=9)
    for q in map(t3, qs):
        d11 = dyn.mass_matrix(model, q)[0]
        assert d11 == pytest.approx(paper_d11(p, q), rel=0, abs=1e-12)
        # and the term as printed is off by exactly (J334 - J344) d2^2 (about -1.9 kg m^2 * d2^2 without load)
        typo_gap = (J["J334"] - J["J344"]) * J["d2"] ** 2
        assert paper_d11(p, q, typo=True) - d11 == pytest.approx(typo_gap, abs=1e-12)
        assert abs(typo_gap) > 0.1


def test_d11_reference_value():
    """docs/model.md: d11 = 4.2381 kg m^2 at q = (10, -30, 60) deg, no load."""
    q = t3(np.radians([10.0, -30.0, 60.0]))
    d11 = dyn.mass_matrix(dyn.ArmModel.from_params(BASE), q)[0]
    assert d11 == pytest.approx(4.2381, abs=5e-5)
    assert PinocchioArm(BASE).mass_matrix(np.array(q))[0, 0] == pytest.approx(4.2381, abs=5e-5)
    assert paper_d11(BASE, q) == pytest.approx(4.2381, abs=5e-5)


@pytest.mark.parametrize("p", CASE_PARAMS)
def test_paper_h211_is_minus_half_dd11_dq2(p):
    """h211 = h2(q, (1, 0, 0)) = -1/2 dd11/dq2 (central difference) = pinocchio's Christoffel term."""
    model, arm = dyn.ArmModel.from_params(p), PinocchioArm(p)
    qs, _ = random_states(p, 100, seed=10)
    eps = 1e-5
    for q in map(t3, qs):
        h2 = dyn.coriolis(model, q, (1.0, 0.0, 0.0))[1]
        assert h2 == pytest.approx(paper_h211(p, q), abs=1e-12)
        assert h2 == pytest.approx(arm.coriolis(np.array(q), np.array([1.0, 0.0, 0.0]))[1], abs=1e-12)
        up, dn = (q[0], q[1] + eps, q[2]), (q[0], q[1] - eps, q[2])
        fd = -0.5 * (dyn.mass_matrix(model, up)[0] - dyn.mass_matrix(model, dn)[0]) / (2 * eps)
        assert h2 == pytest.approx(fd, abs=1e-8)
        # h is a quadratic form in q': only q1'^2 contributes, so scaling q1' by s scales h2 by s^2
        assert dyn.coriolis(model, q, (-3.0, 0.0, 0.0))[1] == pytest.approx(9.0 * h2, abs=1e-11)


# --------------------------------------------------------------------------------------------------------------
# Energy


def total_energy(model: dyn.ArmModel, x) -> float:
    return dyn.kinetic_energy(model, x[:3], x[3:]) + dyn.potential_energy(model, x[:3])


# Initial states (q rad, q' rad/s). With u = 0 the arm falls: its stable rest (q2 = 90 deg, q2 + q3 = 180 deg) is
# outside the q2 range, so no free motion stays in range for 2 s. integrate() does not enforce the range, and the
# test is about the integrator, so the motion is left unclamped.
FREE_MOTION = [
    pytest.param(BASE, (0.0, -1.5, 1.6, 0.0, 0.0, 0.0), id="near-upright-at-rest"),
    pytest.param(BASE, (0.2, -1.4, 1.8, 0.5, 0.3, -0.2), id="moving"),
    pytest.param(BASE, (0.0, -0.5, 0.5, 1.0, 0.0, 0.0), id="waist-spin"),
    pytest.param(CASES[1][1], (-1.0, -2.0, 2.5, 0.5, -0.5, 1.0), id="full-load-moving"),
]


@pytest.mark.parametrize(("p", "x0"), FREE_MOTION)
def test_energy_conserved_without_torque(p, x0):
    """u = 0, gravity on, 2 s at the FMU's default step (integrate, h = max_step = 1 ms): drift < 1e-6 peak KE."""
    model = dyn.ArmModel.from_params(p)
    x, e0, k_peak, drift = x0, total_energy(model, x0), 0.0, 0.0
    for _ in range(2000):
        x = dyn.integrate(model, x, (0.0, 0.0, 0.0), 1e-3, 1e-3)
        k_peak = max(k_peak, dyn.kinetic_energy(model, x[:3], x[3:]))
        drift = max(drift, abs(total_energy(model, x) - e0))
    assert k_peak > 10.0  # the arm really moved
    assert drift < 1e-6 * k_peak, f"energy drift {drift:.3e} J = {drift / k_peak:.2e} of peak KE {k_peak:.1f} J"


@pytest.mark.parametrize("p", CASE_PARAMS)
def test_power_balance(p):
    """dE/dt along x' = (q', forward_dynamics(q, q', u)) equals q'.u (5-point derivative), to 1e-9 relative."""
    model = dyn.ArmModel.from_params(p)
    qs, qds = random_states(p, 200, seed=12, qd_max=3.0)
    us = np.random.default_rng(13).uniform(-1.0, 1.0, (200, 3)) * np.array(p.u_max)
    for q, qd, u in zip(qs, qds, us, strict=True):
        qdd = np.array(dyn.forward_dynamics(model, t3(q), t3(qd), t3(u)))
        x, f = np.concatenate([q, qd]), np.concatenate([qd, qdd])
        h = 1e-3 / np.linalg.norm(f)

        def e(s, x=x, f=f):
            return total_energy(model, tuple(float(v) for v in x + s * f))

        de_dt = (-e(2 * h) + 8 * e(h) - 8 * e(-h) + e(-2 * h)) / (12 * h)
        scale = float(np.abs(qd * u).sum())
        assert abs(de_dt - float(qd @ u)) <= 1e-9 * scale, (q, qd, u, de_dt, qd @ u)


# --------------------------------------------------------------------------------------------------------------
# The integrator


def test_integrate_splits_into_equal_rk4_substeps():
    model = dyn.ArmModel.from_params(BASE)
    x0, u = (0.1, -0.8, 1.2, 0.4, -0.3, 0.9), (50.0, -120.0, 30.0)
    for h, max_step, n in ((1e-3, 1e-3, 1), (1e-3, 2.5e-4, 4), (1e-3, 3e-4, 4), (2e-3, 1e-3, 2), (5e-4, 1e-3, 1)):
        x = x0
        for _ in range(n):
            x = dyn.rk4_step(model, x, u, h / n)
        assert dyn.integrate(model, x0, u, h, max_step) == pytest.approx(x, rel=0, abs=1e-15), (h, max_step)


def test_rk4_is_fourth_order():
    """Halving the step divides the error over 50 ms by ~16 (reference: the same RK4 at a 64x finer step)."""
    model = dyn.ArmModel.from_params(BASE)
    x0, u = (0.1, -0.8, 1.2, 0.4, -0.3, 0.9), (150.0, -200.0, 60.0)
    ref = np.array(dyn.integrate(model, x0, u, 0.05, 0.05 / 640))
    err = [np.abs(np.array(dyn.integrate(model, x0, u, 0.05, 0.05 / n)) - ref).max() for n in (10, 20)]
    assert 12.0 < err[0] / err[1] < 20.0, err


# Bang-bang torque, per joint: (duration in ms, torque as a fraction of u_max), zero afterwards up to 0.5 s.
# Bangs are short because the arm is light for its motors: (D^-1)_33 is about 6 /(kg m^2) at the start pose,
# i.e. 1200 rad/s^2 at u3 = 200 N m, so a 0.15 s bang would spin the elbow out of its range many times over.
BANG_BANG = (
    ((20, +1), (20, 0), (20, -1), (40, 0), (20, -1), (20, 0), (20, +1)),
    ((10, 0), (20, -1), (40, 0), (20, +1), (20, 0), (20, +1), (40, 0), (20, -1)),
    ((30, 0), (10, -1), (20, 0), (10, +1), (60, 0), (10, +1), (20, 0), (10, -1)),
)
BANG_START = (0.0, math.radians(-60.0), math.radians(90.0))
N_STEPS = 500  # 0.5 s at 1 ms


def bang_bang_torques(p: Puma600) -> np.ndarray:
    s = np.zeros((N_STEPS, 3))
    for j, pattern in enumerate(BANG_BANG):
        k = 0
        for dur, level in pattern:
            s[k : k + dur, j] = level
            k += dur
    return s * np.array(p.u_max)


@pytest.mark.parametrize("p", CASE_PARAMS[:2])
def test_integrator_against_tight_reference_under_bang_bang(p):
    """dynamics.integrate(model, x, u, 1e-3, 1e-3) x 500 vs DOP853 (rtol 1e-11, atol 1e-12) per 1 ms hold."""
    model = dyn.ArmModel.from_params(p)
    torques = bang_bang_torques(p)
    assert {float(v) for v in np.unique(torques / np.array(p.u_max))} == {-1.0, 0.0, 1.0}
    x = (*BANG_START, 0.0, 0.0, 0.0)
    ref = np.array(x)
    q_lo, q_hi = np.array(p.q_min), np.array(p.q_max)
    for u in torques:
        ut = t3(u)
        x = dyn.integrate(model, x, ut, 1e-3, 1e-3)

        def rhs(_t, y, ut=ut):
            return [y[3], y[4], y[5], *dyn.forward_dynamics(model, t3(y[:3]), t3(y[3:]), ut)]

        sol = solve_ivp(rhs, (0.0, 1e-3), ref, method="DOP853", rtol=1e-11, atol=1e-12)
        assert sol.success
        ref = sol.y[:, -1]
        assert np.all(q_lo < ref[:3]) and np.all(ref[:3] < q_hi), "the sequence must keep every joint in range"
    err = np.abs(np.array(x[:3]) - ref[:3]).max()
    assert err < 1e-7, f"joint angle error after 0.5 s: {err:.2e} rad"
    assert np.abs(ref[3:]).max() > 1.0  # the arm is still moving at 0.5 s: not a trivial rest state


# --------------------------------------------------------------------------------------------------------------
# End stops


Q_MIN, Q_MAX = (-1.0, -2.0, -0.5), (1.0, 0.5, 3.0)


@pytest.mark.parametrize(
    ("x", "expected", "hit"),
    [
        ((0.0, 0.0, 0.0, 1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0, 2.0, 3.0), ()),
        ((1.0, -2.0, 3.0, 1.0, -2.0, 3.0), (1.0, -2.0, 3.0, 1.0, -2.0, 3.0), ()),  # exactly at a limit: inside
        ((1.2, 0.0, 0.0, 1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0, 2.0, 3.0), (0,)),
        ((0.0, -2.5, 3.5, 1.0, -2.0, 3.0), (0.0, -2.0, 3.0, 1.0, 0.0, 0.0), (1, 2)),
        ((-1.1, 0.6, -0.6, 1.0, 2.0, 3.0), (-1.0, 0.5, -0.5, 0.0, 0.0, 0.0), (0, 1, 2)),
    ],
)
def test_clamp_to_range(x, expected, hit):
    assert dyn.clamp_to_range(x, Q_MIN, Q_MAX) == (expected, hit)
