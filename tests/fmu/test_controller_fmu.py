"""The built NmtfController.fmu, driven through fmpy (and once through libcosimpy), against the pure controller math.

The closed loops here run the controller FMU against the in-process plant (``puma_plant.dynamics.integrate``,
saturation and end stops as in ``orchestrator.cosim.inprocess``), so that any difference is the controller FMU's.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard as DISCARD
from fmpy.fmi2 import fmi2Error as ERROR
from fmpy.fmi2 import fmi2OK as OK
from fmpy.fmi2 import fmi2Warning as WARNING
from fmpy.validation import validate_fmu
from nmtf_controller import nmtf, pi, pi_design
from puma_plant.dynamics import ArmModel, clamp_to_range, gravity, integrate
from puma_plant.params import load_puma600

from orchestrator.cosim.inprocess import run_inprocess

P = load_puma600()
MODEL = ArmModel.from_params(P)
H = 1e-3
FmuHarness = Any  # tests/fmu/conftest.py: FmuHarness
Make = Callable[..., FmuHarness]
State = tuple[float, float, float, float, float, float]


def rad(*deg: float) -> tuple[float, float, float]:
    return tuple(math.radians(a) for a in deg)  # type: ignore[return-value]


def names(base: str) -> list[str]:
    return [f"{base}[{j}]" for j in (1, 2, 3)]


Q0_II, QF_II = rad(45.0, -30.0, 150.0), rad(0.0, -60.0, 210.0)  # Table IV case II
Q0_I, QF_I = rad(60.0, -80.0, 80.0), rad(40.0, -90.0, 90.0)  # Table IV case I
X0_II: State = (*Q0_II, 0.0, 0.0, 0.0)
IN = names("q") + names("qd")
U, MODE, LAM, SYNC_OK = names("u"), names("mode"), names("lambda_j"), names("sync_ok")
REAL_OUT = [*U, *LAM, "T_sync"]
INT_OUT = [*MODE, "samples"]
GAINS = names("kp") + names("ki_p") + names("ki_v") + names("kd")
USED_GAINS = names("kp_used") + names("ki_p_used") + names("ki_v_used") + names("kd_used")
Row = tuple  # (u1, u2, u3, lambda_1..3, T_sync, mode1..3, samples, sync_ok1..3)


# ---- helpers -----------------------------------------------------------------------------------------------------

def config(q_target: Sequence[float] = QF_II, sample_period: float = H, payload: float = 0.0,
           **settings: Any) -> nmtf.ControllerConfig:
    """What the FMU should build: nmtf.default_config on the controller's (believed) arm."""
    return nmtf.default_config(P.with_payload(payload), tuple(q_target), sample_period, **settings)


def reference(cfg: nmtf.ControllerConfig, x0: State, n: int, payload: float = 0.0, max_step: float = 1e-3):
    """orchestrator.cosim.inprocess.run_inprocess over n samples (the plant is the unloaded arm)."""
    dt = cfg.sample_period
    return run_inprocess(P, P.with_payload(payload), cfg, x0[:3], x0[3:], (n - 1) * dt, max_step=max_step)


def plant_step(x: State, u: Sequence[float], h: float, max_step: float = 1e-3) -> State:
    """The plant FMU's step, in process: saturate, integrate, stop at the joint limits."""
    held = tuple(min(max(v, -m), m) for v, m in zip(u, P.u_max, strict=True))
    return clamp_to_range(integrate(MODEL, x, held, h, max_step), P.q_min, P.q_max)[0]


def outputs(ctrl: FmuHarness) -> Row:
    return (*ctrl.get(REAL_OUT), *ctrl.fmu.getInteger([ctrl.vr[n] for n in INT_OUT]),
            *ctrl.fmu.getBoolean([ctrl.vr[n] for n in SYNC_OK]))


def closed_loop(ctrl: FmuHarness, x0: State, n: int, h: float = H, k0: int = 0) -> tuple[list[Row], State]:
    """Gauss-Seidel at h: inputs = plant state at t_k, doStep(t_k, h), read the outputs, plant over h."""
    rows, x = [], x0
    for k in range(k0, k0 + n):
        ctrl.set(dict(zip(IN, x, strict=True)))
        ctrl.fmu.doStep(k * h, h)
        row = outputs(ctrl)
        rows.append(row)
        x = plant_step(x, row[:3], h)
    return rows, x


def torques(rows: Sequence[Row]) -> list[tuple[float, float, float]]:
    return [tuple(r[:3]) for r in rows]


def modes(rows: Sequence[Row]) -> list[tuple[int, int, int]]:
    return [tuple(r[7:10]) for r in rows]


def started(make_controller: Make, params: dict[str, Any] | None = None, x0: State = X0_II) -> FmuHarness:
    """An initialized controller whose inputs at exitInitializationMode are x0."""
    ctrl = make_controller()
    ctrl.initialize({**dict(zip(IN, x0, strict=True)), **(params or {})})
    return ctrl


def assert_refused(fmu: FmuHarness, call: Callable[[], object], status: int, *words: str) -> None:
    """``call`` fails with ``status`` and logs an error message containing ``words``."""
    fmu.messages.clear()
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == status
    errors = fmu.logged(ERROR)
    assert errors and all(w in errors[0] for w in words), fmu.messages


# ---- model description -------------------------------------------------------------------------------------------

def test_validate_fmu_finds_no_problems(controller_fmu: Path) -> None:
    assert validate_fmu(str(controller_fmu)) == []


def _rows(base: str, spec: tuple) -> dict[str, tuple]:
    return {n: spec for n in names(base)}


