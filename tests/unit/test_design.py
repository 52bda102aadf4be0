"""The gain rule (nmtf_controller.pi_design) and python-control's check of it (orchestrator.design) against
independent facts and the nonlinear arm."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import control as ct
import numpy as np
import pytest
from nmtf_controller import nmtf, pi, pi_design, pi_loop
from puma_plant import dynamics
from puma_plant.params import load_puma600
from scipy.linalg import expm

from orchestrator import design, mapping
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.design import control_check, linear

TARGETS_DEG = {"case-i": (40.0, -90.0, 90.0), "case-ii": (0.0, -60.0, 210.0), "case-iii": (0.0, -45.0, 150.0)}
FULL = load_puma600().full_load_mass


def _rad(v):
    return tuple(math.radians(x) for x in v)


def _model(payload: float = 0.0) -> dynamics.ArmModel:
    return dynamics.ArmModel.from_params(load_puma600().with_payload(payload))


@functools.cache
def _design(target: str, payload: float, dt: float, coupling: str = "gauss-seidel") -> design.Design:
    return design.design_pi(load_puma600().with_payload(payload), _rad(TARGETS_DEG[target]), dt, coupling)


# ---- the linearisation ----------------------------------------------------------------------------------------

def _finite_difference_jacobian(model, q, h=1e-6):
    """Central differences of x' = (q', D^-1 (u - h - g)) in (q, q', u) at (q_f, 0, g(q_f))."""
    def f(x, u):
        return np.array([*x[3:], *dynamics.forward_dynamics(model, tuple(x[:3]), tuple(x[3:]), tuple(u))])

    x0, u0 = np.array([*q, 0.0, 0.0, 0.0]), np.array(dynamics.gravity(model, q))
    J = np.zeros((6, 9))
    for i in range(9):
        d = np.zeros(9)
        d[i] = h
        J[:, i] = (f(x0 + d[:6], u0 + d[6:]) - f(x0 - d[:6], u0 - d[6:])) / (2 * h)
    return J


@pytest.mark.parametrize("payload", [0.0, FULL])
@pytest.mark.parametrize("target", list(TARGETS_DEG))
def test_linearisation_matches_a_finite_difference_jacobian(target, payload):
    model = _model(payload)
    q = _rad(TARGETS_DEG[target])
    lin = pi_loop.linearise(model, q)
    J = _finite_difference_jacobian(model, q)
    assert np.abs(J - np.hstack([lin.A, lin.B])).max() < 1e-6
    # python-control's own linearisation of the nlsys (forward differences) says the same
    sys = linear.linearise_with_control(model, q)
    assert np.abs(np.hstack([sys.A, sys.B]) - np.hstack([lin.A, lin.B])).max() < 1e-5
    # the operating point is an equilibrium and the Coriolis terms drop out: A = [[0, I], [-D^-1 G, 0]]
    assert np.all(lin.A[3:, 3:] == 0.0) and np.allclose(lin.A[:3, 3:], np.eye(3))
    assert np.allclose(lin.B[3:], np.linalg.inv(lin.inertia))


def _gravity_by_central_differences(model, q, step: float = 1e-6) -> np.ndarray:
    G = np.zeros((3, 3))
    for i in range(3):
        qp, qm = list(q), list(q)
        qp[i] += step
        qm[i] -= step
        G[:, i] = (np.array(dynamics.gravity(model, qp)) - np.array(dynamics.gravity(model, qm))) / (2 * step)
    return G


def test_gravity_gradient_is_the_closed_forms_derivative():
    for target in TARGETS_DEG.values():
        q = _rad(target)
        G = np.array(dynamics.gravity_gradient(_model(FULL), q))
        assert np.allclose(G, _gravity_by_central_differences(_model(FULL), q), atol=1e-6)
        assert np.allclose(G, G.T)


@pytest.mark.parametrize("stiffness", [-106.0, 0.0, 21.0])
def test_joint_sampling_matches_control_c2d(stiffness):
    ad, bd = pi_design.joint_zoh(6.1, stiffness, 2e-3)
    ref = ct.c2d(ct.ss([[0.0, 1.0], [-stiffness / 6.1, 0.0]], [[0.0], [1 / 6.1]], np.eye(2), 0.0), 2e-3)
    assert np.allclose(ad, ref.A, rtol=1e-12, atol=1e-15) and np.allclose(bd, ref.B, rtol=1e-10, atol=1e-15)


# ---- the design -------------------------------------------------------------------------------------------

def test_joint_gains_place_a_triple_sampled_pole():
    m, k, dt, w = 0.714, -24.3, 1e-3, 60.0
    kp, ki, kd = pi_design.joint_gains(m, k, dt, w)
    ad, bd = pi_design.joint_zoh(m, k, dt)
    # the joint under the controller's own discrete PI: u = -kp x - kd v + I, I+ = I - dt ki x
    M = np.block([[ad - bd @ np.array([[kp, kd]]), bd], [np.array([[-dt * ki, 0.0]]), np.ones((1, 1))]])
    assert np.allclose(np.poly(M), np.poly([math.exp(-w * dt)] * 3), atol=1e-12)


def test_the_searchs_vectorised_ackermann_is_control_acker():
    omegas = np.array([2.0, 17.0, 60.0, 100.0])
    for m, k, dt in ((6.1, -106.0, 1e-3), (0.714, 21.0, 5e-3), (2.35, 0.0, 2e-3)):
        batch = pi_design._joint_gains_batch(m, k, dt, omegas)
        ad, bd = pi_design.joint_zoh(m, k, dt)
        phi = np.block([[ad, np.zeros((2, 1))], [np.array([[dt, 0.0]]), np.ones((1, 1))]])
        gamma = np.vstack([bd, [[0.0]]])
        acker = np.array([np.asarray(ct.acker(phi, gamma, [math.exp(-w * dt)] * 3)).ravel() for w in omegas])
        ref = acker[:, [0, 2, 1]]  # acker's state order is (e, e', s): kp, kd, ki_p
        assert np.allclose(batch, ref, rtol=1e-7)  # both are round-off limited (ki at low omega)


def _continuous_triple_pole(model: dynamics.ArmModel, q, omega: float) -> pi.PIGains:
    """The s-plane rule (ignores the sampling): each locked-others joint's three poles at -omega."""
    d = dynamics.mass_matrix(model, q)
    inertia, G = (d[0], d[3], d[5]), dynamics.gravity_gradient(model, q)
    return pi.PIGains(kp=tuple(3.0 * m * omega**2 - G[j][j] for j, m in enumerate(inertia)),
                      ki_p=tuple(m * omega**3 for m in inertia), ki_v=(0.0, 0.0, 0.0),
                      kd=tuple(3.0 * m * omega for m in inertia))


def test_small_sampling_period_gives_the_continuous_triple_pole_rule():
    model, q = _model(), _rad(TARGETS_DEG["case-ii"])
    lin = pi_loop.linearise(model, q)
    sampled = pi_design.design_gains(lin, 1e-5, (40.0, 40.0, 40.0))
    continuous = _continuous_triple_pole(model, q, 40.0)
    for name in ("kp", "ki_p", "kd"):
        assert np.allclose(getattr(sampled, name), getattr(continuous, name), rtol=2e-3)
    assert sampled.ki_v == (0.0, 0.0, 0.0)


# ---- the loop that runs ----------------------------------------------------------------------------------------

def test_the_python_control_loop_is_the_controllers_loop():
    """control.c2d + control.feedback build exactly the rule's loop matrix (the PI as the FMU runs it), and
    scipy's matrix exponential of the augmented plant (an independent ZOH) agrees."""
    model, q, dt = _model(), _rad(TARGETS_DEG["case-i"]), 2e-3
    lin = pi_loop.linearise(model, q)
    gains = pi_design.design_gains(lin, dt, (30.0, 15.0, 20.0))
    gains = pi.PIGains(gains.kp, gains.ki_p, (50.0, 80.0, 20.0), gains.kd)  # ki_v too
    M = expm(np.block([[lin.A, lin.B], [np.zeros((3, 9))]]) * dt)
    reference = pi.loop_matrix(M[:6, :6], M[:6, 6:], gains, dt)
    assert np.allclose(control_check.closed_loop(lin, gains, dt).A, reference, atol=1e-9)
    assert np.allclose(pi_loop.loop_matrix(lin, gains, dt), reference, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 1e-6, 1e-2, 0.4, 3.0, 60.0])
