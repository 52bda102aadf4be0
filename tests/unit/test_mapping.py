"""One mapping: every scenario key reaches the FMUs (as their classes build themselves from parameters) and the
in-process loop identically.

The FMU classes are used in this process, without an FMU around them: they get ``mapping``'s parameters through
their own setters, and after exitInitializationMode the controller's configuration must equal
``mapping.controller_config`` (and NMTF+'s ``mapping.plus_config``), the plant's arm ``mapping.plant_arm``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from nmtf_controller import pi_design
from nmtf_controller.fmu import NmtfController
from nmtf_controller.pi import PIGains
from puma_plant.dynamics import ArmModel
from puma_plant.fmu import PumaPlant

from orchestrator import mapping, scenario
from orchestrator.scenario import ControllerSettings, PlantSettings

BASE = scenario.load("case-ii")
RAD = math.radians

CONTROLLER_CASES = {  # every controller key, moved off its default (and the move's target, and the coupling)
    "defaults": {},
    "lam": {"lam": 250.0},
    "eta": {"eta": 0.8},
    "sample_period": {"sample_period": 2e-3},
    "sync": {"sync": False},
    "sync_every": {"sync_every": 25},
    "variant": {"variant": "paper"},
    "end_game": {"end_game": False},
    "b_p": {"b_p": (0.01, 0.015, 0.03)},
    "b_v": {"b_v": (0.4, 0.5, 0.6)},
    "model_payload_mass": {"model_payload_mass": 2.25},
    "model_payload_offset": {"model_payload_mass": 1.0, "model_payload_offset": 0.3},
    "law": {"law": "nmtf+"},
    "replan_period": {"law": "nmtf+", "replan_period": 0.03},
    "plan_starts": {"law": "nmtf+", "plan_starts": 2},
    "plan_max_iter": {"law": "nmtf+", "plan_max_iter": 9},
    "estimate_payload": {"law": "nmtf+", "estimate_payload": False},
    "model_preset": {"law": "nmtf+", "model_preset": "puma560_like"},
    "model drive items": {"law": "nmtf+", "model_preset": "puma560_like", "model_viscous": (1.0, 2.0, 3.0),
                          "model_coulomb": (4.0, 5.0, 6.0), "model_armature": (0.1, 0.2, 0.3),
                          "model_time_constant": (1e-3, 2e-3, 0.0)},
    "model_encoder_resolution": {"model_encoder_resolution": (1e-4, 2e-4, 0.0)},
    "model_encoder_resolution under nmtf+": {"law": "nmtf+", "model_encoder_resolution": (1e-4, 1e-4, 1e-4)},
}
assert set(ControllerSettings.__dataclass_fields__) <= {k for c in CONTROLLER_CASES.values() for k in c}
OTHER_CASES = {
    "q_target": lambda s: replace(s, move=replace(s.move, q_target=(RAD(10.0), RAD(-50.0), RAD(200.0)))),
    "jacobi": lambda s: replace(s, run=replace(s.run, coupling="jacobi")),
}
GAINS = PIGains(kp=(900.0, 800.0, 300.0), ki_p=(5e3, 4e3, 1e3), ki_v=(0.0, 1.0, 0.0), kd=(60.0, 50.0, 10.0))
BOX = ((0.011, 0.012, 0.013), (0.21, 0.22, 0.23))


def _set(slave, params: dict) -> None:
    refs = {v.name: vr for vr, v in slave.vars.items()}
    for name, value in params.items():
        var = slave.vars[refs[name]]
        kind = type(var).__name__
        setter = {"Real": slave.set_real, "Integer": slave.set_integer, "Boolean": slave.set_boolean}[kind]
        setter([refs[name]], [value])


def _controller(s: scenario.Scenario, gains=None, box=None) -> NmtfController:
    slave = NmtfController(instance_name="mapping")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    _set(slave, {**mapping.indexed("q", s.move.q0), **mapping.indexed("qd", s.move.qd0),
                 **mapping.controller_parameters(s, gains, box)})
    slave.exit_initialization_mode()
    return slave


def _scenarios():
    for name, settings in CONTROLLER_CASES.items():
        yield name, replace(BASE, controller=replace(BASE.controller, **settings))
    for name, change in OTHER_CASES.items():
        yield name, change(BASE)


@pytest.mark.parametrize(("given", "case"), [(g, c) for g in ("rule", "gains", "gains+box")
                                             for c, _ in _scenarios()])
def test_every_controller_key_builds_the_same_law_in_the_fmu_and_in_process(given: str, case: str) -> None:
    s = dict(_scenarios())[case]
    gains = None if given == "rule" else GAINS
    box = BOX if given == "gains+box" else None
    slave = _controller(s, gains, box)
    cfg = mapping.controller_config(s, gains, box)
    assert slave._cfg == cfg
    assert slave._pcfg == mapping.plus_config(s)
    assert (slave._pcfg is None) == (s.controller.law == "nmtf")
    if given == "rule":  # the FMU ran the gain rule itself: the same design the orchestrator checks
        d = pi_design.design_pi(*mapping.design_inputs(s))
        assert cfg.gains == d.gains and cfg.b_p == d.b_p


PLANT_CASES = {
    "defaults": {},
    "payload_mass": {"payload_mass": 2.25},
    "payload_offset": {"payload_mass": 1.0, "payload_offset": 0.2},
    "max_step": {"max_step": 2e-4},
    "preset": {"preset": "puma560_like"},
    "drive items": {"viscous": (1.0, 2.0, 3.0), "coulomb": (4.0, 5.0, 6.0), "armature": (0.1, 0.2, 0.3),
                    "actuator_time_constant": (0.001, 0.002, 0.0), "encoder_resolution": (1e-4, 2e-4, 0.0),
                    "velocity_output": "difference"},
}
assert set(PlantSettings.__dataclass_fields__) <= {k for c in PLANT_CASES.values() for k in c}


@pytest.mark.parametrize("case", [*PLANT_CASES, "q0", "qd0"])
def test_every_plant_key_builds_the_same_plant(case: str) -> None:
    s = replace(BASE, plant=replace(BASE.plant, **PLANT_CASES.get(case, {})))
    if case == "q0":
        s = replace(s, move=replace(s.move, q0=(RAD(5.0), RAD(-20.0), RAD(100.0))))
    if case == "qd0":
        s = replace(s, move=replace(s.move, qd0=(0.1, -0.2, 0.3)))
    slave = PumaPlant(instance_name="mapping")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    _set(slave, mapping.plant_parameters(s))
    slave.exit_initialization_mode()
    assert slave.arm() == ArmModel.from_params(mapping.plant_arm(s))
    assert slave._x == (*s.move.q0, *s.move.qd0)
    assert slave._max_step == s.plant.max_step
    assert slave.drive() == mapping.plant_drive(s)


@pytest.mark.parametrize("name", ["case-i", "case-ii", "case-iii", "case-ii-full-load"])
def test_every_command_sets_the_same_gains_for_a_scenario(name: str) -> None:
    """run/sweep/paper (``design_for_scenario``), bench (``controller_config``), export-ssp (``loop_parameters``,
    for the jacobi loop it exports) and the FMU's own default (``pi_design``) all give one PI stage."""
    from orchestrator.design import design_for_scenario
    from orchestrator.export import ssp

    s = scenario.load(name)
    run = design_for_scenario(s)
    bench = mapping.controller_config(s)
    assert run.ok and run.verification.ok
    assert (bench.gains, bench.b_p, bench.b_v) == (run.gains, run.b_p, run.b_v)
    jacobi = design_for_scenario(ssp.as_jacobi(s))
    _, exported = ssp.loop_parameters(s)
    assert exported == mapping.controller_parameters(ssp.as_jacobi(s), jacobi.gains, (jacobi.b_p, jacobi.b_v))
    assert _controller(ssp.as_jacobi(s))._cfg == mapping.controller_config(ssp.as_jacobi(s))
    assert mapping.controller_config(ssp.as_jacobi(s)).gains == jacobi.gains


def test_every_shipped_scenario_and_point_passes_the_fmus_declarations() -> None:
    """The check before a run (``parameter_problems``) refuses nothing the FMUs accept: every shipped scenario,
    every point of every shipped study."""
    from orchestrator import scenario
    from orchestrator.mapping import parameter_problems

    for name in scenario.shipped():
        for _, point in scenario.load(name).iter_points():
            assert parameter_problems(point) == [], name