EXPECTED = {  # name: (type, causality, variability, initial, unit)
    **_rows("q", ("Real", "input", "continuous", "exact", "rad")),
    **_rows("qd", ("Real", "input", "continuous", "exact", "rad/s")),
    **_rows("u", ("Real", "output", "discrete", "calculated", "N.m")),
    **_rows("mode", ("Integer", "output", "discrete", "calculated", None)),
    **_rows("lambda_j", ("Real", "output", "discrete", "calculated", "N.m")),
    "T_sync": ("Real", "output", "discrete", "calculated", "s"),
    **_rows("sync_ok", ("Boolean", "output", "discrete", "calculated", None)),
    "samples": ("Integer", "output", "discrete", "calculated", None),
    **_rows("q_target", ("Real", "parameter", "fixed", "exact", "rad")),
    **_rows("qd_target", ("Real", "parameter", "fixed", "exact", "rad/s")),
    "lambda": ("Real", "parameter", "fixed", "exact", "N.m"),
    "eta": ("Real", "parameter", "fixed", "exact", "1"),
    "sample_period": ("Real", "parameter", "fixed", "exact", "s"),
    **_rows("u_min", ("Real", "parameter", "fixed", "exact", "N.m")),
    **_rows("u_max", ("Real", "parameter", "fixed", "exact", "N.m")),
    **_rows("b_p", ("Real", "parameter", "fixed", "exact", "rad")),
    **_rows("b_v", ("Real", "parameter", "fixed", "exact", "rad/s")),
    **_rows("kp", ("Real", "parameter", "fixed", "exact", "N.m/rad")),
    **_rows("ki_p", ("Real", "parameter", "fixed", "exact", "N.m/(rad.s)")),
    **_rows("ki_v", ("Real", "parameter", "fixed", "exact", "N.m/rad")),
    **_rows("kd", ("Real", "parameter", "fixed", "exact", "N.m.s/rad")),
    **_rows("b_p_used", ("Real", "calculatedParameter", "fixed", "calculated", "rad")),
    **_rows("b_v_used", ("Real", "calculatedParameter", "fixed", "calculated", "rad/s")),
    **_rows("kp_used", ("Real", "calculatedParameter", "fixed", "calculated", "N.m/rad")),
    **_rows("ki_p_used", ("Real", "calculatedParameter", "fixed", "calculated", "N.m/(rad.s)")),
    **_rows("ki_v_used", ("Real", "calculatedParameter", "fixed", "calculated", "N.m/rad")),
    **_rows("kd_used", ("Real", "calculatedParameter", "fixed", "calculated", "N.m.s/rad")),
    "model.payload_mass": ("Real", "parameter", "fixed", "exact", "kg"),
    "model.payload_offset": ("Real", "parameter", "fixed", "exact", "m"),
    **_rows("model.friction.viscous", ("Real", "parameter", "fixed", "exact", "N.m.s/rad")),
    **_rows("model.friction.coulomb", ("Real", "parameter", "fixed", "exact", "N.m")),
    **_rows("model.armature", ("Real", "parameter", "fixed", "exact", "kg.m2")),
    **_rows("model.actuator.time_constant", ("Real", "parameter", "fixed", "exact", "s")),
    **_rows("model.encoder.resolution", ("Real", "parameter", "fixed", "exact", "rad")),
    "end_game": ("Boolean", "parameter", "fixed", "exact", None),
    "sync": ("Boolean", "parameter", "fixed", "exact", None),
    "sync_every": ("Integer", "parameter", "fixed", "exact", None),
    "variant": ("Integer", "parameter", "fixed", "exact", None),
    "plan_T": ("Real", "output", "discrete", "calculated", "s"),
    "plan_J": ("Real", "output", "discrete", "calculated", "N.m.s"),
    "replans": ("Integer", "output", "discrete", "calculated", None),
    "replans_missed": ("Integer", "output", "discrete", "calculated", None),
    "replans_surprised": ("Integer", "output", "discrete", "calculated", None),
    "bridged_samples": ("Integer", "output", "discrete", "calculated", None),
    "replan_wall_max": ("Real", "output", "discrete", "calculated", "s"),
    "replans_late": ("Integer", "output", "discrete", "calculated", None),
    "payload_estimate": ("Real", "output", "discrete", "calculated", "kg"),
    "law": ("Integer", "parameter", "fixed", "exact", None),
    "replan_period": ("Real", "parameter", "fixed", "exact", "s"),
    "plan_max_iter": ("Integer", "parameter", "fixed", "exact", None),
    "plan_starts": ("Integer", "parameter", "fixed", "exact", None),
    "estimate_payload": ("Boolean", "parameter", "fixed", "exact", None),
    "input_delay": ("Integer", "parameter", "fixed", "exact", None),
}


def test_model_variables_are_the_declared_interface(controller_md) -> None:
    got = {v.name: (v.type, v.causality, v.variability, v.initial, v.unit) for v in controller_md.modelVariables}
    assert got == EXPECTED


def test_every_real_has_a_defined_unit_and_every_variable_a_description(controller_md) -> None:
    units = {u.name for u in controller_md.unitDefinitions}
    for v in controller_md.modelVariables:
        assert v.type != "Real" or v.unit in units, v.name
        assert v.description, v.name
    gain = next(v for v in controller_md.modelVariables if v.name == "kp[2]")
    assert "kp_used" in gain.description and "docs/fmus.md" in gain.description  # short, the rule in the docs:
    docs = (Path(__file__).resolve().parents[2] / "docs" / "fmus.md").read_text()
    assert "pi_design.design_pi" in docs and "gain margins of 2" in docs
    assert max(len(v.description) for v in controller_md.modelVariables) < 400  # no 600-character copies


def test_parameter_start_values(controller_md) -> None:
    start = {v.name: v.start for v in controller_md.modelVariables if v.start is not None}
    real = {k: float(v) for k, v in start.items() if EXPECTED[k][0] == "Real"}
    assert [real[n] for n in names("q_target")] == list(QF_II)
    assert [real[n] for n in names("q")] == list(Q0_II)
    assert [real[n] for n in names("u_max")] == list(P.u_max)
    assert [real[n] for n in names("u_min")] == [-v for v in P.u_max]
    assert [real[n] for n in names("b_p") + names("b_v")] == [0.0] * 6  # 0: sized by the box rule
    assert [real[n] for n in GAINS] == [0.0] * 12
    assert (real["lambda"], real["eta"], real["sample_period"]) == (100.0, 0.5, 1e-3)
    assert (real["model.payload_mass"], real["model.payload_offset"]) == (0.0, P.payload.offset)
    assert (start["sync"], start["sync_every"], start["variant"], start["end_game"]) == ("true", "0", "0", "true")
    assert (start["law"], real["replan_period"], start["plan_max_iter"]) == ("0", 0.02, "15")
    assert (start["plan_starts"], start["estimate_payload"]) == ("1", "true")


