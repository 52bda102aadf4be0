"""Hostile and careless inputs to the FMU classes (used in this process, as the FMU's own code): bounded work per
call, parameters re-applied after initialization, refusals that name the variable."""

from __future__ import annotations

import math

import pytest
from nmtf_controller.fmu import MIN_SAMPLE_PERIOD, NmtfController
from puma_plant.fmu import MAX_SUBSTEPS, MIN_STEP, PumaPlant


def _refs(slave) -> dict[str, int]:
    return {v.name: vr for vr, v in slave.vars.items()}


def _started(cls, params: dict[str, float] | None = None):
    slave = cls(instance_name="hostile")
    logged: list[str] = []
    slave.log = lambda msg, status=None, **_: logged.append(msg)  # type: ignore[method-assign]
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    refs = _refs(slave)
    for name, value in (params or {}).items():
        slave.set_real([refs[name]], [value])
    slave.exit_initialization_mode()
    return slave, logged


def test_a_plant_step_that_would_take_too_many_substeps_is_refused_with_the_numbers() -> None:
    plant, logged = _started(PumaPlant, {"integrator.max_step": MIN_STEP})
    before = plant._x
    assert plant.do_step(0.0, 1.0) is False  # 1e6 substeps
    assert plant._x == before and f"1000000 RK4 substeps of integrator.max_step = {MIN_STEP!r} s" in logged[-1]
    assert f"more than {MAX_SUBSTEPS}" in logged[-1]
    assert plant.do_step(0.0, MAX_SUBSTEPS * MIN_STEP) is True  # the limit itself is accepted


def test_a_controller_step_that_would_take_too_many_samples_is_refused() -> None:
    ctrl, logged = _started(NmtfController, {"sample_period": MIN_SAMPLE_PERIOD})
    assert ctrl.do_step(0.0, 2.0) is False  # 200 000 samples
    assert "200000 samples of sample_period = 1e-05 s" in logged[-1] and ctrl._state.k == 0


@pytest.mark.parametrize(("cls", "name", "low"), [(PumaPlant, "integrator.max_step", MIN_STEP),
                                                  (NmtfController, "sample_period", MIN_SAMPLE_PERIOD)])
def test_the_declared_minimum_of_a_work_parameter_is_accepted_and_just_below_refused(cls, name, low) -> None:
    slave = cls(instance_name="hostile")
    refs = _refs(slave)
    slave.set_real([refs[name]], [low])
    assert name not in slave._pending
    slave.set_real([refs[name]], [low * (1 - 1e-9)])
    assert name in slave._pending and name in slave._pending[name]


def test_a_fixed_parameter_set_again_to_its_value_after_initialization_is_accepted() -> None:
    plant, logged = _started(PumaPlant, {"payload.mass": 1.0})
    refs = _refs(plant)
    plant.set_real([refs["payload.mass"], refs["q0[2]"]], [1.0, plant._q0[1]])  # a host re-applying its set
    assert not plant._pending and plant.do_step(0.0, 1e-3) is True
    plant.set_real([refs["payload.mass"]], [2.0])  # a change is still refused, naming the variable
    assert "payload.mass = 2.0 refused: a fixed parameter cannot be changed after initialization" in logged[-1]
    assert plant.do_step(1e-3, 1e-3) is False and math.isfinite(plant._x[0])


@pytest.mark.parametrize(("cls", "name", "value"), [(PumaPlant, "qd0[1]", 1e308), (NmtfController, "lambda", 5e-324),
                                                   (NmtfController, "lambda", 1e300)])
def test_a_value_that_used_to_fail_without_a_name_is_refused_naming_its_variable(cls, name, value) -> None:
    """qd0 = 1e308 gave 'math domain error' at the first step, lambda = 5e-324 a ZeroDivisionError."""
    slave = cls(instance_name="hostile")
    slave.set_real([_refs(slave)[name]], [value])
    assert name in slave._pending and f"{name} = {value!r} refused" in slave._pending[name]


def test_enter_initialization_after_initialization_is_refused_and_the_state_kept() -> None:
    plant, logged = _started(PumaPlant)
    assert plant.do_step(0.0, 1e-3)
    moved = plant._x
    plant.enter_initialization_mode()  # out of order: it used to restart the plant silently
    assert plant._x == moved and "enterInitializationMode after initialization is out of order" in logged[-1]
    assert plant.do_step(1e-3, 1e-3) is False


@pytest.mark.parametrize("cls", [PumaPlant, NmtfController])
@pytest.mark.parametrize(("times", "refused", "why"), [
    ((0.0, 0.001, 0.0), 2, "goes back in time"),  # the third step goes back to t = 0
    ((0.0, 0.001, -5.0), 2, "goes back in time"),
    ((0.0, math.nan), 1, "must be finite"),
    ((0.0, math.inf), 1, "must be finite"),
    ((0.0, 0.001, 0.002 - 1e-15), None, ""),  # rounding of the host's own sum: the same point
])
def test_a_step_whose_time_goes_back_or_is_not_finite_is_refused_and_the_state_kept(cls, times, refused,
                                                                                     why) -> None:
    slave, logged = _started(cls)
    for i, t in enumerate(times):
        before = slave._get_fmu_state() if i == refused else None
        ok = slave.do_step(t, 1e-3)
        if i == refused:
            assert ok is False and why in logged[-1] and repr(t) in logged[-1]
            assert slave._get_fmu_state() == before  # state unchanged
        else:
            assert ok is True


@pytest.mark.parametrize(("cls", "name", "value", "why"), [
    (PumaPlant, "_x", "abcdef", "_x is a str, where this FMU holds a tuple"),
    (PumaPlant, "_x", ("a", "b", "c", "d", "e", "f"), "_x holds non-numbers"),
    (PumaPlant, "_max_step", -1.0, "integrator.max_step = -1.0 in it must be >= "),
    (NmtfController, "_lam", "100", "_lam is a str, where this FMU holds a float"),
    (NmtfController, "_sample_period", 0.0, "sample_period = 0.0 in it must be >= "),
])
def test_a_state_of_the_right_names_but_wrong_types_or_values_is_refused_and_the_state_kept(cls, name, value, why,
                                                                                           monkeypatch) -> None:
    """Issue 32 W6: such a state returned OK, and a TypeError then leaked into the host as a SystemError."""
    from nmtf_fmi.state import dump_state, load_state

    logged: list[str] = []
    monkeypatch.setattr(cls, "log", lambda _self, msg, status=None, **_: logged.append(msg))  # not on the instance:
    slave = cls(instance_name="hostile")  # an attribute of its own would be refused from the state
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.do_step(0.0, 1e-3)
    good = slave._get_fmu_state()
    assert good != b"", logged
    values = load_state(good, cls.__qualname__, slave._state_names(), slave.state_classes)
    slave._set_fmu_state(dump_state(cls.__qualname__, {**values, name: value}))
    assert "setFMUstate refused, state unchanged" in logged[-1] and why in logged[-1], logged[-1]
    after = load_state(slave._get_fmu_state(), cls.__qualname__, slave._state_names(), slave.state_classes)
    pending = after.pop("_pending")
    assert list(pending) == ["FMU state"]  # the refusal is pending: doStep refuses until a good state or a reset
    assert after == {k: v for k, v in values.items() if k != "_pending"}
