"""The closed loop as one SSP archive (``nmtf export-ssp``): fmpy reads it, libcosim runs it as our jacobi master.

libcosim's fixed-step algorithm steps both FMUs in parallel over the same interval: the plant holds the torque
the controller gave at the end of the previous step, which is ``orchestrator.cosim.master``'s ``jacobi`` coupling.
Case I starts away from the controller FMU's default measured pose, so the test also shows that libcosim
gives the controller the plant's initial outputs before initialization ends (otherwise the first held
torque, g(q) of the measured q, and the synchronisation differ at once).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from hosts import ssp_bindings
from puma_plant import dynamics
from puma_plant.params import load_puma600

from orchestrator import scenario
from orchestrator.cli import main
from orchestrator.cosim import master
from orchestrator.export.ssp import CONNECTIONS, NS, OSP_ANNOTATION

SCENARIO = "case-i"
END_TIME = 0.3
TOL = 1e-9  # rad


def _scenario() -> scenario.Scenario:
    """Case I, 0.3 s, jacobi, with non-default Integer bindings (the printed law, re-synchronised)."""
    s = scenario.load(SCENARIO)
    return replace(s, controller=replace(s.controller, variant="paper", sync_every=50),
                   run=replace(s.run, end_time=END_TIME, coupling="jacobi"))


@pytest.fixture(scope="module")
def ssp(fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``nmtf export-ssp`` of case I (jacobi, 0.3 s) with the FMUs of the session."""
    folder = tmp_path_factory.mktemp("ssp")
    toml = folder / "case-i-short.toml"
    s = _scenario()
    q0, qf = ([round(math.degrees(v), 12) for v in vec] for vec in (s.move.q0, s.move.q_target))
    toml.write_text(f'name = "case-i-short"\ndescription = "case I, 0.3 s, jacobi"\n[move]\nq0_deg = {q0}\n'
                    f'q_target_deg = {qf}\n[controller]\nvariant = "paper"\nsync_every = 50\n'
                    f'[run]\nend_time = {END_TIME}\ncoupling = "jacobi"\n')
    fmu_dir = Path(fmus["plant"]).parent
    out = folder / "loop.ssp"
    assert main(["export-ssp", str(toml), "--out", str(out), "--fmus", str(fmu_dir)]) == 0
    return out


def _master_run(ssd, fmus: dict[str, Path]) -> master.Recording:
    """Our orchestrator's jacobi run with exactly the parameters the SSP binds."""
    s = _scenario()
    setup = master.CoSimSetup(plant_fmu=fmus["plant"], controller_fmu=fmus["controller"],
                              plant_params=ssp_bindings(ssd, "plant"),
                              controller_params=ssp_bindings(ssd, "controller"),
                              sample_period=s.controller.sample_period, end_time=END_TIME, coupling="jacobi")
    rec = master.run(setup)
    assert rec.error is None
    return rec


def test_the_archive_is_valid_ssp_with_units_bindings_and_the_osp_annotation(ssp: Path) -> None:
    ssd = read_ssd(str(ssp), validate=True)  # against the SSP 1.0 schema fmpy ships
    with zipfile.ZipFile(ssp) as zf:
        assert {"SystemStructure.ssd", "resources/PumaPlant.fmu", "resources/NmtfController.fmu"} <= set(zf.namelist())
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    assert [(e.name, e.source) for e in ssd.system.elements] == [("plant", "resources/PumaPlant.fmu"),
                                                                  ("controller", "resources/NmtfController.fmu")]
    got = {((c.startElement, c.startConnector), (c.endElement, c.endConnector)) for c in ssd.system.connections}
    assert got == set(CONNECTIONS)
    units = {u.name for u in ssd.units}
    connectors = root.findall(".//ssd:Component/ssd:Connectors/ssd:Connector", NS)
    reals = [c.find("ssc:Real", NS) for c in connectors if c.find("ssc:Real", NS) is not None]
    assert reals and all(r.get("unit") in units for r in reals)
    kinds = {(c.get("name"), c.get("kind")) for c in connectors}
    assert {("q[1]", "output"), ("u[2]", "input"), ("q0[3]", "parameter"), ("kp[1]", "parameter")} <= kinds

    s = _scenario()
    plant, controller = ssp_bindings(ssd, "plant"), ssp_bindings(ssd, "controller")
    assert [plant[f"q0[{j}]"] for j in (1, 2, 3)] == list(s.move.q0)
    assert [controller[f"q_target[{j}]"] for j in (1, 2, 3)] == list(s.move.q_target)
    assert controller["lambda"] == s.controller.lam and controller["variant"] == 1 and controller["sync"] is True
    assert controller["sync_every"] == 50
    assert all(controller[f"{g}[{j}]"] > 0 for g in ("kp", "ki_p", "kd") for j in (1, 2, 3))  # the designed gains

    experiment = root.find("ssd:DefaultExperiment", NS)
    assert (float(experiment.get("startTime")), float(experiment.get("stopTime"))) == (0.0, END_TIME)
    annotation = experiment.find("ssd:Annotations/ssc:Annotation", NS)
    assert annotation.get("type") == OSP_ANNOTATION
    step = annotation.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == s.controller.sample_period


def _libcosim_loop(execution, n: int) -> tuple[np.ndarray, np.ndarray]:
    from libcosimpy.CosimObserver import CosimObserver

    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    plant = execution.slave_index_from_instance_name("plant")
    ctrl = execution.slave_index_from_instance_name("controller")
    pv = {v.name.decode(): v.reference for v in execution.slave_variables(plant)}
    cv = {v.name.decode(): v.reference for v in execution.slave_variables(ctrl)}
    q_refs, u_refs = [pv[f"q[{j}]"] for j in (1, 2, 3)], [pv[f"u_applied[{j}]"] for j in (1, 2, 3)]
    qs, us = [], []
    for _ in range(n):
        assert execution.step(1)
        qs.append(observer.last_real_values(plant, q_refs))  # q(t_k+1)
        us.append(observer.last_real_values(plant, u_refs))  # the torque the plant held over [t_k, t_k+1]
    assert cv  # the controller was loaded
    return np.array(qs), np.array(us)