def test_no_output_depends_directly_on_an_input(controller_md) -> None:
    """Outputs change only at doStep (which samples q, qd): no direct feedthrough, no algebraic loop."""
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in controller_md.outputs}
    assert set(deps) == {v.name for v in controller_md.modelVariables if v.causality == "output"}
    assert all(d == [] for d in deps.values()), deps


def test_initial_unknowns(controller_md) -> None:
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in controller_md.initialUnknowns}
    assert set(deps) == {v.name for v in controller_md.modelVariables
                         if v.causality in ("output", "calculatedParameter")}
    rules = sorted([*names("q_target"), "sample_period", *names("u_min"), *names("u_max"), *names("b_p"),
                    *names("b_v"), *GAINS, "model.payload_mass", "model.payload_offset", "input_delay", "law",
                    *names("model.encoder.resolution")])
    for name in [*USED_GAINS, *names("b_p_used"), *names("b_v_used")]:  # issue 31: derived values, and from what
        assert deps.pop(name) == rules, name
    for name in U:
        assert deps.pop(name) == sorted([*names("q"), "model.payload_mass", "model.payload_offset"])
    first_plan = sorted([*names("q"), *names("qd"), *names("q_target"), *names("qd_target"), "lambda",
                         "sample_period", *names("u_min"), *names("u_max"), "model.payload_mass",
                         "model.payload_offset", "law", "plan_starts", "input_delay",
                         *names("model.friction.viscous"), *names("model.friction.coulomb"), *names("model.armature")])
    assert deps.pop("plan_T") == deps.pop("plan_J") == first_plan
    assert deps.pop("payload_estimate") == ["law", "model.payload_mass"]
    assert all(d == [] for d in deps.values()), deps


# ---- outputs before the first sample ----------------------------------------------------------------------------

def test_outputs_before_the_first_sample(make_controller: Make) -> None:
    ctrl = make_controller()
    ctrl.fmu.setupExperiment(startTime=0.0)
    ctrl.fmu.enterInitializationMode()
    ctrl.set({"q[2]": -1.0, "q[3]": 2.0, "model.payload_mass": 2.25})
    loaded = ArmModel.from_params(P.with_payload(2.25))
    q = (Q0_II[0], -1.0, 2.0)
    assert ctrl.get(U) == list(gravity(loaded, q))  # follows the inputs in initialization mode
    ctrl.fmu.exitInitializationMode()
    ctrl.set({"q[2]": -0.5})  # after initialization: the q measured at exitInitializationMode counts
    row = outputs(ctrl)
    assert list(row[:3]) == list(gravity(loaded, q))
    assert all(math.isnan(v) for v in row[3:7])  # lambda_j, T_sync
    assert row[7:] == (0, 0, 0, 0, True, True, True)


# ---- the closed loop against the pure math ----------------------------------------------------------------------

def test_case_ii_closed_loop_equals_run_inprocess_bit_for_bit(make_controller: Make) -> None:
    ctrl = started(make_controller)
    derived = pi_design.design_pi(P, QF_II, H).gains
    assert ctrl.get(USED_GAINS) == [*derived.kp, *derived.ki_p, *derived.ki_v, *derived.kd]
    rec = reference(config(), X0_II, 401)  # 0.4 s
    rows, _ = closed_loop(ctrl, X0_II, 401)
    assert torques(rows) == [tuple(u) for u in rec.u.tolist()]
    assert modes(rows) == [tuple(m) for m in rec.mode.tolist()]
    assert modes(rows)[0] == (0, 0, 0) and modes(rows)[-1] == (1, 1, 1)  # the run crosses the hand-off
    final = rec.final_state
    assert rows[-1][3:7] == (*final.lambdas, final.t_sync) and rows[-1][10] == final.k == 401
    assert rows[-1][11:] == final.sync_ok
    handoffs = [m for s, m in ctrl.messages if s == OK and "handed over to the PI stage" in m]
    assert len(handoffs) == 3


PARAMETER_CASES = {  # FMU parameters -> the ControllerConfig settings they must produce (and the believed payload)
    "lambda-eta": ({"lambda": 60.0, "eta": 0.8}, {"lam": 60.0, "eta": 0.8}, 0.0),
    "bounds-box": ({"u_max[2]": 250.0, "u_min[3]": -120.0, "b_p[1]": 0.03, "b_v[3]": 0.5},
                   {"u_max": (300.0, 250.0, 200.0), "u_min": (-300.0, -400.0, -120.0),
                    "b_p": (0.03, 0.02, 0.02), "b_v": (0.3, 0.3, 0.5)}, 0.0),
    "no-sync": ({"sync": False}, {"sync": False}, 0.0),
    "resync-paper": ({"sync_every": 25, "variant": 1}, {"sync_every": 25, "variant": "paper"}, 0.0),
    "payload": ({"model.payload_mass": 2.25}, {}, 2.25),
    "qd-target": ({"qd_target[2]": 0.05}, {"qd_target": (0.0, 0.05, 0.0)}, 0.0),
}


@pytest.mark.parametrize("case", list(PARAMETER_CASES))
def test_parameters_reach_the_controller_config(make_controller: Make, case: str) -> None:
    params, settings, payload = PARAMETER_CASES[case]
    ctrl = started(make_controller, params)
    rec = reference(config(payload=payload, **settings), X0_II, 250, payload=payload)
    assert torques(closed_loop(ctrl, X0_II, 250)[0]) == [tuple(u) for u in rec.u.tolist()]
    assert torques(closed_loop(started(make_controller), X0_II, 250)[0]) != [tuple(u) for u in rec.u.tolist()]