def test_the_controllers_own_expm_is_scipys(scale: float):
    """pi_loop.expm (numpy only, so the FMU needs no scipy) equals scipy.linalg.expm: random 9 x 9 matrices of
    every norm the sampler meets, and the augmented plant of every target at the Table VI sample periods."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        M = rng.normal(size=(9, 9)) * scale
        want = expm(M)
        assert np.allclose(pi_loop.expm(M), want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    for target in TARGETS_DEG.values():
        lin = pi_loop.linearise(_model(), _rad(target))
        for dt in (1e-3, 2e-2):
            M = np.block([[lin.A, lin.B], [np.zeros((3, 9))]]) * dt * max(scale, 1.0)
            want = expm(M)
            assert np.allclose(pi_loop.expm(M), want, rtol=1e-12, atol=1e-13 * np.abs(want).max())


def test_jacobi_holds_the_torque_one_sample_late():
    model, q, dt = _model(), _rad(TARGETS_DEG["case-ii"]), 1e-3
    lin = pi_loop.linearise(model, q)
    gains = pi_design.design_gains(lin, dt, (50.0, 50.0, 50.0))
    built = control_check.closed_loop(lin, gains, dt, "jacobi")
    assert built.nstates == 12
    ours = np.sort_complex(np.linalg.eigvals(pi_loop.loop_matrix(lin, gains, dt, "jacobi")))
    assert np.allclose(np.sort_complex(np.linalg.eigvals(built.A)), ours, atol=1e-9)
    # simulate the delayed loop by hand: the plant gets u(k-1)
    sampled = ct.c2d(ct.ss(lin.A, lin.B, np.eye(6), 0), dt)
    x, integ, held = np.array([1e-3, -2e-3, 1e-3, 0, 0, 0.0]), np.zeros(3), np.zeros(3)
    z = np.concatenate([x, integ, held])
    M = pi_loop.loop_matrix(lin, gains, dt, "jacobi")
    for _ in range(50):
        u = integ - np.diag(gains.kp) @ x[:3] - np.diag(gains.kd) @ x[3:]
        x, integ, held = sampled.A @ x + sampled.B @ held, integ - dt * np.diag(gains.ki_p) @ x[:3], u
        z = M @ z
    assert np.allclose(z, np.concatenate([x, integ, held]), atol=1e-15)


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 5e-3])
@pytest.mark.parametrize("payload", [0.0, FULL])
@pytest.mark.parametrize("target", list(TARGETS_DEG))
def test_designed_gains_give_a_stable_sampled_coupled_loop(target, payload, dt):
    d = _design(target, payload, dt)
    assert d.ok, d.verdict()
    c = d.check
    assert c.believed.spectral_radius < 1.0 and all(e.spectral_radius < 1.0 for e in c.extremes)
    assert len(c.extremes) == 1 and c.extremes[0].payload == (FULL if payload == 0.0 else 0.0)
    assert all(m.gain_up >= 2.0 and m.gain_down <= 0.5 and m.phase_deg >= 30.0 for m in c.believed.margins)
    assert all(w <= min(100.0, 0.3 / dt) + 1e-9 for w in d.omega)
    # the torque the PI needs in the box: the exact formula, within the bounds
    assert c.box_torque == pytest.approx(pi_loop.box_torque(d.gains, d.b_p, d.b_v, pi_loop.linearise(
        _model(payload), d.q_target).holding_torque))
    assert all(t <= 0.9 * u + 1e-9 for t, u in zip(c.box_torque, c.u_max, strict=True))
    assert all(t <= 0.9 * u + 1e-9 for t, u in zip(c.transient_peak, c.u_max, strict=True))  # from anywhere in it
    rule_p, rule_v = pi_design.hand_off_box(load_puma600().with_payload(payload), d.q_target, dt)
    assert all(b <= r for b, r in zip(d.b_p, rule_p, strict=True)) and d.b_v == rule_v
    reach = pi_design.REACH_P * pi_loop.max_acceleration(pi_loop.linearise(_model(payload), d.q_target),
                                                          c.u_max) * dt * dt
    assert all(b >= max(3 * v * dt, r) for b, v, r in zip(d.b_p, d.b_v, reach, strict=True))


def test_margins_are_where_the_coupled_loop_goes_unstable():
    d = _design("case-i", 0.0, 1e-3)
    lin = pi_loop.linearise(_model(), d.q_target)

    def rho(scale):
        return max(abs(np.linalg.eigvals(pi_loop.loop_matrix(lin, d.gains, d.sample_period, scale=scale))))

    for j, m in enumerate(d.check.believed.margins):
        for factor, stable in ((0.99 * m.gain_up, True), (1.01 * m.gain_up, False),
                               (1.01 * m.gain_down, True), (0.99 * m.gain_down, False)):
            s = [1.0, 1.0, 1.0]
            s[j] = factor
            assert (rho(s) < 1.0) == stable
        for phase, stable in ((0.95 * m.phase_deg, True), (1.05 * m.phase_deg, False)):
            s = [1.0, 1.0, 1.0]
            s[j] = np.exp(-1j * math.radians(phase))  # a pure phase lag in loop j
            assert (rho(s) < 1.0) == stable


def test_margins_are_reported_in_db_as_they_are_as_factors():
    d = _design("case-i", 0.0, 1e-3)
    for m in d.check.believed.margins:
        report = m.as_dict()
        assert 0.0 < m.gain_down < 1.0 < m.gain_up  # the coupled loop goes unstable both ways
        assert report["gain_margin_down_dB"] == pytest.approx(20 * math.log10(m.gain_down))
        assert report["gain_margin_up_dB"] == pytest.approx(20 * math.log10(m.gain_up))


@pytest.mark.parametrize(("setting", "value", "what"), [("PHASE_MARGIN_DEG", 179.0, "phase margin"),
                                                      ("GAIN_MARGIN", 1e6, "gain margin")])
def test_a_margin_short_of_what_the_check_needs_names_its_joint(monkeypatch, setting, value, what):
    d = _design("case-i", 0.0, 1e-3)
    monkeypatch.setattr(pi_loop, setting, value)  # more than any joint has
    check = pi_loop.check_gains(load_puma600(), d.q_target, d.gains, 1e-3, "gauss-seidel", d.b_p, d.b_v)
    assert not check.ok
    assert [p.split(":")[0] for p in check.problems if what in p] == ["joint 1", "joint 2", "joint 3"]


def test_loop_frequency_response_is_python_controls():
    d = _design("case-ii", 0.0, 1e-3)
    lin = pi_loop.linearise(_model(), d.q_target)
    sampled = ct.c2d(ct.ss(lin.A, lin.B, np.eye(6), 0), 1e-3)
    L = pi_loop.loop_transfer(sampled.A, sampled.B, d.gains, 1e-3, "gauss-seidel", 1)
    w = np.geomspace(1.0, math.pi / 1e-3, 50)
    ref = np.asarray(ct.frequency_response(ct.ss(*L, 1e-3), w).frdata).ravel()
    assert np.allclose(pi_loop.frequency_response(L, w, 1e-3), ref, rtol=1e-9)


# ---- the check can fail, and no design is refused -------------------------------------------------------------

def test_a_bad_gain_set_is_reported_unstable():
    arm, q = load_puma600(), _rad(TARGETS_DEG["case-i"])
    bad = _continuous_triple_pole(_model(), q, 400.0)  # far beyond what a 1 ms sample tolerates at case I
    check = pi_loop.check_gains(arm, q, bad, 1e-3, "gauss-seidel", *pi_design.hand_off_box(arm, q, 1e-3))
    assert not check.ok and not check.believed.stable and check.believed.spectral_radius > 1.0
    assert check.problems[0].startswith("the sampled coupled loop is unstable for the believed payload (0 kg): "
                                        "spectral radius ")  # said for the believed plant, not only the others


def test_the_rule_shrinks_the_box_where_its_gains_would_saturate_at_case_ii():
    """Stable, but fast: in the box rule's box the PI would ask for more than u_max; in the fitted box it does not."""
    arm, q = load_puma600(), _rad(TARGETS_DEG["case-ii"])
    d = _design("case-ii", 0.0, 1e-3)
    rule_p, rule_v = pi_design.hand_off_box(arm, q, 1e-3)
    assert d.ok and d.b_v == rule_v and d.notes
    shrunk = [j for j in range(3) if d.b_p[j] < rule_p[j]]
    assert shrunk and all(f"joint {j + 1}: b_p shrunk" in " ".join(d.notes) for j in shrunk)
    check = pi_loop.check_gains(arm, q, d.gains, 1e-3, "gauss-seidel", rule_p, rule_v)
    assert check.believed.stable and not check.ok
    assert [p.split(":")[0] for p in check.problems] == [f"joint {j + 1}" for j in shrunk]
    assert all("more than u_max" in p for p in check.problems)
    assert pi_loop.check_gains(arm, q, d.gains, 1e-3, "gauss-seidel", d.b_p, d.b_v).ok


