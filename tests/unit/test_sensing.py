"""The paper's law told its encoder counts (``nmtf_controller.sensing``, ``ControllerConfig.encoder``): the velocity
it makes of the counts, the hold, the PI's frozen integrator and the gain rule's bound on kd; told nothing, the law
is the one without encoders."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from nmtf_controller import nmtf, pi, pi_design, sensing
from puma_plant import drive, dynamics
from puma_plant.params import load_puma600

R = 1e-4  # rad: about a PUMA 560 count
DT = 1e-3


def _read(q_true: list[float]) -> tuple[float, ...]:
    """Encoder readings of a joint's true angles, the newest first."""
    return tuple(drive.quantised((q, 0.0, 0.0), (R, 0.0, 0.0))[0] for q in reversed(q_true))


def test_the_longest_window_resolves_rest_speed_and_the_hold_is_slower_than_its_lag():
    assert sensing.window(R, DT) == 10  # one count over 10 ms is 0.01 rad/s
    assert sensing.window(R, 0.02) == 1  # at 20 ms the plain difference already resolves 0.005 rad/s
    assert sensing.window(1.0, DT) == sensing.MAX_WINDOW
    assert sensing.hold_rate(R, DT) == pytest.approx(50.0)  # time constant 20 ms, four times the 5 ms lag
    assert sensing.hold_rate(R, 0.02) == pytest.approx(25.0)


@pytest.mark.parametrize("v", [0.004, 0.03, 0.4, 3.0])
def test_a_straight_motion_is_measured_to_a_count_over_the_window_it_allows(v: float) -> None:
    """A joint moving straight at v is read through the encoder; the estimate errs by at most two counts (one per
    end) over the window, which grows as the motion slows: 0.02 rad/s over 10 ms, the plain difference's 0.2 rad/s
    over 1 ms where it is fast."""
    t = [k * DT for k in range(40)]
    for phase in (0.0, 0.3e-4, 0.71e-4):
        angles = _read([1.0 + phase + v * tk for tk in t])[:sensing.window(R, DT) + 1]
        assert sensing.adaptive_velocity(angles, R, DT) == pytest.approx(v, abs=2.0 * R / DT)
    slow = _read([1.0 + 0.3e-4 + 0.004 * tk for tk in t])[:11]
    assert sensing.adaptive_velocity(slow, R, DT) == pytest.approx(0.004, abs=2.0 * R / (10 * DT))


def test_a_joint_dithering_between_two_counts_is_measured_at_no_more_than_rest_speed() -> None:
    """The plain difference of a dither is 0 or 0.1 rad/s at 1e-4 rad and 1 ms; the estimate is at most one count over
    the longest window, 0.01 rad/s."""
    angles = tuple(R * (k % 3 == 0) for k in range(11))  # counts 1, 0, 0, 1, 0, 0, ...
    assert abs(angles[0] - angles[1]) / DT == pytest.approx(0.1)
    assert abs(sensing.adaptive_velocity(angles, R, DT)) <= R / (10 * DT) * (1 + 1e-9)


def test_braking_shortens_the_window() -> None:
    """Under 100 rad/s^2 (a braking joint) the line through the last readings leaves the band after a few samples:
    the estimate lags by about a sample, not by half the longest window."""
    t = [k * DT for k in range(11)]
    q = [1.0 + 2.0 * tk - 50.0 * tk * tk for tk in t]  # v(t) = 2 - 100 t
    v_now = 2.0 - 100.0 * t[-1]
    assert sensing.adaptive_velocity(_read(q), R, DT) == pytest.approx(v_now, abs=0.1 + 2 * R / DT)


def test_estimate_uses_the_measured_velocity_where_no_count_is_told_or_no_difference_is_known() -> None:
    qd = (0.3, -0.2, 0.1)
    assert sensing.estimate((R, R, R), DT, ((0.0, 0.0, 0.0),), qd) == qd
    angles = ((2 * R, 0.0, R), (R, 0.0, R), (0.0, 0.0, R))
    v = sensing.estimate((R, 0.0, R), DT, angles, qd)
    assert v[1] == qd[1] and v[0] == pytest.approx(R / DT) and v[2] == 0.0
    kept = sensing.remember((R, 0.0, 2 * R), DT, tuple((float(k), 0.0, 0.0) for k in range(30)), (9.0, 9.0, 9.0))
    assert len(kept) == sensing.window(2 * R, DT) + 1 and kept[0] == (9.0, 9.0, 9.0)


def test_the_pi_integrator_holds_within_its_dead_band_only() -> None:
    g = pi.PIGains(kp=(100.0,) * 3, ki_p=(1e4,) * 3, ki_v=(0.0,) * 3, kd=(10.0,) * 3)
    for e_p in (-R, 0.5 * R, R):
        assert pi.pi_update(0, g, e_p, 0.0, 5.0, 5.0, -300.0, 300.0, DT, R)[1] == 5.0
    outside = pi.pi_update(0, g, 1.5 * R, 0.0, 5.0, 5.0, -300.0, 300.0, DT, R)[1]
    assert outside == pytest.approx(5.0 + DT * 1e4 * 1.5 * R)
    without = pi.pi_update(0, g, 0.5 * R, 0.0, 5.0, 5.0, -300.0, 300.0, DT)
    assert without == pi.pi_update(0, g, 0.5 * R, 0.0, 5.0, 5.0, -300.0, 300.0, DT, 0.0)
    assert without[1] == 5.0 + DT * 1e4 * 0.5 * R