def test_longer_sample_period(make_controller: Make) -> None:
    ctrl = started(make_controller, {"sample_period": 2e-3})
    rec = reference(config(sample_period=2e-3), X0_II, 150, max_step=1e-3)
    assert torques(closed_loop(ctrl, X0_II, 150, h=2e-3)[0]) == [tuple(u) for u in rec.u.tolist()]


# ---- sampling semantics -------------------------------------------------------------------------------------------

def test_quarter_sample_steps_change_u_only_at_the_sample_instants(make_controller: Make) -> None:
    ctrl, sub, n = started(make_controller), 4, 200
    h = H / sub
    x, us, counts = X0_II, [], []
    for i in range(n * sub):
        ctrl.set(dict(zip(IN, x, strict=True)))  # the plant's state at every communication point
        ctrl.fmu.doStep(i * h, h)
        us.append(tuple(ctrl.get(U)))
        counts.append(ctrl.fmu.getInteger([ctrl.vr["samples"]])[0])
        x = plant_step(x, us[-1], h, max_step=h)
    assert counts == [i // sub + 1 for i in range(n * sub)]
    assert all(us[i] == us[i - 1] for i in range(n * sub) if i % sub)
    assert sum(us[i] != us[i - 1] for i in range(sub, n * sub, sub)) > 10  # and it does change at samples
    rec = reference(config(), X0_II, n, max_step=h)  # the same plant numerics: RK4 substeps of h
    assert us[::sub] == [tuple(u) for u in rec.u.tolist()]


def test_two_samples_per_step_use_the_held_inputs(make_controller: Make) -> None:
    ctrl, h, n = started(make_controller), 2 * H, 120
    cfg = config()
    state, p_final = nmtf.initial_state(MODEL, Q0_II), nmtf.final_params(MODEL, cfg)
    x, got, expected = X0_II, [], []
    for i in range(n):
        ctrl.set(dict(zip(IN, x, strict=True)))
        ctrl.fmu.doStep(i * h, h)
        got.append((*ctrl.get(U), ctrl.fmu.getInteger([ctrl.vr["samples"]])[0]))
        for _ in range(2):  # samples at t and t + sample_period, both on the inputs held over the step
            u, state = nmtf.step(MODEL, cfg, p_final, state, x[:3], x[3:])
        expected.append((*u, state.k))
        x = plant_step(x, got[-1][:3], h)
    assert got == expected
    assert got[-1][3] == 2 * n


SAMPLE_STEPS = [  # (t, h, samples taken so far after this doStep), sample_period 1 ms
    (0.0, 0.4e-3, 1),  # the sample at t = 0
    (0.4e-3, 0.6e-3, 1),  # [0.4, 1.0) ms holds no sample instant (1 ms belongs to the next step)
    (1.0e-3, 0.3e-3, 2),
    (1.3e-3, 2.7e-3, 4),  # 2 and 3 ms
    (4.0e-3, 1e-3, 5),
    (5.0e-3 + 1e-15, 1e-3, 6),  # within 1e-9 sample periods of 5 ms: on it
    (6.0e-3 - 1e-15, 1e-3, 7),
    (7.0e-3 + 2e-10, 0.5e-3, 7),  # 2e-7 sample periods past 7 ms: the 7 ms instant is not in this step
    (7.5e-3, 0.5e-3 - 1e-15, 7),  # ends within the tolerance of 8 ms: 8 ms is in the next step
]


def test_sample_instants_in_arbitrary_steps(make_controller: Make) -> None:
    ctrl = started(make_controller)
    x = X0_II
    for t, h, count in SAMPLE_STEPS:
        ctrl.set(dict(zip(IN, x, strict=True)))
        ctrl.fmu.doStep(t, h)
        assert ctrl.fmu.getInteger([ctrl.vr["samples"]])[0] == count, (t, h)


# ---- FMU state, reset, instances --------------------------------------------------------------------------------

@pytest.mark.parametrize("checkpoint", [40, 220])  # mid-move; joint 3 stopped by the end game, waiting for the others
def test_fmu_state_and_serialized_state_replay_bit_identically(make_controller: Make, checkpoint: int) -> None:
    ctrl = started(make_controller)
    before, x = closed_loop(ctrl, X0_II, checkpoint)
    assert modes(before)[-1] == (0, 0, 0)
    assert (abs(x[2] - QF_II[2]) < 1e-3 and abs(x[5]) < 0.15) is (checkpoint == 220)
    state = ctrl.fmu.getFMUstate()
    blob = ctrl.fmu.serializeFMUstate(state)
    ctrl.messages.clear()
    first, _ = closed_loop(ctrl, x, 300 - checkpoint, k0=checkpoint)
    first_log = list(ctrl.messages)
    assert modes(first)[-1] == (1, 1, 1) and first_log  # the continuation hands over (and logs it)
    ctrl.fmu.setFMUstate(state)
    ctrl.messages.clear()
    assert closed_loop(ctrl, x, 300 - checkpoint, k0=checkpoint)[0] == first
    assert ctrl.messages == first_log
    ctrl.fmu.setFMUstate(ctrl.fmu.deSerializeFMUstate(blob))
    assert closed_loop(ctrl, x, 300 - checkpoint, k0=checkpoint)[0] == first
    other = started(make_controller, {"lambda": 50.0, "q_target[1]": 0.3, "kp[1]": 1.0}, x0=(*Q0_I, 0, 0, 0))
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    derived = pi_design.design_pi(P, QF_II, H).gains
    assert other.get(["lambda", "q_target[1]", "kp_used[1]"]) == [100.0, QF_II[0], derived.kp[0]]
    other.messages.clear()
    assert closed_loop(other, x, 300 - checkpoint, k0=checkpoint)[0] == first
    assert other.messages == first_log
    ctrl.fmu.freeFMUstate(state)


def _state_types(cls: type, seen: set[type]) -> set[type]:
    """The project's classes a state of type ``cls`` can hold, through its fields' annotations (recursively)."""
    import dataclasses
    import typing

    for hint in typing.get_type_hints(cls).values():
        stack = [hint]
        while stack:
            t = stack.pop()
            stack += typing.get_args(t)
            if dataclasses.is_dataclass(t) and t.__module__.split(".")[0] in ("nmtf_controller", "puma_plant") \
                    and t not in seen:
                seen.add(t)
                _state_types(t, seen)
    return seen


def test_every_class_a_controller_state_holds_may_be_restored() -> None:
    """setFMUstate refuses a class not in ``state_classes``: a state taken while NMTF+'s tracker was in charge
    (its ``Line``) was refused before."""
    from nmtf_controller.fmu import NmtfController
    from nmtf_controller.plus import PlusState

    held = _state_types(PlusState, {PlusState}) | _state_types(nmtf.NmtfState, {nmtf.NmtfState})
    assert held - set(NmtfController.state_classes) == set()


def test_told_its_encoders_the_fmu_runs_the_in_process_law_and_replays_its_state(make_controller: Make) -> None:
    """model.encoder.resolution (1e-4 rad) on angles read through encoders and differenced velocities: the FMU's
    torques are those of ``nmtf.step`` with ``encoder`` set, and an FMU state taken mid-move (the law's last angles
    and held joints in it) replays bit for bit."""
    from puma_plant import drive
    from puma_plant.params import Drive

    counts = (1e-4, 1e-4, 1e-4)
    sensor = Drive(resolution=counts, velocity_output="difference")
    ctrl = started(make_controller, {f"model.encoder.resolution[{j + 1}]": c for j, c in enumerate(counts)})
    assert ctrl.get(names("model.encoder.resolution")) == list(counts)
    cfg = config(encoder=counts)
    assert ctrl.get(names("kd_used")) == list(cfg.gains.kd)  # the gain rule told the counts
    p_final, state = nmtf.final_params(MODEL, cfg), nmtf.initial_state(MODEL, Q0_II)

    def run(x, y, k0, n, law_state):
        rows = []
        for k in range(k0, k0 + n):
            ctrl.set(dict(zip(IN, y, strict=True)))
            ctrl.fmu.doStep(k * H, H)
            rows.append(tuple(ctrl.get(U)))
            if law_state is not None:
                u, law_state = nmtf.step(MODEL, cfg, p_final, law_state, y[:3], y[3:])
                assert rows[-1] == u, k
            x = plant_step(x, rows[-1], H)
            y = drive.measured(sensor, x, y, H, P.q_min, P.q_max)
        return rows, x, y, law_state

    x = X0_II
    y = drive.measured(sensor, x, None, H, P.q_min, P.q_max)
    _, x, y, state = run(x, y, 0, 240, state)
    assert any(state.held) and state.angles
    saved = ctrl.fmu.serializeFMUstate(ctrl.fmu.getFMUstate())
    first, *_ = run(x, y, 240, 60, state)
    ctrl.fmu.setFMUstate(ctrl.fmu.deSerializeFMUstate(saved))
    assert run(x, y, 240, 60, None)[0] == first


def test_reset_gives_a_bit_identical_rerun(make_controller: Make) -> None:
    params = {"lambda": 80.0, "eta": 0.3, "sync_every": 50}
    ctrl = started(make_controller, params)
    first, first_log = closed_loop(ctrl, X0_II, 300)[0], list(ctrl.messages)
    assert modes(first)[-1] == (1, 1, 1)
    ctrl.fmu.reset()
    ctrl.messages.clear()
    ctrl.initialize({**dict(zip(IN, X0_II, strict=True)), **params})
    assert closed_loop(ctrl, X0_II, 300)[0] == first
    assert ctrl.messages == first_log


def test_two_instances_do_not_share_state(make_controller: Make) -> None:
    x_a, x_b = X0_II, (*Q0_I, 0.0, 0.0, 0.0)
    a = started(make_controller)
    b = started(make_controller, {**dict(zip(names("q_target"), QF_I, strict=True)), "lambda": 150.0}, x0=x_b)
    rows_a, rows_b = [], []
    for k in range(200):  # interleaved
        row, x_a = closed_loop(a, x_a, 1, k0=k)
        rows_a += row
        row, x_b = closed_loop(b, x_b, 1, k0=k)
        rows_b += row
    assert torques(rows_a) == [tuple(u) for u in reference(config(), X0_II, 200).u.tolist()]
    rec_b = reference(config(QF_I, lam=150.0), (*Q0_I, 0.0, 0.0, 0.0), 200)
    assert torques(rows_b) == [tuple(u) for u in rec_b.u.tolist()]


# ---- standalone: derived or explicit PI gains ------------------------------------------------------------------

def test_standalone_default_gains_converge_from_inside_the_hand_off_box(make_controller: Make) -> None:
    d = pi_design.design_pi(P, QF_II, H)
    rule_p, rule_v = pi_design.hand_off_box(P, QF_II, H)
    assert d.ok and d.b_p[0] < rule_p[0] and d.b_v == rule_v  # the rule fits the box: joint 1 would saturate
    x0 = (QF_II[0] + 0.8 * d.b_p[0], QF_II[1] - 0.8 * d.b_p[1], QF_II[2] + 0.8 * d.b_p[2], 0.0, 0.0, 0.0)  # at rest
    ctrl = started(make_controller, x0=x0)  # q_target and sample_period only: box and gains are the rules'
    derived = d.gains
    assert ctrl.get(USED_GAINS) == [*derived.kp, *derived.ki_p, *derived.ki_v, *derived.kd]
    assert ctrl.get(names("b_p_used")) == list(d.b_p) and ctrl.get(names("b_v_used")) == list(d.b_v)  # and said:
    assert any(m.startswith("b_v_used[3] = ") and "box rule" in m for m in ctrl.logged(OK))
    assert any("the gain rule shrank b_p_used[1]" in m for m in ctrl.logged(OK))
    assert ctrl.get([*GAINS, *names("b_p"), *names("b_v")]) == [0.0] * 18  # the parameters keep what was set
    rows, x = closed_loop(ctrl, x0, 1000)
    assert modes(rows)[0] == (1, 1, 1)  # PI from the first sample
    assert torques(rows) == [tuple(u) for u in reference(config(QF_II), x0, 1000).u.tolist()]
    assert all(abs(x[j] - QF_II[j]) < 1e-5 and abs(x[3 + j]) < 1e-4 for j in range(3)), x
    assert max(abs(a - b) for a, b in zip(rows[-1][:3], gravity(MODEL, QF_II), strict=True)) < 1e-2


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 5e-3, 1e-2, 2e-2])  # Table VI's sample periods
def test_a_host_that_sets_only_target_and_sample_period_comes_to_rest(make_controller: Make, dt: float) -> None:
    """Case II through the FMU with nothing set but q_target (its start value) and sample_period: the box rule's
    box and the gain rule's gains are in use (b_p_used ..), every joint hands off at once, and the arm comes to
    rest."""
    ctrl = started(make_controller, {"sample_period": dt})
    _rule_p, rule_v = pi_design.hand_off_box(P, QF_II, dt)
    d = pi_design.design_pi(P, QF_II, dt)
    assert ctrl.get(names("b_v_used")) == list(rule_v) and ctrl.get(names("b_p_used")) == list(d.b_p)
    rows, x = closed_loop(ctrl, X0_II, round((0.5 if dt <= 5e-3 else 1.0) / dt), h=dt)
    first = next(i for i, m in enumerate(modes(rows)) if m != (0, 0, 0))
    assert modes(rows)[first] == (1, 1, 1)  # together
    assert all(abs(u) < 0.9 * b for r in rows[first:] for u, b in zip(r[:3], P.u_max, strict=True))
    assert all(abs(x[j] - QF_II[j]) < math.radians(0.05) and abs(x[3 + j]) < 0.01 for j in range(3)), x


