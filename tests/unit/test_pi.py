"""The PI stage and the gain rule as the controller uses it: the linear check must predict what the nonlinear arm
does."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from nmtf_controller import nmtf, pi, pi_design, pi_loop
from puma_plant import dynamics
from puma_plant.params import load_puma600

from orchestrator.cosim.inprocess import run_inprocess

TARGETS_DEG = {"case-i": (40.0, -90.0, 90.0), "case-ii": (0.0, -60.0, 210.0), "case-iii": (0.0, -45.0, 150.0)}


def _rad(v):
    return tuple(math.radians(x) for x in v)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("dt", [1e-3, 2e-3, 5e-3])
@pytest.mark.parametrize("payload", [0.0, 2.25])
@pytest.mark.parametrize("target", list(TARGETS_DEG))
def test_default_config_takes_the_rules_gains_and_box(target, payload, dt, coupling):
    """Without gains or box, the configuration is the rule's design (gains and fitted b_p) on the box rule's box,
    whose loop is stable."""
    arm = load_puma600().with_payload(payload)
    qf = _rad(TARGETS_DEG[target])
    d = pi_design.design_pi(arm, qf, dt, coupling)
    if not d.ok:  # case I at 5 ms with jacobi has no design: the configuration says so
        with pytest.raises(ValueError, match="NO STABLE DECENTRALISED PI DESIGN"):
            nmtf.default_config(arm, qf, dt, coupling)
        return
    cfg = nmtf.default_config(arm, qf, dt, coupling)
    assert cfg.gains == d.gains and cfg.b_p == d.b_p and cfg.b_v == pi_design.hand_off_box(arm, qf, dt)[1]
    assert d.b_p_requested == pi_design.hand_off_box(arm, qf, dt)[0]
    lin = pi_loop.linearise(dynamics.ArmModel.from_params(arm), qf)
    assert pi.spectral_radius(pi_loop.loop_matrix(lin, cfg.gains, dt, coupling)) < 1.0


def test_gravity_stiffness_matches_the_closed_form_gradient():
    model = dynamics.ArmModel.from_params(load_puma600())
    q = _rad((10.0, -30.0, 60.0))
    G = np.array(dynamics.gravity_gradient(model, q))
    assert np.allclose(G, G.T, atol=1e-6)  # g is a gradient (of the potential energy)
    assert np.all(G[0] == 0.0) and np.all(G[:, 0] == 0.0)  # no gravity torque on or from the waist


def _start_in_box(payload: float, gains: pi.PIGains | None, t_end: float, fraction: float = 0.8):
    """Start at rest at fraction * b_p from case I's near-upright target: every joint hands off at once."""
    arm = load_puma600().with_payload(payload)
    qf = _rad(TARGETS_DEG["case-i"])
    settings = {} if gains is None else {"gains": gains}
    cfg = nmtf.default_config(arm, qf, **settings)
    q0 = tuple(q + fraction * b for q, b in zip(qf, cfg.b_p, strict=True))
    rec = run_inprocess(arm, arm, cfg, q0, (0.0, 0.0, 0.0), t_end)
    return cfg, rec


@pytest.mark.parametrize("payload", [0.0, 2.25])
def test_nonlinear_arm_started_in_the_box_comes_to_rest_without_saturating(payload):
    """The rule's box is sized so the PI does not saturate in it: started anywhere inside, it brings the arm to
    rest within u_max."""
    cfg, rec = _start_in_box(payload, None, 1.0)
    assert np.all(rec.mode == nmtf.PI)
    assert np.all(np.abs(rec.u) < np.array(cfg.u_max))
    tail = rec.t > 0.8
    assert np.all(np.abs(rec.q[tail] - np.array(cfg.q_target)) < math.radians(0.01))
    assert np.all(np.abs(rec.qd[tail]) < 1e-3)


def test_a_bad_gain_set_is_reported_unstable_and_is():
    """The check can fail: gains far beyond what a 1 ms sample tolerates."""
    model = dynamics.ArmModel.from_params(load_puma600())
    qf = _rad(TARGETS_DEG["case-i"])
    lin = pi_loop.linearise(model, qf)
    bad = pi_design.design_gains(lin, 1e-3, (400.0, 400.0, 400.0))  # each joint alone is fine, the coupled loop not
    assert pi.spectral_radius(pi_loop.loop_matrix(lin, bad, 1e-3)) > 1.0
    # a small start keeps the loop linear (no saturation): there the unstable mode must grow
    cfg, rec = _start_in_box(0.0, bad, 0.1, fraction=1e-3)
    err = np.abs(rec.q - np.array(cfg.q_target)).max(axis=1)
    assert err[-10:].max() > 10 * err[0]
    cfg, rec = _start_in_box(0.0, None, 0.1, fraction=1e-3)
    err = np.abs(rec.q - np.array(cfg.q_target)).max(axis=1)
    assert err[-10:].max() < err[0]


