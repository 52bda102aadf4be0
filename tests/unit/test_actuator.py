"""The actuator fault and the external torque (``puma_plant.actuator``) against a hand calculation.

Joint 1 has no gravity and D does not depend on q1, so Lagrange's equation for q1 is d/dt (D(q) q')_1 = u_1 +
tau_1: the generalised momentum p_1 = (D q')_1 grows by exactly the integral of the torques delivered at joint 1,
whatever joints 2 and 3 do meanwhile (here they fall under gravity).
"""

from __future__ import annotations

import math

import pytest
from puma_plant import actuator, dynamics
from puma_plant.params import load_puma600

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
X0 = (0.3, math.radians(-30), math.radians(150), 0.0, 0.0, 0.0)
H, STEPS = 1e-3, 100  # 0.1 s in 1 ms steps


def momentum_1(x: tuple[float, ...]) -> float:
    d11, d12, d13, *_ = dynamics.mass_matrix(MODEL, x[:3])
    return d11 * x[3] + d12 * x[4] + d13 * x[5]


def run(u1: float, fault: actuator.ActuatorFault = actuator.NO_FAULT,
        pulse: actuator.TorquePulse = actuator.NO_PULSE, step: float = H) -> tuple[float, ...]:
    x = X0
    for k in range(round(0.1 / step)):
        x, _ = actuator.advance(MODEL, x, (u1, 0.0, 0.0), k * step, step, 1e-4, fault, pulse.at(k * step))
    return x


@pytest.mark.parametrize(("fault", "delivered"), [
    (actuator.NO_FAULT, 20.0 * 0.1),
    (actuator.ActuatorFault(1, 0.02, 0.03, 0.0), 20.0 * (0.1 - 0.03)),  # a dropout over 30 ms
    (actuator.ActuatorFault(1, 0.0215, 0.03, 0.25), 20.0 * (0.1 - 0.75 * 0.03)),  # inside steps: split exactly
    (actuator.ActuatorFault(2, 0.02, 0.03, 0.0), 20.0 * 0.1),  # another joint's fault leaves joint 1's impulse
])
def test_joint_1_momentum_grows_by_the_delivered_impulse(fault, delivered) -> None:
    assert momentum_1(run(20.0, fault)) == pytest.approx(delivered, rel=1e-9, abs=1e-9)


def test_an_external_torque_adds_its_impulse_unlimited_by_the_actuator() -> None:
    pulse = actuator.TorquePulse(1, 0.01, 0.02, 500.0)  # beyond u_max[1] = 300 N m: not saturated
    assert momentum_1(run(20.0, pulse=pulse)) == pytest.approx(20.0 * 0.1 + 500.0 * 0.02, rel=1e-9)


def test_without_fault_or_torque_it_is_the_plain_integrator_bit_for_bit() -> None:
    x, u = X0, (40.0, 10.0, -5.0)
    for k in range(50):
        got, applied = actuator.advance(MODEL, x, u, k * H, H, 1e-3)
        assert got == dynamics.integrate(MODEL, x, u, H, 1e-3) and applied == u
        x = got


def test_the_fault_scales_only_its_joint_and_only_inside_its_window() -> None:
    f = actuator.ActuatorFault(3, 0.02, 0.02, 0.5)
    u = (10.0, 20.0, 30.0)
    assert f.delivered(u, 0.0199) == u and f.delivered(u, 0.04) == u
    assert f.delivered(u, 0.02) == (10.0, 20.0, 15.0) and f.delivered(u, 0.0399) == (10.0, 20.0, 15.0)
    assert actuator.pieces(f, 0.015, 0.01) == [(0.015, pytest.approx(0.005)), (0.02, pytest.approx(0.005))]


@pytest.mark.parametrize(("kwargs", "match"), [({"joint": 4}, "fault.joint"), ({"joint": 1, "scale": 1.5}, "scale"),
                                                ({"joint": 1, "start": -1.0}, "fault.start"),
                                                ({"joint": 1, "duration": math.nan}, "fault.duration")])
def test_a_fault_that_is_not_one_is_refused(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        actuator.ActuatorFault(**kwargs)