def test_the_box_rule_scales_with_the_sample_period_above_its_floors():
    arm, q = load_puma600(), _rad(TARGETS_DEG["case-ii"])
    a = pi_loop.max_acceleration(pi_loop.linearise(_model(), q), arm.u_max)
    minv = pi.full(dynamics.inverse_mass_matrix(_model(), q))
    g = dynamics.gravity(_model(), q)
    assert list(a) == pytest.approx([minv[j, j] * (arm.u_max[j] + abs(g[j])) for j in range(3)], rel=1e-12)
    assert pi_design.hand_off_box(arm, q, 1e-3) == ((0.005,) * 3, (0.15,) * 3)  # the floors
    b_p, b_v = pi_design.hand_off_box(arm, q, 0.02)
    assert b_p == pytest.approx(tuple(0.5 * a * 0.02**2)) and b_v == pytest.approx(tuple(0.05 * a * 0.02))


def test_a_refusal_names_the_joints_and_a_sample_period_that_works():
    arm, q = load_puma600(), _rad(TARGETS_DEG["case-i"])
    d = pi_design.design_pi(arm, q, 0.02)
    assert not d.ok and "joint 1: gain margin" in d.verdict()
    works = float(d.verdict().rsplit("a sample_period of ", 1)[1].split(" s works here")[0])
    assert 0.005 < works < 0.02 and pi_design.design_pi(arm, q, works).ok


