"""Why the coded parameters (the controller's ``law``, ``variant`` and ``input_delay``, the plant's ``velocity_output``)
are FMI Integers and not Enumerations, which would give an importer a drop-down of their names (issue 31, item 6;
docs/fmus.md, "Coded parameters").

The tests run copies of the session's FMUs in which only the model description changes: the four are declared
Enumerations, each of a ``TypeDefinitions`` type whose items are the names in ``nmtf_controller.choices`` and
``puma_plant.params`` (item k has the value k, the Integer's code), as an Enumeration-declaring build would write
them. What each host we support does with them:

- fmpy validates them clean; its master (``simulate_fmu``) and ours set them with fmi2SetInteger, and the runs equal
  those of the Integer FMUs bit for bit;
- libcosim drops every FMI 2.0 Enumeration when it loads an FMU: nothing can set them, an archive's ``law = 1``
  (``ssv:Integer``) is ignored with a warning and the paper's law runs; ``ssv:Enumeration``, SSP 1.0's binding of
  an Enumeration (by item name), aborts the process;
- Ecos ignores the ``ssv:Integer`` binding in the same way and refuses the archive with ``ssv:Enumeration``.

So the FMUs keep Integers. A test here that fails means a host changed: then declare the Enumerations (and say so in
docs/fmus.md).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu
from hosts import ssp_bindings
from nmtf_controller.choices import COUPLINGS, LAWS, VARIANTS
from puma_plant.params import VELOCITY_OUTPUTS

from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.export.ssp import NS, export_ssp
from orchestrator.runner import setup_for

# FMU key -> coded parameter -> (the Enumeration type it would declare, its item names in code order)
CODED = {
    "controller": {"law": ("Law", LAWS), "variant": ("Variant", VARIANTS), "input_delay": ("Coupling", COUPLINGS)},
    "plant": {"velocity_output": ("VelocityOutput", VELOCITY_OUTPUTS)},
}
WALL_TIME = ("replan_wall_max", "replans_late")  # what this machine's speed decides, not the law
END = 0.1  # s


def as_enumerations(fmu: Path, out: Path, coded: dict[str, tuple[str, tuple[str, ...]]]) -> Path:
    """A copy of ``fmu`` at ``out`` whose Integer parameters ``coded`` are Enumerations (``declaredType`` a
    ``SimpleType`` with the items); every other byte of the archive the same."""
    with zipfile.ZipFile(fmu) as zin:
        members = [(item, zin.read(item)) for item in zin.infolist()]
    root = ET.fromstring(dict((i.filename, d) for i, d in members)["modelDescription.xml"])
    types = root.find("TypeDefinitions")
    by_name = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for name, (type_name, items) in coded.items():
        typed = by_name[name][0]
        assert typed.tag == "Integer" and (typed.get("min"), typed.get("max")) == ("0", str(len(items) - 1)), name
        start = typed.get("start")
        typed.tag = "Enumeration"
        typed.attrib.clear()
        typed.attrib.update({"declaredType": type_name, "start": start})  # an Enumeration's range: its items
        enumeration = ET.SubElement(ET.SubElement(types, "SimpleType", name=type_name), "Enumeration")
        for value, item in enumerate(items):
            ET.SubElement(enumeration, "Item", name=item, value=str(value))
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item, data in members:
            zout.writestr(item, xml if item.filename == "modelDescription.xml" else data)
    return out


@pytest.fixture(scope="module")
def enum_fmus(fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The session's FMUs with the coded parameters declared Enumerations, under the same file names."""
    folder = tmp_path_factory.mktemp("enumerations")
    return {key: as_enumerations(Path(fmus[key]), folder / Path(fmus[key]).name, CODED[key]) for key in CODED}


def _scenarios() -> list[tuple[scenario.Scenario, dict[str, int]]]:
    """Every code off its start value 0, with the codes it sets: NMTF+ in a parallel loop with the printed variant;
    the real arm's differenced velocity under the paper's law."""
    plus, real = scenario.load("case-ii-plus"), scenario.load("case-ii-real")
    plus = replace(plus, controller=replace(plus.controller, variant="paper"),
                   run=replace(plus.run, end_time=END, coupling="jacobi"))
    return [(plus, {"law": 1, "variant": 1, "input_delay": 1}),
            (replace(real, run=replace(real.run, end_time=END)), {"velocity_output": 1})]


def _run(setup: master.CoSimSetup) -> dict[str, np.ndarray]:
    rec = master.run(setup)
    assert rec.error is None, rec.error
    return {"t": rec.t, **rec.columns, **{f"final.{k}": np.array(v) for k, v in rec.final.items()
                                          if k not in WALL_TIME}}


