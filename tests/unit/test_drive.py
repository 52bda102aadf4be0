"""The drives of a real arm (``puma_plant.drive``): friction with sticking, motor inertia, actuator lag and encoders,
against hand calculations.

Joint 1 has no gravity and D does not depend on q1. With joints 2 and 3 held at rest by their own (large) Coulomb
friction, D stays constant and joint 1 is a single inertia I = D11(q2, q3) + J_m1 under u1 - b q1' - F sign(q1'),
whose motion is known in closed form.
"""

from __future__ import annotations

import math

import pytest
from puma_plant import drive, dynamics
from puma_plant.params import IDEAL, Drive, load_drive_preset, load_puma600

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
Q = (0.3, math.radians(-30), math.radians(150))
HELD = 1e5  # N m: Coulomb friction that keeps joints 2 and 3 at rest whatever joint 1 does
H = 1e-3


def joint_1(viscous: float = 0.0, coulomb: float = 0.0, armature: float = 0.0) -> Drive:
    return Drive(viscous=(viscous, 0.0, 0.0), coulomb=(coulomb, HELD, HELD), armature=(armature, 0.0, 0.0))


def inertia_1(d: Drive) -> float:
    return dynamics.mass_matrix(MODEL, Q)[0] + d.armature[0]


def run(d: Drive, u1: float, steps: int, qd1: float = 0.0) -> list[tuple[float, ...]]:
    g = dynamics.gravity(MODEL, Q)
    x, out = (*Q, qd1, 0.0, 0.0), []
    for _ in range(steps):
        x, _ = drive.advance(MODEL, d, x, (0.0, 0.0, 0.0), (u1, g[1], g[2]), (0.0, 0.0, 0.0), H, H)
        out.append(x)
    return out


def test_a_joint_under_less_torque_than_its_coulomb_level_stays_at_rest_exactly() -> None:
    xs = run(joint_1(coulomb=26.0), 0.9 * 26.0, 1000)
    assert all(x[0] == Q[0] and x[3] == 0.0 for x in xs)  # not a drift, not a chatter: exactly at rest
    assert all(x[1:3] == Q[1:3] and x[4:] == (0.0, 0.0) for x in xs)


def test_past_its_coulomb_level_it_breaks_away_with_the_torque_beyond_it() -> None:
    d = joint_1(coulomb=26.0, armature=0.78)
    xs = run(d, 1.5 * 26.0, 200)
    a = 0.5 * 26.0 / inertia_1(d)  # (u - F) / I
    for k in (1, 50, 200):
        t = k * H
        assert xs[k - 1][3] == pytest.approx(a * t, rel=1e-12)
        assert xs[k - 1][0] == pytest.approx(Q[0] + 0.5 * a * t * t, rel=1e-12)


def test_viscous_friction_gives_the_terminal_speed_of_the_torque_beyond_coulomb() -> None:
    d = joint_1(viscous=5.8, coulomb=26.0, armature=0.78)
    u1 = 50.0
    v_inf, tau = (u1 - 26.0) / 5.8, inertia_1(d) / 5.8
    xs = run(d, u1, 2000)
    for k in (100, 500, 2000):
        assert xs[k - 1][3] == pytest.approx(v_inf * (1.0 - math.exp(-k * H / tau)), rel=1e-9)


def test_a_joint_coasting_against_friction_stops_and_sticks_without_chatter() -> None:
    d = joint_1(coulomb=26.0)
    xs = run(d, 0.0, 400, qd1=1.0)
    t_stop = inertia_1(d) * 1.0 / 26.0
    stopped = next(k for k, x in enumerate(xs) if x[3] == 0.0)
    assert abs((stopped + 1) * H - t_stop) <= H  # it stops in the step that contains the analytic stop
    assert all(x[3] == 0.0 and x[0] == xs[stopped][0] for x in xs[stopped:])  # and stays, exactly
    assert xs[stopped][0] - Q[0] == pytest.approx(0.5 * t_stop, abs=2 * H)  # the distance 1/2 v t_stop


def test_the_lag_s_step_response_is_the_exponential() -> None:
    u_a, T = (0.0, 0.0, 0.0), (0.02, 0.005, 0.0)
    for k in range(1, 51):
        u_a, mean = drive.lagged(u_a, (100.0, -50.0, 30.0), T, H)
        assert u_a[0] == pytest.approx(100.0 * (1.0 - math.exp(-k * H / 0.02)), rel=1e-12)
        assert u_a[1] == pytest.approx(-50.0 * (1.0 - math.exp(-k * H / 0.005)), rel=1e-12)
        assert u_a[2] == mean[2] == 30.0  # no lag
    u_a, mean = drive.lagged((0.0, 0.0, 0.0), (100.0, 0.0, 0.0), (0.02, 0.0, 0.0), H)
    assert mean[0] == pytest.approx(100.0 * (1.0 - 0.02 / H * (1.0 - math.exp(-H / 0.02))), rel=1e-12)