def test_a_box_inside_the_end_games_reach_is_refused():
    """The end game may leave a joint up to a_max dT^2 / 8 from its target: a box smaller than that might never
    be entered, so the check refuses it, naming the joint."""
    arm, q = load_puma600(), _rad(TARGETS_DEG["case-ii"])
    reach = pi_loop.end_game_reach(pi_loop.linearise(_model(), q), arm.u_max, 0.02)
    b_p = (0.5 * reach[0], 0.03, 0.06)
    d = pi_design.design_pi(arm, q, 0.02, b_p=b_p)
    assert not d.ok and any(p.startswith("joint 1: b_p") and "end game's reach" in p for p in d.problems)
    assert not any(p.startswith(("joint 2: b_p", "joint 3: b_p")) for p in d.problems)


# ---- python-control's verification -----------------------------------------------------------------------------

@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_python_control_verifies_every_plant_the_rule_checked(coupling):
    d = _design("case-ii", 0.0, 1e-3, coupling)
    v = d.verification
    assert d.ok and v is not None and v.ok
    assert [p.payload for p in v.plants] == [0.0, FULL]  # believed (0 kg) and the full load
    assert all(p.pole_distance < 1e-9 and p.spectral_radius < 1.0 for p in v.plants)
    assert v.plants[0].spectral_radius == pytest.approx(d.check.believed.spectral_radius, abs=1e-12)
    assert d.as_dict()["verification"]["ok"] is True


