"""The fmpy co-simulation of the two FMUs against the in-process loop of the same math."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from nmtf_controller import nmtf
from puma_plant.params import load_puma600

from orchestrator import scenario
from orchestrator.cosim import instance, master
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.runner import run_scenario, setup_for


def _inprocess(s: scenario.Scenario):
    plant = load_puma600().with_payload(s.plant.payload_mass, s.plant.payload_offset)
    believed = load_puma600().with_payload(s.controller.model_payload_mass, s.controller.model_payload_offset)
    cfg = nmtf.default_config(believed, s.move.q_target, s.controller.sample_period, lam=s.controller.lam,
                              eta=s.controller.eta, variant=s.controller.variant)
    return run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, s.run.end_time, s.plant.max_step)


@pytest.mark.parametrize("name", ["case-i", "case-ii", "case-iii", "case-ii-full-load"])
def test_cosimulation_reproduces_the_inprocess_loop(name, fmus):
    s = replace(scenario.load(name), run=replace(scenario.load(name).run, end_time=0.6))
    rec = master.run(setup_for(s, fmus))
    ref = _inprocess(s)
    assert rec.error is None
    assert rec.t.size == ref.t.size
    np.testing.assert_allclose(rec.column_block("q"), ref.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.column_block("qd"), ref.qd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.column_block("u"), ref.u, rtol=0, atol=1e-9)
    assert np.array_equal(rec.column_block("mode"), ref.mode)


def test_jacobi_coupling_adds_one_sample_of_delay(fmus):
    s = scenario.load("case-ii")
    s = replace(s, run=replace(s.run, end_time=0.05, coupling="jacobi"))
    jac = master.run(setup_for(s, fmus))
    gs = master.run(setup_for(replace(s, run=replace(s.run, coupling="gauss-seidel")), fmus))
    assert jac.error is None and gs.error is None
    # the first sample's torque under Jacobi is the controller's initial output (the holding torque g(q0))
    from puma_plant import dynamics

    g0 = dynamics.gravity(dynamics.ArmModel.from_params(load_puma600()), s.move.q0)
    np.testing.assert_allclose(jac.column_block("u")[0], g0, atol=1e-9)
    np.testing.assert_allclose(jac.column_block("u")[1], gs.column_block("u")[0], atol=1e-9)
    assert not np.allclose(jac.column_block("q")[-1], gs.column_block("q")[-1], atol=1e-6)


def test_plant_steps_per_sample_change_nothing_but_the_integration_grid(fmus):
    s = scenario.load("case-ii")
    base = replace(s, run=replace(s.run, end_time=0.1))
    one = master.run(setup_for(base, fmus))
    four = master.run(setup_for(replace(base, run=replace(base.run, plant_steps_per_sample=4)), fmus))
    # same torques held, finer RK4 substeps: trajectories agree to the integrator's accuracy
    np.testing.assert_allclose(one.column_block("q"), four.column_block("q"), atol=1e-7)


def test_a_refused_step_ends_the_run_with_a_clear_error_and_keeps_the_data(fmus):
    s = scenario.load("case-ii")
    s = replace(s, run=replace(s.run, end_time=0.3))
    setup = setup_for(s, fmus)
    # an impossible controller parameter: the controller refuses its first doStep, naming the variable
    bad = replace(setup, controller_params={**setup.controller_params, "eta": 2.0})
    rec = master.run(bad)
    assert rec.error is not None
    assert "controller FMU" in rec.error and "eta" in rec.error and "t = 0" in rec.error
    assert rec.t.size == 0


def test_stop_once_at_rest(fmus, tmp_path):
    s = scenario.load("case-ii")
    s = replace(s, run=replace(s.run, end_time=2.0, rest_hold=0.05))
    result = run_scenario(s, tmp_path / "out", fmus)
    assert result.recording.t[-1] < 1.0
    assert math.isclose(result.recording.t[-1] - result.metrics.time_to_rest, 0.05, abs_tol=2e-3)
    assert {p.name for p in result.files} == {"case-ii.csv", "case-ii_metrics.json", "case-ii.png",
                                               "case-ii_phase.png"}


def test_record_all_adds_every_other_output_and_changes_nothing_else(fmus, tmp_path):
    from puma_plant import dynamics

    base = replace(scenario.load("case-ii"), run=replace(scenario.load("case-ii").run, end_time=0.3))
    loop = master.run(setup_for(base, fmus))
    full = master.run(setup_for(replace(base, run=replace(base.run, record="all")), fmus))
    assert loop.error is None and full.error is None
    assert list(full.columns)[:len(master.COLUMNS)] == master.COLUMNS == list(loop.columns)
    assert list(full.columns)[len(master.COLUMNS):] == master.MORE_COLUMNS
    for name in master.COLUMNS:  # the loop itself is bit for bit the same
        assert np.array_equal(full.columns[name], loop.columns[name], equal_nan=True), name
    model = dynamics.ArmModel.from_params(load_puma600())
    q, qd, u = full.column_block("q"), full.column_block("qd"), full.column_block("u")
    k = 100  # the plant's outputs at t_k are under the torque held over [t_k-1, t_k]
    assert np.allclose(full.column_block("u_applied")[k], u[k - 1], rtol=0, atol=0)
    assert np.allclose(full.column_block("qdd")[k], dynamics.forward_dynamics(model, q[k], qd[k], u[k - 1]),
                       rtol=1e-12, atol=1e-9)
    assert full.columns["energy.kinetic"][k] == pytest.approx(dynamics.kinetic_energy(model, q[k], qd[k]), rel=1e-12)
    assert full.columns["energy.potential"][k] == pytest.approx(dynamics.potential_energy(model, q[k]), rel=1e-12)
    assert np.array_equal(full.columns["samples"], np.arange(1, full.t.size + 1))  # held over the sample taken
    assert set(np.unique(full.column_block("sync_ok"))) <= {0.0, 1.0}
    assert full.columns["sync_ok[1]"][0] == 1.0 and full.columns["sync_ok[2]"][0] == 0.0  # case II: joint 2 cannot
    result = run_scenario(replace(base, run=replace(base.run, record="all")), tmp_path, fmus, figures=False)
    header = (tmp_path / "case-ii.csv").read_text().splitlines()[0]
    assert header.endswith('"energy.potential","sync_ok[1]","sync_ok[2]","sync_ok[3]","samples"')
    assert result.recording.error is None


class _FakeFmu:
    """What a _Port needs of an FMU: references, a component and raw functions that return a set status."""

    def __init__(self, status: int) -> None:
        self.status = status
        self.fmu = type("Slave", (), {"component": None})()

    def refs(self, names):
        return list(range(len(names)))

    def raw(self, name):
        return lambda *args: self.status


@pytest.mark.parametrize(("status", "fails"), [(0, False), (1, False), (2, True), (3, True)])
def test_a_port_takes_fmi2ok_and_fmi2warning_as_done_and_worse_as_failure(status, fails) -> None:
    """fmi2Warning means the call was carried out (FMI 2.0, 2.1.3): a master that gave up on it would stop a run
    another tool finishes; fmi2Discard, Error and Fatal are failures."""
    port = instance.Port(_FakeFmu(status), ["a", "b"])
    for call in (port.get, lambda: port.set(port.values)):
        if fails:
            with pytest.raises(master.FMICallException):
                call()
        else:
            call()


def test_a_setup_made_by_hand_records_the_loop_only_and_names_the_last_error(fmus):
    """CoSimSetup's defaults (what a user of the Python API gets): the loop's columns, none of MORE_COLUMNS; and
    an FMU's reason for a failure is the last error it logged."""
    s = scenario.load("case-ii")
    full = setup_for(s, fmus)
    own = master.CoSimSetup(full.plant_fmu, full.controller_fmu, full.plant_params, full.controller_params,
                            full.sample_period, 0.01)
    assert list(master.run(own).columns) == master.COLUMNS
    f = object.__new__(instance.FmuInstance)
    f.messages = [(3, "first"), (0, "fine"), (3, "last"), (1, "a warning")]
    assert f.reason() == "last"
    f.messages = [(0, "fine")]
    assert f.reason() == "no message logged"


def test_fmu_messages_are_logged_at_the_level_of_their_status(caplog):
    import logging

    f = object.__new__(instance.FmuInstance)
    f.label, f.messages, f.peers = "plant", [], {}
    with caplog.at_level(logging.DEBUG, logger="orchestrator.fmu"):
        for status in range(5):
            f._log(None, b"", status, None, f"status {status}".encode())
    assert [r.levelno for r in caplog.records] == [logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR,
                                                   logging.CRITICAL]


@pytest.mark.parametrize(("change", "says"), [
    ({"sample_period": 2e-3}, "the loop must step at the controller's sample period"),
    ({"coupling": "jacobi"}, "input_delay = 0"),
])
def test_a_setup_that_disagrees_with_its_controller_is_refused(fmus, change, says) -> None:
    """Issue 30: CoSimSetup carried the sample period and the coupling beside the controller's parameters that hold
    them too, and nothing checked that they agree."""
    full = setup_for(scenario.load("case-ii"), fmus)
    with pytest.raises(ValueError, match=says):
        master.CoSimSetup(**{**full.__dict__, **change})
