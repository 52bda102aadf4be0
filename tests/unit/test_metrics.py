"""Move metrics on signals whose answers are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.metrics import first_time_for_good, move_metrics, overshoot_pct, torque_reversals


def _move(t: np.ndarray, q0: float, qf: float, overshoot: float, tau: float) -> np.ndarray:
    """A damped response from q0 to qf whose first peak passes qf by `overshoot` (fraction of the move)."""
    zeta = -math.log(overshoot) / math.sqrt(math.pi**2 + math.log(overshoot) ** 2)
    wn = 1.0 / tau
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    return q0 + (qf - q0) * y


def test_overshoot_is_measured_in_the_direction_of_motion():
    t = np.linspace(0, 2, 20001)
    q = np.column_stack([_move(t, 1.0, 0.0, 0.05, 0.05), _move(t, -1.0, 0.5, 0.10, 0.05), np.full_like(t, 0.3)])
    os_ = overshoot_pct(q, q[0], np.array([0.0, 0.5, 0.3]))
    assert os_ == pytest.approx([5.0, 10.0, 0.0], abs=1e-3)


def test_first_time_for_good_ignores_early_visits():
    t = np.arange(6) * 0.1
    assert first_time_for_good(t, np.array([0, 1, 0, 1, 1, 1], dtype=bool)) == pytest.approx(0.3)
    assert math.isnan(first_time_for_good(t, np.array([1, 1, 1, 1, 1, 0], dtype=bool)))
    assert first_time_for_good(t, np.ones(6, dtype=bool)) == 0.0


def test_costs_are_exact_sums_of_held_torques():
    h = 1e-3
    t = np.arange(1001) * h
    q = np.zeros((t.size, 3))
    q[:, 0] = np.where(t < 0.2, 0.1 * (1 - t / 0.2), 0.0)
    qd = np.zeros_like(q)
    u = np.zeros_like(q)
    u[:100, 0], u[100:200, 0] = 50.0, -30.0
    m = move_metrics(t, q, qd, u, np.zeros(3), lam=100.0, u_max=np.array([100.0, 100.0, 100.0]))
    assert m.fuel == pytest.approx(0.1 * 50 + 0.1 * 30)
    assert m.time_to_rest == pytest.approx(0.2 - h, abs=2 * h)
    assert m.cost_to_rest == pytest.approx(100.0 * m.time_to_rest + 8.0 - 30.0 * (0.2 - m.time_to_rest), rel=1e-9)
    assert m.peak_torque_ratio == pytest.approx([0.5, 0.0, 0.0])
    assert all(math.isnan(x) for x in m.handoff_time)


def test_torque_reversals_count_chatter_not_a_clean_move_or_a_pi_tail():
    u_max = np.array([300.0, 400.0, 200.0])
    clean = np.repeat([[300.0, -400.0, 0.0], [0.0, 0.0, 0.0], [-300.0, 400.0, 10.0], [5.0, -3.0, 12.0]], 10, axis=0)
    assert torque_reversals(clean, u_max) == [1, 1, 0]
    chatter = np.tile([[300.0, 400.0, 200.0], [-300.0, -400.0, -200.0]], (5, 1))  # +-bound every sample
    assert torque_reversals(chatter, u_max) == [9, 9, 9]


def test_fuel_to_rest_is_j_to_rest_without_the_time_weight():
    t = np.arange(400) * 1e-3
    q = np.column_stack([np.where(t < 0.2, 1.0 - t / 0.2, 0.0)] * 3)
    qd = np.column_stack([np.where(t < 0.2, -1 / 0.2, 0.0)] * 3)
    u = np.column_stack([np.where(t < 0.2, 10.0, 1.0)] * 3)
    m = move_metrics(t, q, qd, u, np.zeros(3), 100.0, np.array([300.0, 400.0, 200.0]))
    assert m.time_to_rest == pytest.approx(0.2)
    assert m.cost_to_rest == pytest.approx(m.fuel_to_rest + 100.0 * m.time_to_rest)
    assert m.fuel_to_rest == pytest.approx(30.0 * 0.2) and m.fuel > m.fuel_to_rest


def _encoded(t: np.ndarray, q: np.ndarray, count: float) -> tuple[np.ndarray, np.ndarray]:
    """Angles quantised to ``count`` and their backward difference over the sample period, as the plant reports
    them with ``velocity_output = difference``."""
    qq = np.round(q / count) * count
    qd = np.vstack([np.zeros((1, q.shape[1])), np.diff(qq, axis=0) / np.diff(t)[:, None]])
    return qq, qd


def test_rest_with_encoders_is_judged_over_the_window_one_count_takes_at_the_rest_speed():
    """A joint dithering between two counts at the target has differenced velocities of 0.1 rad/s: at rest, as
    far as the encoder can tell. One creeping at twice the rest speed is never at rest, though it stays within the
    angle band for the whole record."""
    from orchestrator.metrics import REST_SPEED, at_rest

    count, t = 1e-4, np.arange(400) * 1e-3
    dither = np.where(np.arange(400) % 3 == 0, 0.6, -0.4) * count  # the counts 1 and 0, back and forth
    creep = -4e-4 + 2 * REST_SPEED * t  # 8 counts over the record, all inside 0.05 deg of the target
    q, qd = _encoded(t, np.column_stack([dither, creep, np.zeros_like(t)]), count)
    assert np.abs(qd[:, 0]).max() == pytest.approx(count / 1e-3)  # one count a sample: 0.1 rad/s
    counts = np.array([count, count, count])
    assert at_rest(t, q[:, [0, 2, 2]], qd[:, [0, 2, 2]], np.zeros(3), counts).all()
    exact_rule = at_rest(t, q[:, [0, 2, 2]], qd[:, [0, 2, 2]], np.zeros(3))
    assert math.isnan(first_time_for_good(t, exact_rule))  # |q'| <= 0.01 rad/s: never at rest for good
    assert not at_rest(t, q, qd, np.zeros(3), counts)[100:].any()
    m = move_metrics(t, q[:, [0, 2, 2]], qd[:, [0, 2, 2]], np.zeros((400, 3)), np.zeros(3), 100.0,
                     np.array([1.0, 1.0, 1.0]), counts=counts)
    assert m.time_to_rest == 0.0


def test_the_masters_rest_test_sample_by_sample_is_the_metrics_rest_rule():
    """``rest_test`` (the master's early stop, ``run.rest_hold``) judges each sample as ``at_rest`` judges it in the
    whole record, with encoders (by the angle over the rest window) and without (by the velocities)."""
    from orchestrator.metrics import REST_SPEED, at_rest, rest_test, rest_window

    assert rest_window(1e-4, 1e-3) == 10 and rest_window(1e-4, 0.02) == 1
    count, t = 1e-4, np.arange(600) * 1e-3
    rng = np.random.default_rng(3)
    true = np.column_stack([np.where(np.arange(600) % 3 == 0, 0.6, -0.4) * count,  # a dither: at rest
                            -4e-4 + 2 * REST_SPEED * t,  # a creep: never at rest
                            3e-4 * np.exp(-t / 0.05) + rng.uniform(-0.2, 0.2, 600) * count])  # settling, noisy
    q, qd = _encoded(t, true, count)
    target = np.zeros(3)
    for counts in (np.array([count, count, count]), np.array([count, 0.0, count]), None):
        expected = at_rest(t, q, qd, target, counts)
        test = rest_test(target, None if counts is None else tuple(counts), 1e-3)
        got = np.array([test(*q[k], *qd[k]) for k in range(t.size)])
        assert (got == expected).all()