def test_python_controls_verdict_decides_the_design():
    """A design whose gains python-control finds unstable is not ok, whatever the rule's own check said."""
    d = _design("case-i", 0.0, 1e-3)
    tampered = replace(d, gains=_continuous_triple_pole(_model(), d.q_target, 400.0), verification=None)
    v = control_check.verify(tampered, load_puma600())
    assert not v.ok and any("python-control: the sampled coupled loop is unstable" in p for p in v.problems)
    assert any("differ from the rule's" in p for p in v.problems)  # d.check holds the other gains' poles
    assert not replace(tampered, verification=v).ok and tampered.ok


@pytest.mark.parametrize("payload", [0.0, FULL])
def test_no_stable_decentralised_design_at_the_upright_target_at_20_ms_is_refused(payload):
    d = design.design_pi(load_puma600().with_payload(payload), _rad(TARGETS_DEG["case-i"]), 0.02)
    assert not d.ok
    assert d.verdict().startswith("NO STABLE DECENTRALISED PI DESIGN") and "dT = 0.02 s" in d.verdict()
    assert d.as_dict()["ok"] is False and d.check.problems


def test_jacobi_is_checked_with_its_delay():
    """At 5 ms the delay costs case I's full-load design; case II still has one."""
    assert not _design("case-i", FULL, 5e-3, "jacobi").ok
    d = _design("case-ii", 0.0, 1e-3, "jacobi")
    assert d.ok and d.check.coupling == "jacobi" and d.check.believed.poles.size == 12


