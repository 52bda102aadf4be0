"""What departs from the plan, through the FMUs: the plant's actuator fault and tau_ext, the master's external
torque, the start-value host, and NMTF+ against the paper's law under them (CasADi is in the test extra)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from puma_plant import actuator, dynamics
from puma_plant.params import load_puma600

from orchestrator import scenario
from orchestrator.cli import main
from orchestrator.cosim import master
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.mapping import believed_arm, controller_config, plant_arm, plus_config, world
from orchestrator.runner import setup_for

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
DROPOUT = {"fault.joint": 2, "fault.start": 0.02, "fault.duration": 0.02, "fault.scale": 0.0}


def disturbed(name: str, *sets: str, end: float = 0.5) -> scenario.Scenario:
    return scenario.load(name, sets=[*sets, f"run.end_time={end}"])


def inprocess(s: scenario.Scenario):
    from nmtf_controller import plus

    plant, believed, cfg = plant_arm(s), believed_arm(s), controller_config(s)
    ctx = plus.make_context(cfg, plus_config(s), believed) if s.controller.law == "nmtf+" else None
    return run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, s.run.end_time, s.plant.max_step,
                         plus_ctx=ctx, **world(s))


@pytest.mark.parametrize("sets", [
    ("fault.joint=2", "fault.start=0.02", "fault.duration=0.02"),
    ("fault.joint=1", "fault.start=0.0105", "fault.duration=0.0333", "fault.scale=0.4"),
    ("disturbance.joint=3", "disturbance.start=0.03", "disturbance.duration=0.01", "disturbance.torque=-150"),
    ("run.initial_inputs=start-values",),
    ("plant.preset=puma560_like",),
])
@pytest.mark.parametrize("law", ["nmtf", "nmtf+"])
def test_the_co_simulation_equals_the_inprocess_loop_under_every_departure(fmus, sets, law) -> None:
    s = disturbed("case-i", *sets, f"controller.law={law}", end=0.3)
    rec = master.run(setup_for(s, fmus))
    ref = inprocess(s)
    assert rec.error is None and rec.t.size == ref.t.size
    np.testing.assert_allclose(rec.column_block("q"), ref.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.column_block("u"), ref.u, rtol=0, atol=1e-9)


def test_a_dropout_changes_the_run_and_the_same_run_without_it_does_not(fmus) -> None:
    base = master.run(setup_for(disturbed("case-ii", end=0.1), fmus))
    off = master.run(setup_for(disturbed("case-ii", "fault.joint=2", "fault.scale=1", "fault.start=0.02",
                                         "fault.duration=0.02", end=0.1), fmus))
    hit = master.run(setup_for(disturbed("case-ii", "fault.joint=2", "fault.start=0.02", "fault.duration=0.02",
                                         end=0.1), fmus))
    for name in ("q", "qd", "u"):
        assert np.array_equal(off.column_block(name), base.column_block(name))  # scale 1: no fault at all
    assert np.array_equal(hit.column_block("q")[:21], base.column_block("q")[:21])  # nothing before 20 ms
    assert not np.allclose(hit.column_block("q")[22:], base.column_block("q")[22:])


@pytest.mark.parametrize(("name", "sets"), [
    ("case-i", ("run.initial_inputs=start-values",)),
    ("case-iii", ("run.initial_inputs=start-values",)),
    *[(n, (f"fault.joint={j}", "fault.start=0.02", "fault.duration=0.02")) for n in ("case-i", "case-ii", "case-iii")
      for j in (1, 2, 3)],
])
def test_nmtf_plus_comes_to_rest_and_costs_no_more_than_the_paper_s_law(name, sets) -> None:
    """The issue's dropouts (20 ms of each joint at 20 ms) and the start-value host, in process (the FMUs' loop)."""
    from orchestrator.bench.cases import metrics

    costs = {}
    for law in ("nmtf", "nmtf+"):
        s = disturbed(name, *sets, f"controller.law={law}", end=1.5)
        rec = inprocess(s)
        m = metrics(rec.t, rec.q, rec.qd, rec.u, s.move.q_target, s.controller.lam, ARM.u_max)
        assert math.isfinite(m["time_to_rest"]), law
        costs[law] = m["cost_to_rest"]
    assert costs["nmtf+"] <= costs["nmtf"]


@pytest.mark.parametrize("name", ["case-i", "case-iii"])
def test_the_start_value_host_costs_nmtf_plus_little_beside_a_host_that_propagates(name) -> None:
    """The issue's targets with the nominal NMTF+ run (1.00-1.01 x the optimum) as the yardstick: J within 10 %
    and the time to rest within 15 %, though the first 20 ms run on a feedback while the right plan is made
    (measured: case I 1.07 and 0.98 with the tracker, 1.13 and 1.21 when the brake was the best it had)."""
    from orchestrator.bench.cases import metrics

    got = {}
    for sets in ((), ("run.initial_inputs=start-values",)):
        s = disturbed(name, *sets, "controller.law=nmtf+", end=1.0)
        rec = inprocess(s)
        got[sets] = metrics(rec.t, rec.q, rec.qd, rec.u, s.move.q_target, s.controller.lam, ARM.u_max)
    nominal, host = got[()], got[("run.initial_inputs=start-values",)]
    assert host["cost_to_rest"] <= 1.10 * nominal["cost_to_rest"]
    assert host["time_to_rest"] <= 1.15 * nominal["time_to_rest"]


def test_nmtf_run_judges_a_disturbed_run_against_the_hindsight_bound(tmp_path, capsys) -> None:
    code = main(["run", "case-ii-plus", "--set", "fault.joint=2", "--set", "fault.start=0.02", "--set",
                 "fault.duration=0.02", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    line = next(x for x in out.splitlines() if x.startswith("against hindsight"))
    ratio = float(line.split("J / J_bound")[1].split()[0])
    assert 1.0 <= ratio <= 1.05  # measured 1.002: NMTF+ recovers to within a few per cent of the bound
    assert "surprises" in out


def test_scenario_keys_for_departures_are_checked() -> None:
    s = scenario.load("case-ii", sets=["fault.joint=3", "fault.scale=0.5", "fault.start=0.1", "fault.duration=0.2",
                                       "disturbance.joint=1", "disturbance.torque=-20", "disturbance.duration=0.1",
                                       "run.initial_inputs=start-values"])
    assert s.fault == actuator.ActuatorFault(3, 0.1, 0.2, 0.5)
    assert s.disturbance == actuator.TorquePulse(1, 0.0, 0.1, -20.0)
    assert s.run.initial_inputs == "start-values" and s.disturbed and s.disturbance_end == pytest.approx(0.3)
    assert not scenario.load("case-ii").disturbed
    for bad, match in (("fault.joint=4", "fault.joint"), ("fault.scale=2", "fault.scale"),
                       ("run.initial_inputs=never", "initial_inputs"), ("disturbance.start=-1", "disturbance.start"),
                       ("fault.when=1", "unknown key fault.when")):
        with pytest.raises(scenario.ScenarioError, match=match):
            scenario.load("case-ii", sets=[bad])
    swept = scenario.load("case-ii", sets=["fault.start=0.02", "fault.duration=0.02"])
    swept = replace(swept, sweep={"fault.joint": (1, 2, 3)})
    assert [p.fault.joint for _, p in swept.points()] == [1, 2, 3]


def test_export_ssp_refuses_what_only_our_master_does(tmp_path) -> None:
    from orchestrator.export.ssp import export_ssp

    for sets, match in ((("disturbance.joint=1", "disturbance.torque=10", "disturbance.duration=0.1"), "tau_ext"),
                        (("run.initial_inputs=start-values",), "initial_inputs")):
        with pytest.raises(ValueError, match=match):
            export_ssp(disturbed("case-ii", *sets), tmp_path / "loop.ssp")
        assert not (tmp_path / "loop.ssp").exists()


def test_nmtf_plus_believing_a_heavy_payload_it_does_not_carry_comes_to_rest_near_the_optimum() -> None:
    """Issue 32 W3: believing 25 kg on case II (the arm carries none), every joint hit its end stop and the arm never
    came to rest, though the estimate was a correct 0 kg. The guard now catches the first plan's departure."""
    from orchestrator.bench.cases import metrics

    s = disturbed("case-ii", "controller.law=nmtf+", "controller.model_payload_mass=25", end=1.0)
    rec = inprocess(s)
    m = metrics(rec.t, rec.q, rec.qd, rec.u, s.move.q_target, s.controller.lam, ARM.u_max)
    assert math.isfinite(m["time_to_rest"]) and max(m["overshoot_pct"]) < 5.0
    assert m["cost_to_rest"] <= 1.05 * 64.59  # case II's coupled optimum (docs/benchmarks.md); measured 64.84
    assert rec.final_state.payload == pytest.approx(0.0, abs=0.05)