def test_any_gain_set_means_the_table_is_used_as_given(make_controller: Make) -> None:
    x0 = (QF_I[0] + 0.01, QF_I[1] - 0.015, QF_I[2] + 0.01, 0.0, 0.0, 0.0)
    kd = (300.0, 400.0, 100.0)
    ctrl = started(make_controller, {**dict(zip(names("q_target"), QF_I, strict=True)),
                                     **dict(zip(names("kd"), kd, strict=True))}, x0=x0)
    assert ctrl.get(GAINS) == [0.0] * 9 + list(kd)  # nothing derived: unset gains stay 0
    given = pi.PIGains(kp=(0.0,) * 3, ki_p=(0.0,) * 3, ki_v=(0.0,) * 3, kd=kd)
    rec = reference(config(QF_I, gains=given), x0, 300)
    assert torques(closed_loop(ctrl, x0, 300)[0]) == [tuple(u) for u in rec.u.tolist()]


def test_no_stable_default_design_refuses_every_step(make_controller: Make) -> None:
    ctrl = make_controller()
    assert ctrl.status_of(lambda: ctrl.initialize({**dict(zip(names("q_target"), QF_I, strict=True)),
                                                   "sample_period": 0.2})) == ERROR  # exitInitializationMode
    assert any("NO STABLE DECENTRALISED PI DESIGN" in m and "sample_period" in m for m in ctrl.logged(ERROR))
    for t in (0.0, 0.2):
        assert_refused(ctrl, lambda t=t: ctrl.fmu.doStep(t, 0.2), ERROR, "no PI gain was set",
                       "NO STABLE DECENTRALISED PI DESIGN")
    ctrl.fmu.reset()  # explicit gains at the same sample period: accepted (stable or not is the user's call)
    ctrl.initialize({**dict(zip(names("q_target"), QF_I, strict=True)), "sample_period": 0.2, "kp[1]": 1.0})
    ctrl.fmu.doStep(0.0, 0.2)