def test_fmu_parameter_names_and_json_lists():
    d = _design("case-ii", 0.0, 1e-3)
    params = d.fmu_parameters()
    assert set(params) == {f"{n}[{j}]" for n in ("kp", "ki_p", "ki_v", "kd", "b_p", "b_v") for j in (1, 2, 3)}
    lists = d.as_dict()["parameters"]
    assert all(len(v) == 3 for v in lists.values()) and lists["kp"] == list(d.gains.kp)
    assert params["b_p[2]"] == d.b_p[1]


# ---- the nonlinear arm, started inside the hand-off box -------------------------------------------------------

@pytest.mark.parametrize(("target", "payload", "dt"), [
    *((t, p, 1e-3) for t in TARGETS_DEG for p in (0.0, FULL)), ("case-i", 0.0, 5e-3), ("case-ii", FULL, 5e-3)])
def test_nonlinear_arm_started_in_the_box_comes_to_rest_without_saturating(target, payload, dt):
    d = _design(target, payload, dt)
    arm = load_puma600().with_payload(payload)
    cfg = nmtf.default_config(arm, d.q_target, dt, gains=d.gains, b_p=d.b_p, b_v=d.b_v)
    # every joint at 90 % of the box in angle and speed, the signs adding up in the PI's first torque
    signs = (1.0, -1.0, 1.0)
    q0 = tuple(q + 0.9 * s * b for q, s, b in zip(d.q_target, signs, d.b_p, strict=True))
    qd0 = tuple(0.9 * s * b for s, b in zip(signs, d.b_v, strict=True))
    rec = run_inprocess(arm, arm, cfg, q0, qd0, 1.5 if dt < 2e-3 else 3.0)
    assert np.all(rec.mode == nmtf.PI)  # handed off at the first sample
    assert np.all(np.abs(rec.u) < np.array(arm.u_max))  # never saturated
    tail = rec.t > rec.t[-1] - 0.2
    assert np.all(np.abs(rec.q[tail] - np.array(d.q_target)) < math.radians(0.01))
    assert np.all(np.abs(rec.qd[tail]) < 1e-3)


def test_a_design_is_remembered_per_process_for_equal_arguments_only() -> None:
    arm = load_puma600()
    q = [0.0, math.radians(-60.0), math.radians(210.0)]
    first = design.design_pi(arm, q, 1e-3)
    assert design.design_pi(arm, tuple(q), 1e-3, "gauss-seidel", list(pi_design.hand_off_box(arm, q, 1e-3)[0])) is first
    other = design.design_pi(arm, q, 2e-3)
    assert other is not first and other.sample_period == 2e-3 and first.sample_period == 1e-3
    assert design.design_pi(arm.with_payload(2.25, 0.3), q, 1e-3) is not first


def test_sweep_points_share_design_inputs_exactly_when_the_design_cannot_differ() -> None:
    from orchestrator import scenario

    lam = [mapping.design_inputs(p) for _, p in scenario.load("lambda-sweep").points()]
    dts = [mapping.design_inputs(p) for _, p in scenario.load("dt-sweep").points()]
    assert len(lam) == 4 and len(set(lam)) == 1  # lambda does not enter the PI design
    assert len(set(dts)) == len(dts) == 5  # the sample period does
