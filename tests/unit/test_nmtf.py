"""The NMTF controller's pieces against independent facts: eq. (12), eq. (20), Section II-C and II-D."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest
from nmtf_controller import nmtf, pi, switching
from puma_plant import dynamics
from puma_plant.params import load_puma600

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
CASE_II_Q0 = tuple(math.radians(v) for v in (45.0, -30.0, 150.0))
CASE_II_QF = tuple(math.radians(v) for v in (0.0, -60.0, 210.0))


def _random_state(rng: random.Random):
    q = tuple(rng.uniform(lo, hi) for lo, hi in zip(ARM.q_min, ARM.q_max, strict=True))
    qd = tuple(rng.uniform(-3, 3) for _ in range(3))
    u = tuple(rng.uniform(-m, m) for m in ARM.u_max)
    return q, qd, u


def test_joint_model_is_exact_when_the_coupling_torques_are_current():
    """q''_j = alpha_j u_j + beta_j(u) reproduces the full forward dynamics for any u (eq. 12)."""
    rng = random.Random(3)
    for _ in range(200):
        q, qd, u = _random_state(rng)
        p = nmtf.joint_params(MODEL, q, qd, u)
        qdd = dynamics.forward_dynamics(MODEL, q, qd, u)
        for j in range(3):
            assert p.alpha[j] * u[j] + p.beta[j] == pytest.approx(qdd[j], rel=1e-10, abs=1e-9)


def test_alpha_is_the_diagonal_of_the_inverse_not_the_inverse_of_the_diagonal():
    rng = random.Random(4)
    q, qd, u = _random_state(rng)
    p = nmtf.joint_params(MODEL, q, qd, u)
    dinv = np.linalg.inv(pi.full(dynamics.mass_matrix(MODEL, q)))
    np.testing.assert_allclose(p.alpha, np.diag(dinv), rtol=1e-12)
    assert not np.allclose(p.alpha, 1.0 / np.diag(pi.full(dynamics.mass_matrix(MODEL, q))), rtol=1e-3)


def test_final_parameters_use_the_holding_torque():
    """At rest at q_f with u = g(q_f), the joint model predicts no acceleration; beta_f = -alpha_f g_j."""
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    pf = nmtf.final_params(MODEL, cfg)
    g = dynamics.gravity(MODEL, CASE_II_QF)
    for j in range(3):
        assert pf.alpha[j] * g[j] + pf.beta[j] == pytest.approx(0.0, abs=1e-9)
        assert pf.beta[j] == pytest.approx(-pf.alpha[j] * g[j], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("eta", [0.0, 0.25, 0.5, 1.0])
def test_averaged_parameters_follow_footnote_3(eta):
    now = nmtf.JointParams((1.0, 2.0, 3.0), (-4.0, 5.0, 6.0))
    final = nmtf.JointParams((3.0, 2.0, 1.0), (4.0, -5.0, 7.0))  # no zero: a sign slip would hide behind it
    p = nmtf.averaged(now, final, eta)
    for j in range(3):
        assert p.alpha[j] == pytest.approx(eta * now.alpha[j] + (1 - eta) * final.alpha[j])
        assert p.beta[j] == pytest.approx(eta * now.beta[j] + (1 - eta) * final.beta[j])


@pytest.mark.parametrize(
    "q0_deg, qf_deg",
    [((60, -80, 80), (40, -90, 90)), ((45, -30, 150), (0, -60, 210)), ((-45, 45, 60), (0, -45, 150))],
)
def test_synchronisation_equalises_final_times_or_reports_why_not(q0_deg, qf_deg):
    q0 = tuple(math.radians(v) for v in q0_deg)
    cfg = nmtf.default_config(ARM, tuple(math.radians(v) for v in qf_deg))
    p = nmtf.averaged(nmtf.joint_params(MODEL, q0, (0, 0, 0), dynamics.gravity(MODEL, q0)),
                      nmtf.final_params(MODEL, cfg), cfg.eta)
    lambdas, t_sync, ok = nmtf.synchronise(cfg, p, q0, (0.0, 0.0, 0.0))
    times = [nmtf.final_time(cfg, p, q0, (0, 0, 0), j, cfg.lam) for j in range(3)]
    assert t_sync == pytest.approx(max(times))
    for j in range(3):
        assert cfg.lam * cfg.lambda_min_ratio <= lambdas[j] <= cfg.lam
        t_j = nmtf.final_time(cfg, p, q0, (0, 0, 0), j, lambdas[j])
        if ok[j]:
            assert t_j == pytest.approx(t_sync, rel=1e-6)
        else:  # no root: even the smallest lambda_j leaves the joint early, and it is said
            floor = nmtf.final_time(cfg, p, q0, (0, 0, 0), j, cfg.lam * cfg.lambda_min_ratio)
            assert floor < t_sync
            assert t_j <= t_sync


def test_case_ii_reports_joints_that_cannot_be_slowed():
    """Case II: joints 2 and 3 ride gravity (cases B/C); T_j(lambda_j) is flat below T: reported, not hidden."""
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    _, state = nmtf.step(MODEL, cfg, nmtf.final_params(MODEL, cfg), nmtf.initial_state(MODEL, CASE_II_Q0),
                         CASE_II_Q0, (0.0, 0.0, 0.0))
    assert state.sync_ok[0]
    assert not all(state.sync_ok)
    assert all(lam > 0.0 for lam in state.lambdas)


def test_a_joint_that_cannot_be_slowed_keeps_lambda_at_its_case_knee():
    """Case II, stated variant: joints 2 and 3 have no root of T_j(lambda_j) = T; each keeps lambda_j at
    |beta_j| / alpha_j (the boundary of cases A and B/C), clipped to [lam * lambda_min_ratio, lam]."""
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    p = nmtf.sample_params(MODEL, cfg, nmtf.final_params(MODEL, cfg), nmtf.initial_state(MODEL, CASE_II_Q0),
                           CASE_II_Q0, (0.0, 0.0, 0.0))
    lambdas, _, ok = nmtf.synchronise(cfg, p, CASE_II_Q0, (0.0, 0.0, 0.0))
    assert ok == (True, False, False)
    for j in (1, 2):
        knee = abs(p.beta[j]) / p.alpha[j]
        assert lambdas[j] == min(max(cfg.lam * cfg.lambda_min_ratio, knee), cfg.lam)
        assert lambdas[j] != pytest.approx(abs(p.beta[j]), rel=1e-3)  # not the paper variant's knee


def test_synchronise_does_what_its_docstring_says_where_there_is_no_root():
    """Its docstring said lambda_j "stays at that floor" (lam * lambda_min_ratio) where T_j(lambda_j) = T has no
    root; the code sets the knee (Lambda = |beta_j|: |beta_j| / alpha_j stated, |beta_j| as printed) clipped to
    [floor, lam], so the floor only where the knee is below it, as for a joint already at its target."""
    gains = pi.PIGains((1.0,) * 3, (1.0,) * 3, (0.0,) * 3, (1.0,) * 3)
    cfg = nmtf.ControllerConfig(q_target=(0.0, 0.0, 0.0), u_min=(-10.0,) * 3, u_max=(10.0,) * 3, b_p=(1e-3,) * 3,
                                b_v=(1e-2,) * 3, gains=gains, lam=100.0)
    floor = cfg.lam * cfg.lambda_min_ratio
    q, qd = (1.0, 0.01, 0.0), (0.0, 0.0, 0.0)  # joint 1 is the slowest; joint 2 rides its drift; joint 3 is there
    p = nmtf.JointParams((1.0, 2.0, 1.0), (0.0, 8.0, 0.0))
    assert nmtf.synchronise(cfg, p, q, qd)[0] == (cfg.lam, 4.0, floor)  # |beta| / alpha = 4 rad/s^2 / 2
    assert nmtf.synchronise(replace(cfg, variant="paper"), p, q, qd)[0] == (cfg.lam, 8.0, floor)  # |beta| = 8
    weak = nmtf.JointParams((1.0, 1.0, 1.0), (0.0, 0.05, 0.0))  # its knee, 0.05, is below the floor
    lambdas, _, ok = nmtf.synchronise(cfg, weak, q, qd)
    assert lambdas == (cfg.lam, floor, floor) and ok == (True, False, False)
    doc = " ".join(nmtf.synchronise.__doc__.split())
    assert "stays at that floor" not in doc and "lambda_j is set to the knee" in doc


JOINT3_LONGEST_Q0 = (CASE_II_QF[0] + 0.05, CASE_II_QF[1], CASE_II_QF[2] - 1.0)  # joint 3 moves most


@pytest.mark.parametrize(("q0", "slowest"), [(CASE_II_Q0, 0), (JOINT3_LONGEST_Q0, 2)], ids=["case-ii", "joint-3"])
def test_without_synchronisation_every_joint_keeps_lambda_and_T_is_the_slowest_joints(q0, slowest):
    cfg = nmtf.default_config(ARM, CASE_II_QF, sync=False)
    pf = nmtf.final_params(MODEL, cfg)
    state0 = nmtf.initial_state(MODEL, q0)
    p = nmtf.sample_params(MODEL, cfg, pf, state0, q0, (0.0, 0.0, 0.0))
    _, state = nmtf.step(MODEL, cfg, pf, state0, q0, (0.0, 0.0, 0.0))
    assert state.lambdas == (cfg.lam,) * 3
    times = [nmtf.final_time(cfg, p, q0, (0.0, 0.0, 0.0), j, cfg.lam) for j in range(3)]
    assert state.t_sync == max(times) and times.index(max(times)) == slowest


def _mid_move(cfg: nmtf.ControllerConfig, **changes) -> nmtf.NmtfState:
    """A state five samples into case II, synchronised at lam."""
    return replace(nmtf.initial_state(MODEL, CASE_II_QF), k=5, lambdas=(cfg.lam,) * 3, t_sync=0.1, **changes)


def _joint_in_its_box(cfg: nmtf.ControllerConfig, j: int) -> tuple[float, float, float]:
    q = [qf + 0.3 for qf in CASE_II_QF]
    q[j] = CASE_II_QF[j] + 0.5 * cfg.b_p[j]
    return q[0], q[1], q[2]


@pytest.mark.parametrize("j", [0, 1, 2])
def test_the_joints_hand_off_together(j):
    """Under the end game, joint j alone inside its box waits on the law; all inside: all go to PI at once."""
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    pf = nmtf.final_params(MODEL, cfg)
    state = _mid_move(cfg)
    _, after = nmtf.step(MODEL, cfg, pf, state, _joint_in_its_box(cfg, j), (0.0, 0.0, 0.0))
    assert after.mode == (nmtf.NMTF,) * 3
    outside = [0.0, 0.0, 0.0]
    outside[j] = 1.01 * cfg.b_v[j]  # every angle inside, joint j too fast: still nobody
    inside = tuple(qf + 0.5 * bp for qf, bp in zip(CASE_II_QF, cfg.b_p, strict=True))
    assert nmtf.step(MODEL, cfg, pf, state, inside, tuple(outside))[1].mode == (nmtf.NMTF,) * 3
    outside[j] = 0.99 * cfg.b_v[j]
    assert nmtf.step(MODEL, cfg, pf, state, inside, tuple(outside))[1].mode == (nmtf.PI,) * 3


@pytest.mark.parametrize("j", [0, 1, 2])
def test_without_the_end_game_the_hand_off_is_per_joint(j):
    """The paper's law (end_game False): only joint j inside its box goes to PI, the others stay on the law."""
    cfg = nmtf.default_config(ARM, CASE_II_QF, end_game=False)
    pf = nmtf.final_params(MODEL, cfg)
    state = _mid_move(cfg)
    _, state = nmtf.step(MODEL, cfg, pf, state, _joint_in_its_box(cfg, j), (0.0, 0.0, 0.0))
    assert state.mode == tuple(nmtf.PI if i == j else nmtf.NMTF for i in range(3))