# ---- refused input --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", IN)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308])
def test_a_measurement_that_is_not_one_is_refused_and_the_state_kept(make_controller: Make, name: str,
                                                                      bad: float) -> None:
    expected = reference(config(), X0_II, 12).u.tolist()
    ctrl = started(make_controller)
    rows, x = closed_loop(ctrl, X0_II, 5)
    before = outputs(ctrl)
    ctrl.set({**dict(zip(IN, x, strict=True)), name: bad})
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(5 * H, H), ERROR, name, "is not a measurement of this arm")
    assert outputs(ctrl) == before
    rows += closed_loop(ctrl, x, 7, k0=5)[0]  # the same step again, with a good measurement
    assert torques(rows) == [tuple(u) for u in expected]


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_communication_step_is_refused(make_controller: Make, h: float) -> None:
    ctrl = started(make_controller)
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, h), ERROR, "communication step size")
    assert torques(closed_loop(ctrl, X0_II, 3)[0]) == [tuple(u) for u in reference(config(), X0_II, 3).u.tolist()]


def test_a_step_of_too_many_samples_is_discarded_and_a_shorter_one_accepted(make_controller: Make) -> None:
    ctrl = started(make_controller)
    ctrl.messages.clear()
    assert ctrl.status_of(lambda: ctrl.fmu.doStep(0.0, 1e6)) == DISCARD  # 1e9 samples of 1 ms
    assert not ctrl.logged(ERROR) and "more than" in ctrl.logged(DISCARD)[0], ctrl.messages
    assert torques(closed_loop(ctrl, X0_II, 3)[0]) == [tuple(u) for u in reference(config(), X0_II, 3).u.tolist()]


BAD_PARAMETERS = [
    ("q_target[1]", math.radians(170.0)), ("q_target[2]", math.radians(50.0)), ("q_target[3]", math.radians(-46.0)),
    ("q_target[3]", math.radians(226.0)), ("q_target[1]", math.nan), ("qd_target[2]", math.inf),
    ("u_min[1]", 400.0),  # u_min >= u_max
    ("u_min[2]", 0.0), ("u_min[3]", 50.0), ("u_max[1]", 0.0), ("u_max[3]", -5.0), ("u_max[2]", math.nan),
    ("sample_period", 0.0), ("sample_period", -1e-3), ("sample_period", math.nan), ("sample_period", math.inf),
    ("eta", -0.1), ("eta", 1.5), ("eta", math.nan),
    ("lambda", 0.0), ("lambda", -5.0), ("lambda", math.inf),
    ("model.payload_mass", -1.0), ("model.payload_mass", math.nan), ("model.payload_offset", math.inf),
    ("b_p[1]", -1e-3), ("b_p[3]", -0.01), ("b_v[2]", -0.3), ("b_v[1]", math.nan),
    ("kp[1]", -1.0), ("ki_p[2]", math.nan), ("ki_v[3]", math.inf), ("kd[2]", -0.5), ("kp[3]", -math.inf),
    ("sync_every", -1), ("variant", 2), ("variant", -1),
]


