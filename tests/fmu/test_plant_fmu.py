"""The built PumaPlant.fmu, driven through fmpy (and once through libcosimpy), against puma_plant.dynamics."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard as DISCARD
from fmpy.fmi2 import fmi2Error as ERROR
from fmpy.fmi2 import fmi2Warning as WARNING
from fmpy.validation import validate_fmu
from puma_plant.dynamics import (
    ArmModel,
    clamp_to_range,
    forward_dynamics,
    integrate,
    kinetic_energy,
    potential_energy,
)
from puma_plant.params import load_puma600

from orchestrator.cli import main
from orchestrator.export.build import build_fmus

P = load_puma600()
Q0_DEFAULT = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
Q, QD, U = ["q[1]", "q[2]", "q[3]"], ["qd[1]", "qd[2]", "qd[3]"], ["u[1]", "u[2]", "u[3]"]
STATE = Q + QD
Step = tuple[tuple[float, float, float], float]  # (torque, communication step size)
FmuHarness = Any  # tests/fmu/conftest.py: FmuHarness
MakePlant = Callable[..., FmuHarness]


def torques(n: int, h: float = 1e-3) -> list[Step]:
    """A varied torque sequence well inside the actuator limits."""
    return [((80.0 * math.sin(k / 7), 150.0 * math.cos(k / 11) - 60.0, 40.0 * math.sin(k / 5)), h) for k in range(n)]


def reference(x0: Sequence[float], steps: Sequence[Step], payload: float = 0.0, max_step: float = 1e-3,
              u_max: Sequence[float] = P.u_max) -> list[tuple[float, ...]]:
    """The same run in-process: saturate, dynamics.integrate, dynamics.clamp_to_range."""
    m = ArmModel.from_params(P.with_payload(payload))
    x, out = tuple(x0), []
    for u, h in steps:
        held = tuple(min(max(v, -lim), lim) for v, lim in zip(u, u_max, strict=True))
        x, _ = clamp_to_range(integrate(m, x, held, h, max_step), P.q_min, P.q_max)
        out.append(x)
    return out


def run(plant: FmuHarness, steps: Sequence[Step], t0: float = 0.0) -> list[tuple[float, ...]]:
    """setReal(u), doStep, getReal(q, qd) per step; returns the states."""
    t, out = t0, []
    for u, h in steps:
        plant.set(dict(zip(U, u, strict=True)))
        plant.fmu.doStep(t, h)
        t += h
        out.append(tuple(plant.get(STATE)))
    return out


def started(make_plant: MakePlant, params: dict[str, float] | None = None) -> FmuHarness:
    plant = make_plant()
    plant.initialize(params)
    return plant


# ---- model description -------------------------------------------------------------------------------------------

def test_validate_fmu_finds_no_problems(plant_fmu: Path) -> None:
    assert validate_fmu(str(plant_fmu)) == []


EXPECTED = {  # name: (causality, variability, initial, unit)
    **{f"u[{j}]": ("input", "continuous", "exact", "N.m") for j in (1, 2, 3)},
    **{f"q[{j}]": ("output", "continuous", "calculated", "rad") for j in (1, 2, 3)},
    **{f"qd[{j}]": ("output", "continuous", "calculated", "rad/s") for j in (1, 2, 3)},
    **{f"qdd[{j}]": ("output", "continuous", "calculated", "rad/s2") for j in (1, 2, 3)},
    **{f"u_applied[{j}]": ("output", "continuous", "calculated", "N.m") for j in (1, 2, 3)},
    "energy.kinetic": ("output", "continuous", "calculated", "J"),
    "energy.potential": ("output", "continuous", "calculated", "J"),
    **{f"q0[{j}]": ("parameter", "fixed", "exact", "rad") for j in (1, 2, 3)},
    **{f"qd0[{j}]": ("parameter", "fixed", "exact", "rad/s") for j in (1, 2, 3)},
    "payload.mass": ("parameter", "fixed", "exact", "kg"),
    "payload.offset": ("parameter", "fixed", "exact", "m"),
    **{f"u_max[{j}]": ("parameter", "fixed", "exact", "N.m") for j in (1, 2, 3)},
    "integrator.max_step": ("parameter", "fixed", "exact", "s"),
    **{f"tau_ext[{j}]": ("input", "continuous", "exact", "N.m") for j in (1, 2, 3)},
    "fault.joint": ("parameter", "fixed", "exact", None),
    "fault.start": ("parameter", "fixed", "exact", "s"),
    "fault.duration": ("parameter", "fixed", "exact", "s"),
    "fault.scale": ("parameter", "fixed", "exact", "1"),
    **{f"friction.viscous[{j}]": ("parameter", "fixed", "exact", "N.m.s/rad") for j in (1, 2, 3)},
    **{f"friction.coulomb[{j}]": ("parameter", "fixed", "exact", "N.m") for j in (1, 2, 3)},
    **{f"armature[{j}]": ("parameter", "fixed", "exact", "kg.m2") for j in (1, 2, 3)},
    **{f"actuator.time_constant[{j}]": ("parameter", "fixed", "exact", "s") for j in (1, 2, 3)},
    **{f"encoder.resolution[{j}]": ("parameter", "fixed", "exact", "rad") for j in (1, 2, 3)},
    "velocity_output": ("parameter", "fixed", "exact", None),
}


def test_model_variables_are_the_declared_interface(plant_md) -> None:
    got = {v.name: (v.causality, v.variability, v.initial, v.unit) for v in plant_md.modelVariables}
    assert got == EXPECTED


def test_every_real_has_a_defined_unit_and_a_description(plant_md) -> None:
    units = {u.name for u in plant_md.unitDefinitions}
    for v in plant_md.modelVariables:
        assert v.description, v.name
        if v.name in ("fault.joint", "velocity_output"):
            assert v.type == "Integer"
            continue
        assert v.type == "Real"
        assert v.unit in units, v.name


def test_parameter_start_values_come_from_the_data_file(plant_md) -> None:
    start = {v.name: float(v.start) for v in plant_md.modelVariables if v.start is not None}
    assert [start[f"u_max[{j}]"] for j in (1, 2, 3)] == list(P.u_max)
    assert [start[f"q0[{j}]"] for j in (1, 2, 3)] == list(Q0_DEFAULT)
    assert start["payload.mass"] == P.payload.mass and start["payload.offset"] == P.payload.offset
    assert start["integrator.max_step"] == 1e-3


def test_outputs_have_no_direct_feedthrough(plant_md) -> None:
    outputs = {v.name for v in plant_md.modelVariables if v.causality == "output"}
    assert {u.variable.name for u in plant_md.outputs} == outputs
    assert all(u.dependencies == [] for u in plant_md.outputs)


def test_initial_unknowns_depend_on_the_start_values(plant_md) -> None:
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in plant_md.initialUnknowns}
    assert set(deps) == {v.name for v in plant_md.modelVariables if v.causality == "output"}
    assert deps["q[2]"] == ["encoder.resolution[2]", "q0[2]"] and deps["qd[3]"] == ["qd0[3]", "velocity_output"]
    assert deps["u_applied[1]"] == ["u[1]", "u_max[1]"]


# ---- stepping ----------------------------------------------------------------------------------------------------

def test_outputs_right_after_initialization_are_the_start_values(make_plant: MakePlant) -> None:
    assert started(make_plant).get(STATE) == [*Q0_DEFAULT, 0.0, 0.0, 0.0]
    q0, qd0 = (0.1, -1.2, 2.0), (0.3, -0.2, 0.5)
    params = {**dict(zip(["q0[1]", "q0[2]", "q0[3]"], q0, strict=True)),
              **dict(zip(["qd0[1]", "qd0[2]", "qd0[3]"], qd0, strict=True))}
    assert started(make_plant, params).get(STATE) == [*q0, *qd0]


def test_steps_match_dynamics_bit_for_bit(make_plant: MakePlant) -> None:
    steps = torques(60)
    assert run(started(make_plant), steps) == reference((*Q0_DEFAULT, 0, 0, 0), steps)


def test_variable_communication_step_sizes(make_plant: MakePlant) -> None:
    steps = [(u, h) for (u, _), h in zip(torques(6), (1e-3, 2.5e-3, 4e-4, 5e-3, 1e-4, 3.3e-3), strict=True)]
    assert run(started(make_plant), steps) == reference((*Q0_DEFAULT, 0, 0, 0), steps)


def test_payload_and_integrator_parameters_take_effect(make_plant: MakePlant) -> None:
    steps = torques(20, h=2e-3)
    plant = started(make_plant, {"payload.mass": P.full_load_mass, "integrator.max_step": 2.5e-4})
    expected = reference((*Q0_DEFAULT, 0, 0, 0), steps, payload=P.full_load_mass, max_step=2.5e-4)
    assert run(plant, steps) == expected
    assert expected != reference((*Q0_DEFAULT, 0, 0, 0), steps)


def test_extra_outputs_agree_with_dynamics(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    (u, h), = torques(1)
    x = run(plant, [(u, h)])[0]
    m = ArmModel.from_params(P)
    names = ["energy.kinetic", "energy.potential", "qdd[1]", "qdd[2]", "qdd[3]", "u_applied[1]"]
    assert plant.get(names) == [kinetic_energy(m, x[:3], x[3:]), potential_energy(m, x[:3]),
                                *forward_dynamics(m, x[:3], x[3:], u), u[0]]


# ---- FMU state, reset, instances ---------------------------------------------------------------------------------

def test_fmu_state_and_serialized_state_replay_bit_identically(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    run(plant, torques(30))
    state = plant.fmu.getFMUstate()
    blob = plant.fmu.serializeFMUstate(state)
    later = torques(70)[30:]
    first = run(plant, later, t0=0.03)
    plant.fmu.setFMUstate(state)
    assert run(plant, later, t0=0.03) == first
    plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(blob))
    assert run(plant, later, t0=0.03) == first
    other = started(make_plant)  # a second instance continues from the serialized state
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    assert run(other, later, t0=0.03) == first
    plant.fmu.freeFMUstate(state)


def test_fmu_state_includes_the_logged_once_flags(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    before = plant.fmu.getFMUstate()
    hard = [((500.0, -600.0, 250.0), 1e-3)] * 3
    run(plant, hard)
    assert len(plant.logged(WARNING)) == 3
    after = plant.fmu.getFMUstate()
    plant.fmu.setFMUstate(before)
    run(plant, hard)
    assert len(plant.logged(WARNING)) == 6  # not yet logged in `before`: logged again
    plant.fmu.setFMUstate(after)
    run(plant, hard, t0=3e-3)  # from the restored state's time
    assert len(plant.logged(WARNING)) == 6  # already logged in `after`


@pytest.mark.parametrize("checkpoint", [0, 20])
def test_restored_state_replays_trajectory_and_log_messages(make_plant: MakePlant, checkpoint: int) -> None:
    # u[3] saturates and joint 3 reaches its upper stop within 20 steps: from a state taken before (0) or
    # during (20) the contact, a replay after some other motion must log exactly what the original logged
    plant = started(make_plant, {"q0[3]": math.radians(224.0)})
    push, pull = [((0.0, 0.0, 250.0), 1e-3)] * 40, [((0.0, 0.0, -200.0), 1e-3)] * 30
    run(plant, push[:checkpoint])
    state = plant.fmu.serializeFMUstate(plant.fmu.getFMUstate())
    plant.messages.clear()
    t_c = checkpoint * 1e-3
    first, first_log = run(plant, push[checkpoint:], t0=t_c), list(plant.messages)
    run(plant, pull, t0=0.04)  # leave the stop: the live flags now differ from the saved ones
    plant.messages.clear()
    plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(state))
    assert run(plant, push[checkpoint:], t0=t_c) == first
    assert plant.messages == first_log
    assert len(first_log) == (2 if checkpoint == 0 else 0)


def test_reset_gives_a_bit_identical_rerun(make_plant: MakePlant) -> None:
    params = {"payload.mass": 1.0, "q0[2]": -0.9}
    plant = started(make_plant, params)
    steps = [*torques(40), ((400.0, 0.0, 0.0), 1e-3)]
    first, first_log = run(plant, steps), list(plant.messages)
    plant.fmu.reset()
    plant.messages.clear()
    plant.initialize(params)
    assert run(plant, steps) == first
    assert plant.messages == first_log


def test_two_instances_do_not_share_state(make_plant: MakePlant) -> None:
    a, b = started(make_plant), started(make_plant, {"q0[1]": -1.0, "payload.mass": 2.0})
    steps_a, steps_b = torques(25), [((0.0, 50.0, -20.0), 1e-3)] * 25
    got_a, got_b = [], []
    for sa, sb in zip(steps_a, steps_b, strict=True):  # interleaved
        got_a += run(a, [sa], t0=len(got_a) * 1e-3)
        got_b += run(b, [sb], t0=len(got_b) * 1e-3)
    assert got_a == reference((*Q0_DEFAULT, 0, 0, 0), steps_a)
    assert got_b == reference((-1.0, *Q0_DEFAULT[1:], 0, 0, 0), steps_b, payload=2.0)


# ---- refused input -----------------------------------------------------------------------------------------------

def assert_refused(plant: FmuHarness, call: Callable[[], object], status: int, *words: str) -> None:
    """``call`` fails with ``status`` and logs an error message containing ``words``."""
    plant.messages.clear()
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == status
    errors = plant.logged(ERROR)
    assert errors and all(w in errors[0] for w in words), plant.messages


@pytest.mark.parametrize("j", [1, 2, 3])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_is_refused_and_the_state_kept(make_plant: MakePlant, j: int, bad: float) -> None:
    plant = started(make_plant)
    steps = torques(3)
    run(plant, steps[:2])
    before = plant.get(STATE)
    plant.set({f"u[{j}]": bad})
    assert_refused(plant, lambda: plant.fmu.doStep(0.002, 1e-3), ERROR, f"u[{j}]")
    assert plant.get(STATE) == before
    assert run(plant, steps[2:], t0=0.002) == reference((*Q0_DEFAULT, 0, 0, 0), steps)[2:]


def test_a_step_too_long_for_one_call_is_discarded_and_a_shorter_one_accepted(make_plant: MakePlant) -> None:
    """fmi2Discard (not Error): a master may retry with a shorter step, and the FMU runs on as if nothing was
    asked."""
    plant = started(make_plant)
    steps = torques(2)
    run(plant, steps[:1])
    before = plant.get(STATE)
    plant.messages.clear()
    assert plant.status_of(lambda: plant.fmu.doStep(1e-3, 1e6)) == DISCARD
    assert not plant.logged(ERROR) and "more than" in plant.logged(DISCARD)[0], plant.messages
    assert plant.get(STATE) == before
    assert run(plant, steps[1:], t0=1e-3) == reference((*Q0_DEFAULT, 0, 0, 0), steps)[1:]


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_communication_step_is_refused_and_the_state_kept(make_plant: MakePlant, h: float) -> None:
    plant = started(make_plant)
    steps = torques(2)
    run(plant, steps[:1])
    before = plant.get(STATE)
    assert_refused(plant, lambda: plant.fmu.doStep(1e-3, h), ERROR, "communication step size")
    assert plant.get(STATE) == before
    assert run(plant, steps[1:], t0=1e-3) == reference((*Q0_DEFAULT, 0, 0, 0), steps)[1:]


BAD_PARAMETERS = [
    ("payload.mass", -1.0), ("payload.mass", math.nan), ("payload.offset", math.inf),
    ("q0[1]", math.radians(170.0)), ("q0[2]", math.radians(50.0)), ("q0[3]", math.radians(-46.0)),
    ("q0[2]", math.nan), ("qd0[1]", math.inf), ("u_max[2]", 0.0), ("u_max[3]", -5.0),
    ("integrator.max_step", 0.0), ("integrator.max_step", math.nan),
]


def set_in_initialization_mode(plant: FmuHarness, values: dict[str, float]) -> int:
    """setupExperiment, enterInitializationMode, one setReal of ``values``: its status."""
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    return plant.status_of(lambda: plant.set(values))


# A refused parameter is refused by its setReal (fmi2Error, the native loader's status for a call that logged an
# error), logged at once, keeps its value, and exitInitializationMode and every doStep return fmi2Error until it
# is set to an acceptable value or the FMU is reset.

@pytest.mark.parametrize(("name", "bad"), BAD_PARAMETERS)
def test_bad_parameter_is_logged_kept_and_stops_the_run(make_plant: MakePlant, name: str, bad: float) -> None:
    plant = make_plant()
    old = plant.get([name])
    assert set_in_initialization_mode(plant, {name: bad}) == ERROR
    errors = plant.logged(ERROR)
    assert len(errors) == 1 and name in errors[0] and "refused" in errors[0]
    assert plant.get([name]) == old
    assert_refused(plant, plant.fmu.exitInitializationMode, ERROR, "initialization refused", name)
    assert_refused(plant, lambda: plant.fmu.doStep(0.0, 1e-3), ERROR, name)
    plant.fmu.reset()  # and the instance is usable again
    steps = torques(3)
    plant.initialize()
    assert run(plant, steps) == reference((*Q0_DEFAULT, 0, 0, 0), steps)


@pytest.mark.parametrize(("name", "bad"), BAD_PARAMETERS[:4])
def test_refused_parameter_can_be_corrected_before_initialization(make_plant: MakePlant, name: str,
                                                                  bad: float) -> None:
    plant = make_plant()
    good = plant.get([name])[0]
    assert set_in_initialization_mode(plant, {name: bad}) == ERROR
    plant.set({name: good})
    plant.fmu.exitInitializationMode()
    steps = torques(3)
    assert run(plant, steps) == reference((*Q0_DEFAULT, 0, 0, 0), steps)


def test_fixed_parameter_cannot_change_after_initialization(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    assert plant.status_of(lambda: plant.set({"payload.mass": 1.0})) == ERROR
    assert "payload.mass" in plant.logged(ERROR)[0] and "after initialization" in plant.logged(ERROR)[0]
    assert plant.get(["payload.mass"]) == [0.0]
    assert_refused(plant, lambda: plant.fmu.doStep(0.0, 1e-3), ERROR, "payload.mass")
    assert plant.get(STATE) == [*Q0_DEFAULT, 0.0, 0.0, 0.0]


def test_outputs_cannot_be_set(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    assert plant.status_of(lambda: plant.set({"q[1]": 0.0})) == ERROR
    assert "q[1]" in plant.logged(ERROR)[0]
    assert plant.get(["q[1]"]) == [Q0_DEFAULT[0]]
    assert_refused(plant, lambda: plant.fmu.doStep(0.0, 1e-3), ERROR, "q[1]")


def test_unreadable_fmu_state_is_refused_and_the_state_kept(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    run(plant, torques(5))
    before = plant.get(STATE)
    good = plant.fmu.serializeFMUstate(plant.fmu.getFMUstate())
    assert_refused(plant, lambda: plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(b"not a state")), ERROR,
                   "setFMUstate refused")
    assert plant.get(STATE) == before
    assert_refused(plant, lambda: plant.fmu.doStep(0.005, 1e-3), ERROR, "setFMUstate")
    plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(good))  # a valid state clears the refusal
    steps = torques(8)
    assert run(plant, steps[5:], t0=0.005) == reference((*Q0_DEFAULT, 0, 0, 0), steps)[5:]


# ---- limits ------------------------------------------------------------------------------------------------------

def test_joint_reaching_its_limit_stops_there_with_one_warning(make_plant: MakePlant) -> None:
    q0 = (0.0, -math.pi / 2, math.radians(224.5))
    plant = started(make_plant, dict(zip(["q0[1]", "q0[2]", "q0[3]"], q0, strict=True)))
    steps = [((0.0, 0.0, 200.0), 1e-3)] * 60
    got = run(plant, steps)
    assert got == reference((*q0, 0, 0, 0), steps)
    assert got[-1][2] == P.q_max[2] and got[-1][5] == 0.0
    warnings = plant.logged(WARNING)
    assert len(warnings) == 1 and "joint 3" in warnings[0] and "q[3]" in warnings[0] and "upper" in warnings[0]


def test_torque_beyond_u_max_is_saturated_and_logged_once_per_joint(make_plant: MakePlant) -> None:
    plant = started(make_plant)
    steps = [((500.0, -600.0, 250.0), 1e-3)] * 10
    assert run(plant, steps) == reference((*Q0_DEFAULT, 0, 0, 0), [((300.0, -400.0, 200.0), 1e-3)] * 10)
    assert plant.get(["u_applied[1]", "u_applied[2]", "u_applied[3]"]) == [300.0, -400.0, 200.0]
    warnings = plant.logged(WARNING)
    assert len(warnings) == 3
    for j in (1, 2, 3):
        assert sum(f"u[{j}]" in w and f"u_max[{j}]" in w for w in warnings) == 1


def test_lower_u_max_parameter_saturates_earlier(make_plant: MakePlant) -> None:
    plant = started(make_plant, {"u_max[2]": 50.0})
    steps = [((0.0, 120.0, 0.0), 1e-3)] * 5
    assert run(plant, steps) == reference((*Q0_DEFAULT, 0, 0, 0), steps, u_max=(300.0, 50.0, 200.0))


# ---- shipped code ------------------------------------------------------------------------------------------------

def test_fmu_refuses_when_the_imported_package_is_not_the_shipped_one(plant_fmu: Path, tmp_path: Path,
                                                                     make_fmu: Callable[..., FmuHarness]) -> None:
    unzipped = Path(extract(str(plant_fmu), unzipdir=str(tmp_path / "fmu")))
    dyn = unzipped / "resources" / "puma_plant" / "dynamics.py"
    dyn.write_text(dyn.read_text() + "\n# a different build\n")  # this process already imported the original
    plant = make_fmu(unzipped, read_model_description(str(unzipped)), "stale", may_fail=True)
    assert not plant.instantiated  # fmi2Instantiate returned NULL, saying why
    assert any("puma_plant" in m and "differs" in m for m in plant.logged(ERROR))


# ---- other hosts -------------------------------------------------------------------------------------------------

def test_simulate_fmu_runs_the_default_experiment(plant_fmu: Path) -> None:
    result = simulate_fmu(str(plant_fmu))
    t = result["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and len(t) == 1001
    assert [result[n][0] for n in Q] == list(Q0_DEFAULT)
    steps = [((0.0, 0.0, 0.0), float(t[k + 1] - t[k])) for k in range(len(t) - 1)]
    final = reference((*Q0_DEFAULT, 0, 0, 0), steps)[-1]
    assert [result[n][-1] for n in STATE] == pytest.approx(final, abs=1e-12)
    assert result["q[2]"].max() == pytest.approx(P.q_max[1], abs=1e-15)  # the arm falls onto the joint-2 stop


def test_libcosim_loads_and_steps_like_fmpy(plant_fmu: Path, make_plant: MakePlant) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    n, u = 200, (20.0, 100.0, -30.0)
    execution = CosimExecution.from_step_size(step_size=1_000_000)  # ns: 1 ms
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(plant_fmu), instance_name="plant"))
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    for name, value in zip(U, u, strict=True):
        assert execution.real_initial_value(index, vr[name], value)
    cosim = []
    for _ in range(n):
        assert execution.step(1)
        cosim.append(observer.last_real_values(index, [vr[name] for name in STATE]))

    fmpy_run = run(started(make_plant), [(u, 1e-3)] * n)
    assert len(cosim) == n and cosim[0] != cosim[-1]
    for got, expected in zip(cosim, fmpy_run, strict=True):
        assert got == pytest.approx(expected, abs=1e-12)


# ---- the command line --------------------------------------------------------------------------------------------

def test_cli_builds_a_valid_plant_fmu(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["build-fmus", "--out", str(tmp_path), "--fmu", "plant"]) == 0
    built = Path(capsys.readouterr().out.strip())
    assert built == tmp_path / "PumaPlant.fmu" and validate_fmu(str(built)) == []


@pytest.mark.parametrize("argv", [["build-fmus"], ["build-fmus", "--out", "x", "--fmu", "nope"], ["frobnicate"]])
def test_cli_usage_errors_are_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_cli_build_error_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    assert main(["build-fmus", "--out", str(not_a_dir)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a folder" in err


def test_cli_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("nmtf ")


def test_build_leaves_no_staging_modules_behind(tmp_path: Path) -> None:
    path_before, modules_before = list(sys.path), dict(sys.modules)
    script_before = modules_before.get("puma_plant_fmu")
    build_fmus(tmp_path)
    assert sys.path == path_before and sys.modules.get("puma_plant_fmu") is script_before
    # what the build imported or replaced (not what an earlier test left: the cross-check fixture's in-process
    # replay leaves the FMUs' scripts imported from its deleted folder, and only later FMU tests re-import them)
    files = [getattr(m, "__file__", None) for n, m in list(sys.modules.items()) if modules_before.get(n) is not m]
    assert all(Path(f).exists() for f in files if f), "a module was left imported from the deleted staging folder"