def _near_the_target(j: int, z_v: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Joint j a hair from its target, moving at z_v; the others 0.3 rad out, at rest."""
    q = [qf + 0.3 for qf in CASE_II_QF]
    q[j] = CASE_II_QF[j] + 1e-6
    qd = [0.0, 0.0, 0.0]
    qd[j] = z_v
    return tuple(q), tuple(qd)


@pytest.mark.parametrize("j", [0, 1, 2])
@pytest.mark.parametrize("z_v", [-0.03, 0.02])
def test_the_end_game_stops_a_joint_within_the_sample_its_plan_ends_in(j, z_v):
    """Where joint j's plan ends inside the coming sample, its torque gives it the acceleration -z_v / dT on the
    full model with the other joints' torques of this sample; the others keep the law's torques. Without the
    end game it is the sampled law's torque."""
    cfg = replace(nmtf.default_config(ARM, CASE_II_QF), b_p=(1e-9,) * 3, b_v=(1e-9,) * 3)  # none in its box
    pf = nmtf.final_params(MODEL, cfg)
    state = _mid_move(cfg, u_prev=dynamics.gravity(MODEL, CASE_II_QF))
    q, qd = _near_the_target(j, z_v)
    p = nmtf.sample_params(MODEL, cfg, pf, state, q, qd)
    prob = nmtf.joint_problem(cfg, p, j, cfg.lam)
    plan = switching.plan(q[j] - CASE_II_QF[j], z_v, prob)
    assert 0.0 < plan.final_time < cfg.sample_period  # the plan ends inside the sample
    u, after = nmtf.step(MODEL, cfg, pf, state, q, qd)
    assert after.mode == (nmtf.NMTF,) * 3 and after.u_prev == u
    assert cfg.u_min[j] < u[j] < cfg.u_max[j]  # not a bound: the stopping torque
    assert dynamics.forward_dynamics(MODEL, q, qd, u)[j] == pytest.approx(-z_v / cfg.sample_period, rel=1e-9)
    law = [switching.sampled_control(q[i] - CASE_II_QF[i], qd[i], nmtf.joint_problem(cfg, p, i, cfg.lam),
                                     cfg.sample_period) for i in range(3)]
    assert [u[i] for i in range(3) if i != j] == [law[i] for i in range(3) if i != j]
    paper = replace(cfg, end_game=False)
    assert nmtf.step(MODEL, paper, pf, state, q, qd)[0] == tuple(law)
    assert law[j] != u[j]


def test_every_joint_stopped_at_once_is_computed_torque():
    """All three plans end inside the sample: u = D(q) a + f(q, q') with a = -q' / dT, the full inverse
    dynamics (within the bounds)."""
    cfg = replace(nmtf.default_config(ARM, CASE_II_QF), b_p=(1e-9,) * 3, b_v=(1e-9,) * 3)  # none in its box
    pf = nmtf.final_params(MODEL, cfg)
    state = _mid_move(cfg, u_prev=dynamics.gravity(MODEL, CASE_II_QF))
    q = tuple(qf + 1e-6 for qf in CASE_II_QF)
    qd = (0.02, -0.03, 0.04)
    u, after = nmtf.step(MODEL, cfg, pf, state, q, qd)
    assert after.mode == (nmtf.NMTF,) * 3
    expected = dynamics.inverse_dynamics(MODEL, q, qd, tuple(-v / cfg.sample_period for v in qd))
    assert u == pytest.approx(expected, rel=1e-9)


def test_the_laws_defaults_are_the_controller_fmus_start_values():
    """A ControllerConfig built without lam, eta or sample_period behaves as the FMU does when a host sets
    none of them."""
    from nmtf_controller.fmu import VARIABLES

    start = {v.name: v.start for v in VARIABLES}
    cfg = nmtf.ControllerConfig(q_target=CASE_II_QF, u_min=(-1.0,) * 3, u_max=(1.0,) * 3, b_p=(0.1,) * 3,
                                b_v=(0.1,) * 3, gains=pi.PIGains((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))
    assert (cfg.lam, cfg.eta, cfg.sample_period) == (start["lambda"], start["eta"], start["sample_period"])
    assert cfg.end_game is start["end_game"] is True


def test_handoff_is_latched_and_bumpless():
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    pf = nmtf.final_params(MODEL, cfg)
    state = _mid_move(cfg)
    inside = tuple(qf + 0.5 * bp for qf, bp in zip(CASE_II_QF, cfg.b_p, strict=True))
    u, state = nmtf.step(MODEL, cfg, pf, state, inside, (0.0, 0.0, 0.0))
    assert state.mode == (nmtf.PI,) * 3
    g = dynamics.gravity(MODEL, CASE_II_QF)
    for j in range(3):  # output = holding torque + P on the error: no jump to a bang value
        e_p = CASE_II_QF[j] - inside[j]
        assert u[j] == pytest.approx(min(max(g[j] + cfg.gains.kp[j] * e_p, cfg.u_min[j]), cfg.u_max[j]))
    far = tuple(qf + 0.3 for qf in CASE_II_QF)
    _, state = nmtf.step(MODEL, cfg, pf, state, far, (1.0, 1.0, 1.0))
    assert state.mode == (nmtf.PI,) * 3  # latched


def test_torques_stay_within_asymmetric_bounds():
    cfg = nmtf.default_config(ARM, CASE_II_QF, u_min=(-120.0, -250.0, -60.0), u_max=(280.0, 90.0, 150.0))
    pf = nmtf.final_params(MODEL, cfg)
    state = nmtf.initial_state(MODEL, CASE_II_Q0)
    rng = random.Random(7)
    for _ in range(300):
        q, qd, _ = _random_state(rng)
        u, state = nmtf.step(MODEL, cfg, pf, state, q, qd)
        for j in range(3):
            assert cfg.u_min[j] <= u[j] <= cfg.u_max[j]


def _coast_switches(law, p: switching.JointProblem, z: float, v: float, dt: float, n: int) -> tuple[int, float, float]:
    """Sample a constant-parameter joint with a held torque; count torque changes."""
    switches, u_prev = 0, None
    for _ in range(n):
        u = law(z, v, p, dt)
        if u_prev is not None and u != u_prev:
            switches += 1
        u_prev = u
        a = p.alpha * u + p.beta
        z, v = z + v * dt + 0.5 * a * dt * dt, v + a * dt
    return switches, z, v


def test_sampled_law_does_not_chatter_on_the_drift_curve():
    """Case B: the optimum slides along z = v^2 / (2 beta) with u = 0. The pure law, sampled, flips
    between u_max and u_min around the curve; the sampled rule coasts."""
    p = switching.JointProblem(alpha=0.8, beta=40.0, u_min=-200.0, u_max=200.0, lam=10.0)
    assert switching.case(p) == "B"
    v0 = -4.0
    z0 = v0 * v0 / (2 * p.beta) + 1e-4  # just right of the drift curve
    n = int(-v0 / p.beta / 1e-3)
    sampled = _coast_switches(switching.sampled_control, p, z0, v0, 1e-3, n)
    pure = _coast_switches(lambda z, v, pp, dt: switching.control(z, v, pp), p, z0, v0, 1e-3, n)
    assert sampled[0] <= 2
    assert pure[0] >= 10 * max(sampled[0], 1)
    assert abs(sampled[1]) < 1e-3 and abs(sampled[2]) < 0.1


def test_an_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="variant must be 'stated' or 'paper'"):
        switching.control(0.1, 0.0, switching.JointProblem(1.0, 0.0, -1.0, 1.0, 1.0, "Stated"))


def test_the_first_sample_takes_the_holding_torque_where_it_measures():
    """u(k-1) at the first sample is g(q) of the first measurement, whatever the state was built from."""
    cfg = nmtf.default_config(ARM, CASE_II_QF)
    pf = nmtf.final_params(MODEL, cfg)
    q = tuple(math.radians(v) for v in (60.0, -80.0, 80.0))
    u_a, s_a = nmtf.step(MODEL, cfg, pf, nmtf.initial_state(MODEL, q), q, (0.0, 0.0, 0.0))
    u_b, s_b = nmtf.step(MODEL, cfg, pf, nmtf.initial_state(MODEL, CASE_II_Q0), q, (0.0, 0.0, 0.0))
    assert u_a == u_b and s_a == s_b