def _coupling_calls() -> dict:
    """Each function of the loop that takes a coupling, called with one at case I's target at 1 ms."""
    arm = load_puma600()
    qf = _rad(TARGETS_DEG["case-i"])
    lin = pi_loop.linearise(dynamics.ArmModel.from_params(arm), qf)
    gains = pi_design.design_gains(lin, 1e-3, (20.0, 20.0, 20.0))
    Ad, Bd = pi_loop.sampled_plant(lin, 1e-3)
    kp, ki_p, ki_v, kd = pi_loop.gain_arrays([gains])
    box = ((0.01, 0.01, 0.01), (0.1, 0.1, 0.1))
    return {
        "pi.loop_matrix": lambda c: pi.loop_matrix(Ad, Bd, gains, 1e-3, c),
        "loop_matrix": lambda c: pi_loop.loop_matrix(lin, gains, 1e-3, c),
        "loop_transfer": lambda c: pi_loop.loop_transfer(Ad, Bd, gains, 1e-3, c, 0),
        "loop_margins": lambda c: pi_loop.loop_margins(lin, gains, 1e-3, c),
        "transient_peak": lambda c: pi_loop.transient_peak(lin, gains, 1e-3, c, *box),
        "check_loop": lambda c: pi_loop.check_loop(lin, gains, 1e-3, c, 0.0, margins=False),
        "check_gains": lambda c: pi_loop.check_gains(arm, qf, gains, 1e-3, c, *box),
        "batch_matrices": lambda c: pi_loop.batch_matrices(Ad, Bd, kp, ki_p, ki_v, kd, 1e-3, c, np.ones((1, 3))),
    }


@pytest.mark.parametrize("name", ["pi.loop_matrix", "loop_matrix", "loop_transfer", "loop_margins", "transient_peak",
                                  "check_loop", "check_gains", "batch_matrices"])
@pytest.mark.parametrize("bad", ["Jacobi", "gauss_seidel", ""])
def test_a_coupling_that_is_not_one_of_the_couplings_is_refused_naming_it(name, bad):
    """These functions took any string but "gauss-seidel" for jacobi: a misspelt coupling was checked, silently,
    as the delayed loop."""
    from nmtf_controller.choices import COUPLINGS

    call = _coupling_calls()[name]
    with pytest.raises(ValueError, match=f"coupling must be one of gauss-seidel, jacobi, got {bad!r}"):
        call(bad)
    if name in ("pi.loop_matrix", "loop_matrix", "batch_matrices"):
        assert [call(c).shape[-1] for c in COUPLINGS] == [9, 12]  # the known ones as before


def test_damping_is_defined_at_a_deadbeat_pole_and_at_z_1(recwarn):
    """-Re(s)/|s| with s = log(z)/dT is inf/inf at z = 0 and 0/0 at z = 1: both gave NaN (with a divide warning at
    z = 0), and a loop's min_damping with them. A deadbeat pole has zeta 1 (its limit from every direction); an
    integrator at z = 1 neither decays nor grows: 0, as on the rest of the unit circle. Elsewhere unchanged."""
    dt = 1e-3
    others = np.array([0.5, -0.5, 0.9 * np.exp(0.3j), np.exp(0.3j), 1.0 + 1e-9, 1e-300])
    got = pi_loop.damping(np.array([0.0, 1.0, *others]), dt)
    assert got[0] == 1.0 and got[1] == 0.0
    s = np.log(others.astype(complex)) / dt
    assert np.allclose(got[2:], -s.real / np.abs(s), rtol=1e-12, atol=1e-12)
    assert not recwarn.list
    check = pi_loop.LoopCheck(0.0, np.array([0.0, 1.0, 0.5]), 1.0, pi_loop.damping(np.array([0.0, 1.0, 0.5]), dt),
                              None)
    assert check.min_damping == 0.0


def test_anti_windup_holds_the_integrator_while_saturated():
    g = pi.PIGains(kp=(1e4,) * 3, ki_p=(1e5,) * 3, ki_v=(0.0,) * 3, kd=(0.0,) * 3)
    raw = pi.pi_output(0, g, 0.1, 0.0, 50.0)
    u, integ = pi.pi_update(0, g, 0.1, 0.0, 50.0, raw, -300.0, 300.0, 1e-3)
    assert u == 300.0 and integ == 50.0  # saturated high, error still positive: no integration
    u, integ = pi.pi_update(0, g, -0.001, 0.0, 50.0, pi.pi_output(0, g, -0.001, 0.0, 50.0), -300.0, 300.0, 1e-3)
    assert integ == pytest.approx(50.0 - 1e-3 * 1e5 * 0.001)  # unsaturated: integrates


def test_no_stable_design_is_refused():
    with pytest.raises(ValueError, match="NO STABLE DECENTRALISED PI DESIGN"):
        nmtf.default_config(load_puma600(), _rad(TARGETS_DEG["case-i"]), 0.2)


def test_integrator_starts_at_the_holding_torque_not_the_last_bang():
    arm = load_puma600()
    model = dynamics.ArmModel.from_params(arm)
    qf = _rad(TARGETS_DEG["case-ii"])
    cfg = nmtf.default_config(arm, qf)
    state = replace(nmtf.initial_state(model, qf), k=3, u_prev=(300.0, -400.0, 200.0), lambdas=(100.0,) * 3)
    _, state = nmtf.step(model, cfg, nmtf.final_params(model, cfg), state, qf, (0.0, 0.0, 0.0))
    assert state.integ == pytest.approx(dynamics.gravity(model, qf))