def set_in_initialization_mode(fmu: FmuHarness, values: dict[str, Any]) -> int:
    """setupExperiment, enterInitializationMode, set ``values``: the worst status of the sets."""
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()
    return fmu.try_set_any(values)


def _get_any(fmu: FmuHarness, name: str) -> Any:
    kind = fmu.types[name]
    getter = {"Real": fmu.fmu.getReal, "Integer": fmu.fmu.getInteger, "Boolean": fmu.fmu.getBoolean}[kind]
    return getter([fmu.vr[name]])[0]


@pytest.mark.parametrize(("name", "bad"), BAD_PARAMETERS)
def test_bad_parameter_is_logged_kept_and_stops_the_run(make_controller: Make, name: str, bad: float) -> None:
    ctrl = make_controller()
    old = _get_any(ctrl, name)
    assert set_in_initialization_mode(ctrl, {name: bad}) == ERROR  # the set is refused, with fmi2Error
    errors = ctrl.logged(ERROR)
    assert len(errors) == 1 and name in errors[0] and "refused" in errors[0], ctrl.messages
    assert _get_any(ctrl, name) == old
    assert_refused(ctrl, ctrl.fmu.exitInitializationMode, ERROR, "initialization refused", name)
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, H), ERROR, name)
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, H), ERROR, name)  # every step, until fixed
    ctrl.fmu.reset()  # and the instance is usable again
    ctrl.initialize(dict(zip(IN, X0_II, strict=True)))
    assert torques(closed_loop(ctrl, X0_II, 3)[0]) == [tuple(u) for u in reference(config(), X0_II, 3).u.tolist()]


@pytest.mark.parametrize(("name", "bad"), [BAD_PARAMETERS[0], BAD_PARAMETERS[6], BAD_PARAMETERS[12],
                                           BAD_PARAMETERS[-3]])
def test_refused_parameter_can_be_corrected_before_initialization(make_controller: Make, name: str,
                                                                  bad: float) -> None:
    ctrl = make_controller()
    good = _get_any(ctrl, name)
    assert set_in_initialization_mode(ctrl, {name: bad, **dict(zip(IN, X0_II, strict=True))}) == ERROR
    ctrl.set_any({name: good})
    ctrl.fmu.exitInitializationMode()
    assert torques(closed_loop(ctrl, X0_II, 3)[0]) == [tuple(u) for u in reference(config(), X0_II, 3).u.tolist()]


def test_non_finite_measurement_at_initialization_fails_it(make_controller: Make) -> None:
    ctrl = make_controller()
    assert ctrl.status_of(lambda: ctrl.initialize({"q[2]": math.nan})) == ERROR
    assert any("q[2]" in m and "initialization failed" in m for m in ctrl.logged(ERROR))
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, H), ERROR, "not initialized")


def test_fixed_parameter_cannot_change_after_initialization(make_controller: Make) -> None:
    ctrl = started(make_controller)
    assert ctrl.status_of(lambda: ctrl.set({"q_target[1]": 0.2})) == ERROR
    assert "q_target[1]" in ctrl.logged(ERROR)[0] and "after initialization" in ctrl.logged(ERROR)[0]
    assert ctrl.get(["q_target[1]"]) == [QF_II[0]]
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, H), ERROR, "q_target[1]")


def test_outputs_cannot_be_set(make_controller: Make) -> None:
    ctrl = started(make_controller)
    assert ctrl.status_of(lambda: ctrl.set({"u[1]": 0.0})) == ERROR
    assert "u[1]" in ctrl.logged(ERROR)[0]
    assert ctrl.get(["u[1]"]) == [gravity(MODEL, Q0_II)[0]]
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(0.0, H), ERROR, "u[1]")


def test_unreadable_fmu_state_is_refused_and_the_state_kept(make_controller: Make) -> None:
    ctrl = started(make_controller)
    _, x = closed_loop(ctrl, X0_II, 5)
    before = outputs(ctrl)
    good = ctrl.fmu.serializeFMUstate(ctrl.fmu.getFMUstate())
    assert_refused(ctrl, lambda: ctrl.fmu.setFMUstate(ctrl.fmu.deSerializeFMUstate(b"not a state")), ERROR,
                   "setFMUstate refused")
    assert outputs(ctrl) == before
    assert_refused(ctrl, lambda: ctrl.fmu.doStep(5 * H, H), ERROR, "setFMUstate")
    ctrl.fmu.setFMUstate(ctrl.fmu.deSerializeFMUstate(good))
    expected = reference(config(), X0_II, 9).u.tolist()[5:]
    assert torques(closed_loop(ctrl, x, 4, k0=5)[0]) == [tuple(u) for u in expected]


def test_fmu_refuses_when_the_imported_controller_code_is_not_the_shipped_one(
        controller_fmu: Path, tmp_path: Path, make_fmu: Callable[..., FmuHarness]) -> None:
    unzipped = Path(extract(str(controller_fmu), unzipdir=str(tmp_path / "fmu")))
    law = unzipped / "resources" / "nmtf_controller" / "switching.py"
    law.write_text(law.read_text() + "\n# a different build\n")  # this process already imported the original
    ctrl = make_fmu(unzipped, read_model_description(str(unzipped)), "stale", may_fail=True)
    assert not ctrl.instantiated  # fmi2Instantiate returned NULL, saying why
    assert any("nmtf_controller" in m and "differs" in m for m in ctrl.logged(ERROR))