def test_encoder_angles_are_whole_multiples_of_the_resolution() -> None:
    r = Drive(resolution=(1e-4, 7.3e-5, 0.0)).resolution
    for q in ((0.123456789, -0.5000049, 2.1), (-2.0, 1e-9, -0.7), (0.00005, 0.0000365, 0.0)):
        got = drive.quantised(q, r)
        for j in range(2):
            k = round(got[j] / r[j])
            assert got[j] == k * r[j] and abs(got[j] - q[j]) <= 0.5 * r[j] * (1 + 1e-12)
        assert got[2] == q[2]
    top = drive.quantised((ARM.q_max[0], 0.0, 0.0), (0.07, 0.0, 0.0), ARM.q_min, ARM.q_max)
    assert top[0] <= ARM.q_max[0] and top[0] == round(top[0] / 0.07) * 0.07  # never past the end stop


def test_the_differenced_velocity_is_the_backward_difference_bit_for_bit() -> None:
    d = Drive(resolution=(1e-4, 1e-4, 1e-4), velocity_output="difference")
    x0 = (0.1, -0.2, 2.0, 0.3, -0.4, 0.5)
    first = drive.measured(d, x0, None, H, ARM.q_min, ARM.q_max)
    assert first[3:] == (0.0, 0.0, 0.0)  # nothing to difference yet
    x1 = dynamics.integrate(MODEL, x0, dynamics.gravity(MODEL, x0[:3]), H, H)
    second = drive.measured(d, x1, first, H, ARM.q_min, ARM.q_max)
    assert second[3:] == tuple((second[j] - first[j]) / H for j in range(3))


def test_the_ideal_drive_runs_nothing() -> None:
    assert IDEAL.ideal and IDEAL.ideal_dynamics
    assert not load_drive_preset("puma560_like").ideal and load_drive_preset("ideal") is IDEAL


def test_the_preset_holds_the_published_link_side_values() -> None:
    d = load_drive_preset("puma560_like")
    assert d.viscous == (5.8, 9.5, 4.0) and d.armature == (0.78, 2.33, 0.58)
    assert d.resolution == pytest.approx(tuple(math.radians(1 / c) for c in (174, 240, 149)))
    assert all(6.0 <= f <= 27.0 for f in d.coulomb) and d.velocity_output == "difference"


@pytest.mark.parametrize(("kwargs", "match"), [({"viscous": (-1.0, 0.0, 0.0)}, "viscous"),
                                                ({"resolution": (math.nan, 0.0, 0.0)}, "resolution"),
                                                ({"velocity_output": "tacho"}, "velocity_output")])
def test_a_drive_that_is_not_one_is_refused(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        Drive(**kwargs)


# ---- the drive smoothed for the benchmark's optimum -------------------------------------------------------------

PRESET = load_drive_preset("puma560_like")


def test_the_smoothed_drive_without_friction_or_armature_is_the_rigid_arm() -> None:
    x, u = (0.2, -0.4, 2.1, 0.5, -1.0, 2.0), (30.0, -80.0, 20.0)
    smooth = drive.smooth_rk4_step(MODEL, IDEAL, x, u, 2e-3)
    assert smooth == pytest.approx(dynamics.rk4_step(MODEL, x, u, 2e-3), rel=1e-12, abs=1e-12)


def test_the_smoothed_drive_is_the_plant_s_while_the_joints_slip() -> None:
    """Away from rest (|q'| >> 0.01 rad/s) the smoothed Coulomb sign is the sign: the stick-slip plant's motion."""
    x, u = (0.2, -0.4, 2.1, 0.5, -1.0, 2.0), (30.0, -80.0, 20.0)
    assert drive.smooth_acceleration(MODEL, PRESET, x, u) == pytest.approx(
        drive.acceleration(MODEL, PRESET, x, u), rel=1e-12)
    near = (0.2, -0.4, 2.1, 0.005, -1.0, 2.0)  # joint 1 below the smoothing speed: its Coulomb torque fades
    a_smooth, a_plant = drive.smooth_acceleration(MODEL, PRESET, near, u), drive.acceleration(MODEL, PRESET, near, u)
    assert a_smooth[0] != pytest.approx(a_plant[0], rel=1e-3)


def test_the_smoothed_drive_re_bound_to_casadi_is_the_float_one() -> None:
    ca = pytest.importorskip("casadi", reason="the 'optimal' extra (CasADi) is not installed")
    from puma_plant.rebound import casadi_dynamics

    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    step = drive.smooth_rk4_step(MODEL, PRESET, tuple(xs[i] for i in range(6)), tuple(us[i] for i in range(3)),
                                 1e-3, ca.tanh, casadi_dynamics().mass_and_bias)
    f = ca.Function("f", [xs, us], [ca.vertcat(*step)])
    x, u = (0.2, -0.4, 2.1, 0.004, -1.0, 2.0), (30.0, -80.0, 20.0)
    assert f(x, u).full().ravel().tolist() == pytest.approx(drive.smooth_rk4_step(MODEL, PRESET, x, u, 1e-3),
                                                           rel=1e-12, abs=1e-12)