def test_fmpy_validates_the_enumerations_and_our_master_sets_them_with_fmi2_set_integer(
        fmus: dict[str, Path], enum_fmus: dict[str, Path]) -> None:
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    for key, path in enum_fmus.items():
        assert validate_fmu(str(path)) == [], key
        md = read_model_description(str(path), validate=True)
        declared = {v.name: v for v in md.modelVariables if v.type == "Enumeration"}
        assert set(declared) == set(CODED[key])
        for name, (type_name, items) in CODED[key].items():
            t = declared[name].declaredType
            assert t.name == type_name, name
            assert [(i.name, int(i.value)) for i in t.items] == [(item, k) for k, item in enumerate(items)], name
    for s, codes in _scenarios():
        integer = setup_for(s, fmus)
        coded = {**integer.controller_params, **integer.plant_params}
        assert {n: coded.get(n) for n in codes} == codes, s.name
        expected = _run(integer)
        got = _run(replace(integer, plant_fmu=enum_fmus["plant"], controller_fmu=enum_fmus["controller"]))
        assert got.keys() == expected.keys()
        differ = [k for k in expected if not np.array_equal(got[k], expected[k], equal_nan=True)]
        assert not differ, (s.name, differ)
        if codes.get("law") == 1:
            assert expected["final.replans"] > 0  # NMTF+ ran


_FMPY_HOST = textwrap.dedent("""
    import json, sys
    from fmpy import extract, simulate_fmu
    out = {}
    for tag, fmu in json.loads(sys.argv[1]).items():
        # extracted once and kept: fmpy deletes the folder of a zip it extracted itself after the run
        r = simulate_fmu(extract(fmu), stop_time=0.02, output_interval=1e-3, output=["law", "variant", "input_delay",
                         "u[1]", "u[2]", "u[3]", "plan_T", "plan_J"], start_values={"law": 1, "variant": 1,
                         "input_delay": 1, "q_target[1]": 0.5, "q_target[2]": -0.3, "q_target[3]": 2.0})
        out[tag] = {k: [repr(float(v)) for v in r[k]] for k in r.dtype.names}
    print(json.dumps(out))
""")


def test_fmpy_s_own_master_sets_the_enumerations_as_integers(fmus: dict[str, Path],
                                                             enum_fmus: dict[str, Path]) -> None:
    """``fmpy.simulate_fmu`` sets an Enumeration's start value with fmi2SetInteger: the controller alone under
    law 1 equals the Integer FMU's run (in a Python of its own: one fmpy run per FMU, as a user's script does)."""
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    paths = {"integer": str(fmus["controller"]), "enumeration": str(enum_fmus["controller"])}
    done = subprocess.run([sys.executable, "-c", _FMPY_HOST, json.dumps(paths)], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    runs = json.loads(done.stdout.splitlines()[-1])
    assert runs["enumeration"] == runs["integer"]
    got = runs["enumeration"]
    assert {got[k][-1] for k in ("law", "variant", "input_delay")} == {"1.0"}
    assert math.isfinite(float(got["plan_T"][-1]))  # NMTF+ planned


def test_libcosim_drops_fmi2_enumerations_so_nothing_can_set_them(enum_fmus: dict[str, Path]) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)  # it warns "FMI 2.0 Enumeration variable type not supported, ... ignored"
    execution = CosimExecution.from_step_size(step_size=1_000_000)
    for key, path in enum_fmus.items():
        index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=key))
        seen = {v.name.decode() for v in execution.slave_variables(index)}
        md = read_model_description(str(path))
        dropped = {v.name for v in md.modelVariables} - seen
        assert dropped == set(CODED[key]), (f"libcosim now sees {set(CODED[key]) - dropped} of the FMI 2.0 "
                                            "Enumerations: see this module's docstring")
        for v in md.modelVariables:
            if v.name in CODED[key]:  # not by value reference either
                assert not execution.integer_initial_value(index, v.valueReference, 1), v.name