_SEQUENTIAL_RUNS = """
import sys, tempfile
if sys.argv[1] == "like-orchestrator":
    import nmtf_controller.nmtf, puma_plant.dynamics  # orchestrator.runner imports these from the source tree
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
for run in range(2):  # a sweep: each run unpacks the FMUs into its own temporary folder and deletes it
    with tempfile.TemporaryDirectory() as tmp:
        for path in sys.argv[2:]:
            d = extract(path, unzipdir=tmp + "/" + path.rsplit("/", 1)[-1])
            md = read_model_description(d)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="run%d" % run)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmu.doStep(0.0, 1e-3)  # raises FMICallException if the FMU refuses
            fmu.terminate()
            fmu.freeInstance()
            print("ok", run, md.modelName)
"""


def _sequential_runs(host: str, *fmus: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _SEQUENTIAL_RUNS, host, *map(str, fmus)],
                          capture_output=True, text=True, timeout=120, check=False)


def test_a_second_run_in_one_process_after_the_first_folder_was_deleted(plant_fmu: Path,
                                                                       controller_fmu: Path) -> None:
    # run 1 imports the FMU scripts and nmtf_fmi from its own unpacked folder, which is then deleted (libcosim,
    # and orchestrator.runner's temporary work folder): run 2's instances must still verify the imported code
    done = _sequential_runs("like-orchestrator", plant_fmu, controller_fmu)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:4] == ["ok 0 PumaPlant", "ok 0 NmtfController", "ok 1 PumaPlant",
                                           "ok 1 NmtfController"]


def test_a_second_run_when_puma_plant_was_first_imported_from_a_deleted_folder(plant_fmu: Path) -> None:
    # pythonfmu 0.7 re-runs the FMU script for every instance; load_puma600() must not read the data file
    # beside a puma_plant imported from a folder since deleted (it used to: FileNotFoundError -> segfault)
    done = _sequential_runs("plain", plant_fmu)
    assert done.returncode == 0, done.stderr[-2000:]


# ---- with the plant FMU, and other hosts -----------------------------------------------------------------------

def test_plant_and_controller_fmus_in_one_process(make_controller: Make, make_plant: Make) -> None:
    plant, ctrl = make_plant(), started(make_controller)
    plant.initialize()  # its default q0 is the case II start
    rec = reference(config(), X0_II, 301)
    rows = plant.closed_loop(ctrl, 0, 301, H)  # Gauss-Seidel, as orchestrator.cosim.master
    ys, us = [tuple(y) for y, _, _ in rows], [tuple(u) for _, u, _ in rows]
    assert us == [tuple(u) for u in rec.u.tolist()]
    assert [y[:3] for y in ys] == [tuple(q) for q in rec.q.tolist()]
    assert not plant.logged(ERROR) and not ctrl.logged(ERROR)


def test_simulate_fmu_runs_the_default_experiment(controller_fmu: Path) -> None:
    """fmpy's simulate_fmu (0-1 s at 1 ms, inputs held at their start values: case II's start at rest) gives the
    in-process law's torques and modes fed the same measurement at every sample, bit for bit."""
    result = simulate_fmu(str(controller_fmu), output=[*U, "samples", *MODE])
    assert result["time"][-1] == pytest.approx(1.0)
    model, cfg = MODEL, config()
    p_final, state = nmtf.final_params(model, cfg), nmtf.initial_state(model, Q0_II)
    want_u, want_mode = [], []
    for _ in range(len(result["time"]) - 1):  # output k + 1 is the sample at t_k
        u, state = nmtf.step(model, cfg, p_final, state, Q0_II, (0.0, 0.0, 0.0))
        want_u.append(tuple(u))
        want_mode.append(tuple(state.mode))
    got_u = list(zip(*(result[n][1:] for n in U), strict=True))
    assert [tuple(map(float, r)) for r in got_u] == want_u
    assert [tuple(map(int, r)) for r in zip(*(result[n][1:] for n in MODE), strict=True)] == want_mode
    assert list(result["samples"][1:]) == list(range(1, len(result["time"])))


def test_libcosim_closes_the_loop_like_run_inprocess(controller_fmu: Path) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    n = 300
    execution = CosimExecution.from_step_size(step_size=1_000_000)  # ns: 1 ms
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(controller_fmu), instance_name="controller"))
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    observer, override = CosimObserver.create_last_value(), CosimManipulator.create_override()
    execution.add_observer(observer)
    execution.add_manipulator(override)
    assert execution.real_initial_value(index, vr["lambda"], 120.0)
    x, got = X0_II, []
    for _ in range(n):  # the in-process plant's state is the controller's input at every step
        assert override.slave_real_values(index, [vr[m] for m in IN], list(x))
        assert execution.step(1)
        u = observer.last_real_values(index, [vr[m] for m in U])
        mode = observer.last_integer_values(index, [vr[m] for m in INT_OUT])
        got.append((*u, *mode))
        x = plant_step(x, u, H)
    rec = reference(config(lam=120.0), X0_II, n)
    expected = [(*u, *m, k + 1) for k, (u, m) in enumerate(zip(rec.u.tolist(), rec.mode.tolist(), strict=True))]
    assert got[-1][3:6] != got[0][3:6]  # the run crosses a hand-off
    for a, b in zip(got, expected, strict=True):
        assert a == pytest.approx(b, abs=1e-12)


def test_controller_logs_once_per_joint_that_cannot_be_synchronised_as_information(make_controller: Make) -> None:
    """An expected condition of the law (a joint riding its drift): information, not a warning."""
    ctrl = started(make_controller, {"sync_every": 10})  # 6 synchronisations in 60 samples
    rows, _ = closed_loop(ctrl, X0_II, 60)
    unmatched = {j + 1 for r in rows for j, ok in enumerate(r[11:]) if not ok}
    said = [int(m.split()[1].rstrip(":")) for m in ctrl.logged(OK) if "cannot be matched to T_sync" in m]
    assert unmatched and sorted(said) == sorted(unmatched)  # each such joint exactly once
    assert not any("cannot be matched" in m for m in ctrl.logged(WARNING))