def _agreement(rec: master.Recording, qs: np.ndarray, us: np.ndarray) -> float:
    n = qs.shape[0]
    assert rec.t.size == n + 1
    dq = float(np.abs(qs - rec.column_block("q")[1:]).max())
    np.testing.assert_allclose(us, rec.column_block("u")[:n], rtol=0, atol=1e-6)
    return dq


def test_libcosim_runs_the_ssp_as_our_jacobi_master(ssp: Path, fmus: dict[str, Path]) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    ssd = read_ssd(str(ssp))
    rec = _master_run(ssd, fmus)
    execution = CosimExecution.from_ssp_file(str(ssp))  # step size from the OSP annotation
    qs, us = _libcosim_loop(execution, rec.t.size - 1)
    # the first sample: the plant held g(q0), the holding torque of the plant's initial output
    g0 = dynamics.gravity(dynamics.ArmModel.from_params(load_puma600()), _scenario().move.q0)
    assert list(us[0]) == list(g0)
    dq = _agreement(rec, qs, us)
    assert dq <= TOL, dq
    assert float(np.abs(qs[-1] - qs[0]).max()) > 0.1  # the arm did move


def test_the_same_loop_through_libcosims_connection_api(ssp: Path, fmus: dict[str, Path]) -> None:
    from libcosimpy import CosimConstants
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ssd = read_ssd(str(ssp))
    rec = _master_run(ssd, fmus)
    execution = CosimExecution.from_step_size(step_size=round(_scenario().controller.sample_period * 1e9))
    index = {name: execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]), instance_name=name))
             for name in ("plant", "controller")}
    variables = {name: {v.name.decode(): v for v in execution.slave_variables(i)} for name, i in index.items()}
    for (a, a_con), (b, b_con) in CONNECTIONS:
        status = execution.connect_real_variables(index[a], variables[a][a_con].reference, index[b],
                                                  variables[b][b_con].reference)
        assert status == CosimConstants.success, (a, a_con, b, b_con)
    setters = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
               "Boolean": execution.boolean_initial_value}
    kinds = {0: "Real", 1: "Integer", 3: "Boolean"}
    for name in index:
        for pname, value in ssp_bindings(ssd, name).items():
            v = variables[name][pname]
            assert setters[kinds[int(v.type)]](index[name], v.reference, value), pname
    qs, us = _libcosim_loop(execution, rec.t.size - 1)
    dq = _agreement(rec, qs, us)
    assert dq <= TOL, dq


def test_plant_substeps_become_the_base_step_and_a_controller_step_hint(fmus: dict[str, Path],
                                                                       tmp_path: Path) -> None:
    """plant_steps_per_sample = 4: base step h/4, the controller stepped every h (osp:StepSizeHint)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from orchestrator.export.ssp import export_ssp

    log_output_level(CosimLogLevel.ERROR)
    s = _scenario()
    s = replace(s, run=replace(s.run, end_time=0.1, plant_steps_per_sample=4))
    ssp = export_ssp(s, tmp_path / "substeps.ssp", fmus)
    ssd = read_ssd(str(ssp))
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    step = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == s.controller.sample_period / 4
    setup = master.CoSimSetup(plant_fmu=fmus["plant"], controller_fmu=fmus["controller"],
                              plant_params=ssp_bindings(ssd, "plant"),
                              controller_params=ssp_bindings(ssd, "controller"),
                              sample_period=s.controller.sample_period, end_time=0.1, coupling="jacobi",
                              plant_steps=4)
    rec = master.run(setup)
    assert rec.error is None
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    plant = execution.slave_index_from_instance_name("plant")
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(plant)}
    qs = []
    for _ in range(rec.t.size - 1):
        assert execution.step(4)
        qs.append(observer.last_real_values(plant, [vr[f"q[{j}]"] for j in (1, 2, 3)]))
    assert float(np.abs(np.array(qs) - rec.column_block("q")[1:]).max()) <= TOL


def test_libcosim_runs_nmtf_plus_from_nmtf_export_ssp(fmus: dict[str, Path], tmp_path: Path) -> None:
    """``controller.law = "nmtf+"``: the archive binds law 1 with the one-sample delay of a parallel master, and
    libcosim's run equals our jacobi run and brings the arm to rest at the target."""
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    out = tmp_path / "plus.ssp"
    assert main(["export-ssp", "case-ii-plus", "--out", str(out), "--fmus", str(Path(fmus["plant"]).parent)]) == 0
    ssd = read_ssd(str(out))
    controller = ssp_bindings(ssd, "controller")
    assert controller["law"] == 1 and controller["input_delay"] == 1 and controller["replan_period"] == 0.02
    setup = master.CoSimSetup(plant_fmu=fmus["plant"], controller_fmu=fmus["controller"],
                              plant_params=ssp_bindings(ssd, "plant"), controller_params=controller,
                              sample_period=1e-3, end_time=0.3, coupling="jacobi")
    rec = master.run(setup)
    assert rec.error is None and rec.final["replans"] > 0
    qs, us = _libcosim_loop(CosimExecution.from_ssp_file(str(out)), rec.t.size - 1)
    assert _agreement(rec, qs, us) <= TOL
    target = np.array(scenario.load("case-ii-plus").move.q_target)
    assert float(np.abs(qs[-1] - target).max()) < math.radians(0.05)
