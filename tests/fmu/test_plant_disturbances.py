"""The plant FMU's actuator fault and external torque through fmpy, against a hand calculation."""

from __future__ import annotations

import math

import pytest
from puma_plant import dynamics
from puma_plant.params import load_puma600

MODEL = dynamics.ArmModel.from_params(load_puma600())


def test_the_plant_fmu_logs_its_fault_and_delivers_only_its_share(make_plant) -> None:
    """Joint 1 has no gravity and D does not depend on q1: its generalised momentum (D q')_1 grows by exactly the
    torque its actuator delivers (a hand calculation, independent of what joints 2 and 3 do)."""
    plant = make_plant()
    plant.initialize({"fault.joint": 1, "fault.start": 0.02, "fault.duration": 0.03, "fault.scale": 0.25,
                      "q0[1]": 0.3})
    t = 0.0
    for k in range(100):
        plant.set({"u[1]": 20.0, "tau_ext[1]": 5.0 if 40 <= k < 60 else 0.0})
        plant.fmu.doStep(t, 1e-3)
        t += 1e-3
        if k == 30:
            assert plant.get(["u_applied[1]"]) == [pytest.approx(5.0)]  # 0.25 of 20 N m while the fault lasts
    x = plant.get(["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"])
    d11, d12, d13, *_ = dynamics.mass_matrix(MODEL, x[:3])
    assert d11 * x[3] + d12 * x[4] + d13 * x[5] == pytest.approx(20.0 * (0.1 - 0.75 * 0.03) + 5.0 * 0.02, rel=1e-6)
    warnings = plant.logged(1)
    assert any("declared" in m and "joint 1" in m for m in warnings)
    assert any("active from t = 0.02" in m for m in warnings) and any("ended at t = 0.05" in m for m in warnings)


def test_a_non_finite_external_torque_is_refused_naming_it(make_plant) -> None:
    plant = make_plant()
    plant.initialize()
    plant.set({"tau_ext[2]": math.nan})
    assert plant.status_of(lambda: plant.fmu.doStep(0.0, 1e-3)) >= 2
    assert any("tau_ext[2]" in m for m in plant.logged(3) + plant.logged(2))