def _archive(fmus: dict[str, Path], enum_fmus: dict[str, Path], out: Path, by_name: bool) -> Path:
    """``export_ssp`` of NMTF+ (law 1, jacobi) holding the Enumeration FMUs. ``by_name``: the coded parameters'
    connectors ``ssc:Enumeration`` (with ``ssd:Enumerations``) and their bindings ``ssv:Enumeration`` of the item
    name, as SSP 1.0 writes an Enumeration; else the ``ssc:Integer``/``ssv:Integer`` codes our export writes."""
    s = scenario.load("case-ii-plus")
    s = replace(s, run=replace(s.run, end_time=END))
    plain = export_ssp(s, out.with_name(f"{out.stem}-integer-fmus.ssp"), fmus)
    with zipfile.ZipFile(plain) as zin:
        root = ET.fromstring(zin.read("SystemStructure.ssd"))
    if by_name:
        for comp in root.iterfind(".//ssd:Component", NS):
            coded = CODED[comp.get("name")]
            for con in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
                if con.get("name") in coded:
                    (typed,) = con
                    typed.tag, typed.attrib = f"{{{NS['ssc']}}}Enumeration", {"name": coded[con.get("name")][0]}
            for p in comp.iterfind(".//ssv:Parameter", NS):
                if p.get("name") in coded:
                    (typed,) = p
                    item = coded[p.get("name")][1][int(typed.get("value"))]
                    typed.tag, typed.attrib = f"{{{NS['ssv']}}}Enumeration", {"value": item}
        enumerations = ET.Element(f"{{{NS['ssd']}}}Enumerations")
        for type_name, items in sorted(t for c in CODED.values() for t in c.values()):
            node = ET.SubElement(enumerations, f"{{{NS['ssc']}}}Enumeration", name=type_name)
            for value, item in enumerate(items):
                ET.SubElement(node, f"{{{NS['ssc']}}}Item", name=item, value=str(value))
        root.insert(1, enumerations)  # right after ssd:System (SSP 1.0 schema order)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        zout.writestr("SystemStructure.ssd", ET.tostring(root, encoding="UTF-8", xml_declaration=True))
        for key, path in enum_fmus.items():
            zout.write(path, f"resources/{Path(fmus[key]).name}")
    read_ssd(str(out), validate=True)  # valid SSP 1.0 either way
    return out


@pytest.fixture(scope="module")
def archives(fmus: dict[str, Path], enum_fmus: dict[str, Path],
             tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("enum-ssp")
    return {kind: _archive(fmus, enum_fmus, folder / f"{kind}.ssp", kind == "by-name")
            for kind in ("integer", "by-name")}


def test_libcosim_ignores_an_archive_s_law_when_law_is_an_enumeration(archives: dict[str, Path]) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    controller = ssp_bindings(read_ssd(str(archives["integer"])), "controller")
    assert (controller["law"], controller["input_delay"]) == (1, 1)
    log_output_level(CosimLogLevel.ERROR)  # it warns "No such variable: controller:law" and goes on
    execution = CosimExecution.from_ssp_file(str(archives["integer"]))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = execution.slave_index_from_instance_name("controller")
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    assert "law" not in vr
    for _ in range(round(END / 1e-3)):
        assert execution.step(1)
    (plan_t,) = observer.last_real_values(index, [vr["plan_T"]])
    (replans,) = observer.last_integer_values(index, [vr["replans"]])
    assert math.isnan(plan_t) and replans == 0, "libcosim ran NMTF+: it set law, an FMI 2.0 Enumeration"


_LIBCOSIM_HOST = textwrap.dedent("""
    import sys
    from libcosimpy.CosimExecution import CosimExecution
    CosimExecution.from_ssp_file(sys.argv[1])
    print("loaded")
""")


def test_libcosim_aborts_on_an_enumeration_bound_by_name(archives: dict[str, Path]) -> None:
    done = subprocess.run([sys.executable, "-c", _LIBCOSIM_HOST, str(archives["by-name"])], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode != 0 and "loaded" not in done.stdout, "libcosim now loads an ssv:Enumeration binding"
    assert "Don't know how to handle Enumeration type" in done.stderr, done.stderr[-2000:]


def test_ecos_ignores_an_enumeration_s_integer_binding_and_refuses_one_by_name(ecospy,
                                                                              archives: dict[str, Path]) -> None:
    with pytest.raises(Exception, match="Unknown XML node in ssv:Parameter"):
        ecospy.EcosSimulation(ssp_path=str(archives["by-name"]), step_size=1e-3)
    with ecospy.EcosSimulation(ssp_path=str(archives["integer"]), step_size=1e-3) as sim:
        # it warns "No variable named 'law' of type int registered for instance 'controller'" and goes on
        assert sim.init(parameter_set="scenario")
        for _ in range(round(END / 1e-3)):
            sim.step()
        plan_t, replans = sim.get_real("controller::plan_T"), sim.get_integer("controller::replans")
        with pytest.raises(Exception, match="No int property controller::law"):
            sim.get_integer("controller::law")
        sim.terminate()
    # law kept its start value 0: the paper's law ran, no plan, no re-plan
    assert math.isnan(plan_t) and replans == 0, "Ecos ran NMTF+: it set law, an FMI 2.0 Enumeration"
