"""The plant FMU's drives through fmpy (friction, motor inertia, actuator lag, encoders), against the pure math of
``puma_plant.drive`` and the joint-1 hand calculation of ``tests/unit/test_drive.py``."""

from __future__ import annotations

import math

import pytest
from puma_plant import drive, dynamics
from puma_plant.params import VELOCITY_OUTPUTS, Drive, load_drive_preset, load_puma600

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
Q = (0.3, math.radians(-30), math.radians(150))
STATE = ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"]
H = 1e-3


def indexed(base: str, values) -> dict[str, float]:
    return {f"{base}[{j + 1}]": float(v) for j, v in enumerate(values)}


def params(d: Drive) -> dict[str, float | int]:
    return {**indexed("q0", Q), **indexed("friction.viscous", d.viscous), **indexed("friction.coulomb", d.coulomb),
            **indexed("armature", d.armature), **indexed("actuator.time_constant", d.time_constant),
            **indexed("encoder.resolution", d.resolution),
            "velocity_output": VELOCITY_OUTPUTS.index(d.velocity_output)}


def test_sticking_and_breakaway_on_joint_1_through_the_fmu(make_plant) -> None:
    g = dynamics.gravity(MODEL, Q)
    d = Drive(coulomb=(26.0, 1e5, 1e5), armature=(0.78, 0.0, 0.0))
    inertia = dynamics.mass_matrix(MODEL, Q)[0] + 0.78
    for u1, moves in ((0.9 * 26.0, False), (1.5 * 26.0, True)):
        plant = make_plant()
        plant.initialize(params(d))
        for k in range(100):
            plant.set({"u[1]": u1, "u[2]": g[1], "u[3]": g[2]})
            plant.fmu.doStep(k * H, H)
        q1, qd1 = plant.get(["q[1]", "qd[1]"])
        if moves:
            a = (u1 - 26.0) / inertia
            assert qd1 == pytest.approx(a * 0.1, rel=1e-12) and q1 == pytest.approx(Q[0] + 0.5 * a * 0.01, rel=1e-12)
        else:
            assert (q1, qd1) == (Q[0], 0.0)


def test_the_lag_s_step_response_through_the_fmu(make_plant) -> None:
    plant = make_plant()
    plant.initialize(params(Drive(time_constant=(0.02, 0.0, 0.01))))
    for k in range(1, 41):
        plant.set({"u[1]": 100.0, "u[2]": 0.0, "u[3]": -50.0})
        plant.fmu.doStep((k - 1) * H, H)
        got = plant.get(["u_applied[1]", "u_applied[3]"])
        assert got == pytest.approx([100.0 * (1 - math.exp(-k * H / 0.02)), -50.0 * (1 - math.exp(-k * H / 0.01))],
                                    rel=1e-12)


@pytest.mark.parametrize("preset", ["puma560_like"])
def test_the_fmu_reports_what_the_drive_math_reports_bit_for_bit(make_plant, preset) -> None:
    """Encoders (whole counts), the differenced velocity, friction, armature and lag: the FMU's outputs equal the
    pure functions' (``actuator.advance``, ``drive.measured``) step by step."""
    from puma_plant import actuator

    d = load_drive_preset(preset)
    plant = make_plant()
    plant.initialize(params(d))
    x, u_a = (*Q, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    y = drive.measured(d, x, None, H, ARM.q_min, ARM.q_max)
    before = tuple(plant.get(STATE))
    assert before == y
    for k in range(150):
        u = (80.0 * math.sin(k / 9), 150.0 * math.cos(k / 13) - 60.0, 40.0 * math.sin(k / 5))
        plant.set(dict(zip(["u[1]", "u[2]", "u[3]"], u, strict=True)))
        plant.fmu.doStep(k * H, H)
        x, u_a = actuator.advance(MODEL, x, u, k * H, H, H, drive=d, u_a=u_a)
        x, _ = dynamics.clamp_to_range(x, ARM.q_min, ARM.q_max)
        y = drive.measured(d, x, y, H, ARM.q_min, ARM.q_max)
        got = tuple(plant.get(STATE))
        assert got == y, k
        for j in range(3):
            assert got[j] == round(got[j] / d.resolution[j]) * d.resolution[j]  # whole counts
            assert got[3 + j] == (got[j] - before[j]) / H  # the backward difference of the readings
        before = got
        assert plant.get(["u_applied[1]", "u_applied[2]", "u_applied[3]"]) == list(u_a)


def test_a_negative_friction_is_refused_naming_it(make_plant) -> None:
    plant = make_plant()
    assert plant.try_set_any({"friction.coulomb[2]": -1.0}) >= 3
    assert any("friction.coulomb[2]" in m for m in plant.logged(3))