def test_the_gain_rule_keeps_a_count_of_velocity_noise_below_rest_speed() -> None:
    arm = load_puma600()
    qf = tuple(math.radians(v) for v in (0.0, -60.0, 210.0))
    exact = pi_design.design_pi(arm, qf, DT)
    told = pi_design.design_pi(arm, qf, DT, counts=(R, R, R))
    assert exact.ok and told.ok and told.counts == (R, R, R) and exact.counts == (0.0, 0.0, 0.0)
    inertia = dynamics.mass_matrix(dynamics.ArmModel.from_params(arm), qf)
    diagonal = (inertia[0], inertia[3], inertia[5])
    quiet = sensing.RESOLVED_SPEED * (1 + 1e-12)
    assert all(kd * R / d <= quiet for kd, d in zip(told.gains.kd, diagonal, strict=True))
    assert all(kd * R / d > 2.0 * sensing.RESOLVED_SPEED for kd, d in zip(exact.gains.kd, diagonal, strict=True))
    assert max(told.omega) < 40.0 <= min(exact.omega)  # about 33 rad/s against 100
    assert pi_design.design_pi(arm, qf, DT, counts=(0.0, 0.0, 0.0)) is exact  # told nothing: the same design
    coarse = pi_design.design_pi(arm, qf, DT, counts=(1e-2, 1e-2, 1e-2))  # no decentralised PI is that quiet
    assert not coarse.ok and "velocity noise" in coarse.verdict()


def _case_ii(**settings):
    arm = load_puma600()
    qf = tuple(math.radians(v) for v in (0.0, -60.0, 210.0))
    return dynamics.ArmModel.from_params(arm), nmtf.default_config(arm, qf, **settings)


def test_told_no_count_the_law_keeps_no_encoder_state() -> None:
    model, cfg = _case_ii()
    assert cfg.encoder == (0.0, 0.0, 0.0)
    told = replace(cfg, encoder=(0.0, 0.0, 0.0))
    p_final = nmtf.final_params(model, cfg)
    state = nmtf.initial_state(model, (0.7, -0.5, 2.6))
    q, qd = (0.7, -0.5, 2.6), (0.1, 0.2, -0.3)
    u, new = nmtf.step(model, cfg, p_final, state, q, qd)
    assert (u, new) == nmtf.step(model, told, p_final, state, q, qd)
    assert new.angles == () and new.held == (False, False, False)


def test_a_joint_whose_end_game_begins_is_held_until_it_leaves_its_box() -> None:
    """Told a count, a joint whose plan ends within the coming sample is stopped (the end game) and from the next
    sample on held by q'' = -2 w e_v - w^2 e_p through the full model, whatever the plan says; pushed out of its box,
    the law takes it back."""
    model, cfg = _case_ii(encoder=(R, R, R))
    qf = cfg.q_target
    p_final = nmtf.final_params(model, cfg)
    far = (qf[0] + 0.5, qf[1] + 0.3, qf[2] + 0.2)  # joints 1 and 2 far away: nobody hands off
    _, state = nmtf.step(model, cfg, p_final, nmtf.initial_state(model, far), far, (0.0, 0.0, 0.0))
    assert state.held == (False, False, False)
    q = (far[0], far[1], qf[2] + 2e-5)  # joint 3 at rest at its target, between two counts, for 10 samples
    state = replace(state, angles=(q,) * 10)
    _, new = nmtf.step(model, cfg, p_final, state, q, (0.0, 0.0, 0.0))
    assert new.held == (False, False, True) and new.mode == (nmtf.NMTF,) * 3
    q2 = (far[0], far[1], qf[2] + 3e-4)
    u, held = nmtf.step(model, cfg, p_final, new, q2, (0.0, 0.0, 0.0))
    assert held.held[2]
    w = sensing.hold_rate(R, DT)
    v = sensing.estimate(cfg.encoder, DT, sensing.remember(cfg.encoder, DT, new.angles, q2), (0.0, 0.0, 0.0))
    minv, f = nmtf.model_terms(model, q2, v)
    a3 = minv[2] * (u[0] - f[0]) + minv[4] * (u[1] - f[1]) + minv[5] * (u[2] - f[2])
    assert a3 == pytest.approx(-2.0 * w * v[2] - w * w * 3e-4, rel=1e-9, abs=1e-9)
    out = (far[0], far[1], qf[2] + 2.0 * cfg.b_p[2])
    _, released = nmtf.step(model, cfg, p_final, held, out, (0.0, 0.0, 0.0))
    assert not released.held[2]
