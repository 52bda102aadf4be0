"""FMI 2.0 compliance of both built FMUs, beyond ``fmpy.validation.validate_fmu`` (which the per-FMU tests run).

- Model description, read from the raw XML: legal (causality, variability, initial) with ``initial`` absent
  where FMI forbids it, start values where required and absent where forbidden (and within min/max), every
  unit defined with matching display units, structured names (FMI 2.0 section 2.2.9) and complete arrays,
  unique value references, complete ``ModelStructure`` whose dependencies name only allowed variables (and
  cover what the FMU is seen to do), a DefaultExperiment, and capability flags that hold.
- Call sequences: the lifecycle, terminate -> reset -> rerun bit-identical, a step of 2h equal to two of h,
  FMU state (get/set and serialized) of the closed loop of both FMUs, two loops in one process, and calls in
  the wrong state refused with a message, not crashes.
- Bad input: a table across both FMUs, run in a separate host process that must exit normally.
- Cross-check artifacts of ``nmtf build-fmus --cross-check``: the rules, and a replay through
  ``fmpy.simulate_fmu`` that reproduces ``_ref.csv`` exactly.
"""

from __future__ import annotations

import ctypes
import json
import math
import re
import subprocess
import sys
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2Error as ERROR
from fmpy.logging import addLoggerProxy
from fmpy.util import read_csv, read_ref_opt_file
from nmtf_controller import nmtf
from nmtf_controller.choices import COUPLINGS, LAWS, VARIANTS
from puma_plant import dynamics
from puma_plant.params import VELOCITY_OUTPUTS, load_puma600

from orchestrator.cli import main
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.export import archive, crosscheck
from orchestrator.export.native_loader import REAL_SUFFIX

FmuHarness = Any  # tests/fmu/conftest.py: FmuHarness
KEYS = ("plant", "controller")
H = 1e-3
P = load_puma600()


@dataclass(frozen=True)
class Case:
    key: str
    fmu: Path
    root: ET.Element  # the raw modelDescription.xml
    md: Any  # fmpy's ModelDescription
    make: Callable[[], FmuHarness]


@pytest.fixture(params=KEYS)
def case(request: pytest.FixtureRequest) -> Case:
    key = request.param
    fmu = request.getfixturevalue(f"{key}_fmu")
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return Case(key, fmu, root, request.getfixturevalue(f"{key}_md"), request.getfixturevalue(f"make_{key}"))


def variables(root: ET.Element) -> list[tuple[int, ET.Element, ET.Element]]:
    """(1-based index, ScalarVariable, its type element) in ModelVariables order."""
    return [(i, sv, sv[0]) for i, sv in enumerate(root.find("ModelVariables"), start=1)]


# ---- model description: FMI 2.0 rules from the raw XML ----------------------------------------------------------

# FMI 2.0.x section 2.2.7, table of legal combinations: (causality, variability) -> allowed initial values,
# the default first; () means the attribute must not be present
LEGAL = {
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): (), ("input", "continuous"): (),
    ("output", "constant"): ("exact",),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",),
    ("local", "fixed"): ("calculated", "approx"), ("local", "tunable"): ("calculated", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
    ("independent", "continuous"): (),
}


def effective_initial(sv: ET.Element) -> str | None:
    allowed = LEGAL[(sv.get("causality", "local"), sv.get("variability", "continuous"))]
    return sv.get("initial") or (allowed[0] if allowed else None)


def test_the_archive_ships_only_the_tested_platform_and_says_who_made_it(case: Case) -> None:
    """Issue 31: pythonfmu's untested win64 and darwin64 binaries are dropped; the generation tool names this
    project and pythonfmu; a copyright; a GUID made from the content (a UUID, not a UUID1 with a MAC address)."""
    with zipfile.ZipFile(case.fmu) as zf:
        platforms = {name.split("/")[1] for name in zf.namelist() if name.startswith("binaries/") and "/" in name[9:]}
        members = {name: zf.read(name) for name in zf.namelist()}
    assert platforms == {"linux64"}
    assert case.root.get("generationTool").startswith("puma-nmtf ") and "PythonFMU" in case.root.get("generationTool")
    assert case.root.get("copyright") and case.root.get("license") == "MIT"
    guid = case.root.get("guid")
    assert uuid.UUID(guid.strip("{}")).version == 5
    assert archive.content_guid(members) == guid  # the content's, recomputed (its own GUID is left out of the hash)
    changed = {**members, "resources/requirements.txt": members["resources/requirements.txt"] + b"\n"}
    assert archive.content_guid(changed) != guid


STANDARD_CATEGORIES = {"logEvents", "logSingularLinearSystems", "logNonlinearSystems", "logDynamicStateSelection",
                       "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                       "logStatusPending", "logAll"}  # FMI 2.0.x section 2.2.4


def test_every_message_goes_out_under_the_standard_category_of_its_status(case: Case) -> None:
    """Issue 31: every fmi2OK message went out as "logAll", a filter's name, not a category."""
    from pythonfmu.enums import Fmi2Status

    declared = {c.get("name") for c in case.root.find("LogCategories")}
    assert "logEvents" in declared and declared <= STANDARD_CATEGORIES
    from nmtf_controller.fmu import NmtfController
    from puma_plant.fmu import PumaPlant

    slave = {"plant": PumaPlant, "controller": NmtfController}[case.key](instance_name="categories")
    slave.log_queue.clear()
    for status in (Fmi2Status.ok, Fmi2Status.warning, Fmi2Status.discard, Fmi2Status.error):
        slave.log("a message", status)
    got = [(m.status, m.category) for m in slave.log_queue]
    assert got == [(Fmi2Status.ok, "logEvents"), (Fmi2Status.warning, "logStatusWarning"),
                   (Fmi2Status.discard, "logStatusDiscard"), (Fmi2Status.error, "logStatusError")]
    assert {c for _, c in got} <= declared


def test_causality_variability_initial_are_legal(case: Case) -> None:
    for _, sv, _ in variables(case.root):
        combo = (sv.get("causality", "local"), sv.get("variability", "continuous"))
        assert combo in LEGAL, (sv.get("name"), combo)
        allowed = LEGAL[combo]
        if not allowed:
            assert sv.get("initial") is None, f"{sv.get('name')}: initial is not allowed for {combo}"
        else:
            assert effective_initial(sv) in allowed, (sv.get("name"), sv.get("initial"))
        if sv[0].tag != "Real":  # FMI 2.0: variability continuous only for Real
            assert combo[1] != "continuous", sv.get("name")


def test_start_values_where_required_and_absent_where_forbidden(case: Case) -> None:
    for _, sv, typed in variables(case.root):
        name, start, initial = sv.get("name"), typed.get("start"), effective_initial(sv)
        required = sv.get("causality") in ("input", "parameter") or initial in ("exact", "approx")
        forbidden = initial == "calculated" or sv.get("causality") == "independent"
        assert not (required and start is None), f"{name}: a start value is required"
        assert not (forbidden and start is not None), f"{name}: a start value is not allowed"
        if typed.tag in ("Real", "Integer"):
            lo, hi = typed.get("min"), typed.get("max")
            if lo is not None and hi is not None:
                assert float(lo) <= float(hi), name
            if start is not None:
                assert lo is None or float(start) >= float(lo), (name, start, lo)
                assert hi is None or float(start) <= float(hi), (name, start, hi)
        if typed.tag == "Boolean" and start is not None:
            assert start in ("true", "false"), (name, start)


SI = {"N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2}, "rad": {"rad": 1},
      "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2}, "s": {"s": 1}, "m": {"m": 1}, "kg": {"kg": 1},
      "1": {}, "kg.m2": {"kg": 1, "m": 2}, "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
      "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
      "N.m/(rad.s)": {"kg": 1, "m": 2, "s": -3, "rad": -1}, "N.m.s": {"kg": 1, "m": 2, "s": -1}}


def test_every_unit_is_defined_once_with_its_si_base_and_display_units(case: Case) -> None:
    units: dict[str, ET.Element] = {}
    for unit in case.root.find("UnitDefinitions"):
        assert unit.get("name") not in units, f"unit {unit.get('name')} defined twice"
        units[unit.get("name")] = unit
    used = set()
    for _, sv, typed in variables(case.root):
        if typed.tag != "Real":
            assert typed.get("unit") is None
            continue
        unit = typed.get("unit")
        assert unit in units, f"{sv.get('name')}: unit {unit!r} is not in UnitDefinitions"
        used.add(unit)
        display = typed.get("displayUnit")
        if display is not None:
            assert display in {d.get("name") for d in units[unit].findall("DisplayUnit")}, (sv.get("name"), display)
    for name, unit in units.items():
        base = unit.find("BaseUnit")
        exponents = {k: int(v) for k, v in base.attrib.items() if k not in ("factor", "offset")}
        assert exponents == SI[name], name
        assert float(base.get("factor", "1")) == 1.0 and float(base.get("offset", "0")) == 0.0
        for d in unit.findall("DisplayUnit"):
            assert float(d.get("factor", "1")) != 0.0
    assert used == set(units), f"units defined but never used: {set(units) - used}"


def test_every_physical_real_declares_its_quantity_through_a_type_definition(case: Case) -> None:
    """Issue 31: TypeDefinitions with quantities, as the Reference FMUs have: each Real in a physical unit names a
    SimpleType (``declaredType``) of that quantity, unit and display unit, and every type is used."""
    types = {t.get("name"): t.find("Real") for t in case.root.find("TypeDefinitions")}
    used = set()
    for _, sv, typed in variables(case.root):
        if typed.tag != "Real" or typed.get("unit") == "1":
            assert typed.get("declaredType") is None, sv.get("name")
            continue
        declared = types[typed.get("declaredType")]
        used.add(typed.get("declaredType"))
        assert declared.get("quantity"), sv.get("name")
        assert (declared.get("unit"), declared.get("displayUnit")) == (typed.get("unit"), typed.get("displayUnit"))
    assert used == set(types)
    assert {"Angle", "Torque", "Time"} <= {t.get("quantity") for t in types.values()}


# the coded parameters: FMU key -> name -> its choices, code k = choices[k] (the codes are the interface)
CODED = {"controller": {"law": LAWS, "variant": VARIANTS, "input_delay": COUPLINGS},
         "plant": {"velocity_output": VELOCITY_OUTPUTS}}


def test_coded_parameters_are_integers_whose_range_is_their_choices(case: Case) -> None:
    """Issue 31 asked for Enumerations here; libcosim and Ecos drop an FMI 2.0 Enumeration, so these stay Integers
    (docs/fmus.md, "Coded parameters"; tests/interop/test_enumerations.py runs them as Enumerations in each host).
    Without an importer's drop-down, the declared range is exactly the codes and the description names each
    choice."""
    by_name = {sv.get("name"): (sv, typed) for _, sv, typed in variables(case.root)}
    for name, choices in CODED[case.key].items():
        sv, typed = by_name[name]
        assert typed.tag == "Integer" and typed.get("declaredType") is None, name
        assert (typed.get("min"), typed.get("max"), typed.get("start")) == ("0", str(len(choices) - 1), "0"), name
        text = sv.get("description").lower()
        assert all(choice in text for choice in choices), (name, choices, text)


# FMI 2.0 section 2.2.9, variableNamingConvention = "structured" (no der(): co-simulation only)
_B_NAME = r"(?:[A-Za-z_][A-Za-z0-9_]*|'(?:[^'\\]|\\['\"?\\abfnrtv])+')"
_STRUCTURED = re.compile(rf"{_B_NAME}(?:\[\d+(?:,\d+)*\])?(?:\.{_B_NAME}(?:\[\d+(?:,\d+)*\])?)*")


def test_structured_names_are_well_formed_and_arrays_complete(case: Case) -> None:
    assert case.root.get("variableNamingConvention") == "structured"
    names = [sv.get("name") for _, sv, _ in variables(case.root)]
    assert len(names) == len(set(names))
    arrays: dict[str, list[tuple[int, int]]] = {}  # base -> (position, index)
    for pos, name in enumerate(names):
        assert _STRUCTURED.fullmatch(name), name
        m = re.fullmatch(r"(.+)\[(\d+)\]", name)
        if m:
            arrays.setdefault(m.group(1), []).append((pos, int(m.group(2))))
    for base, elems in arrays.items():
        assert base not in names, f"{base} is both a scalar and an array"
        positions, indices = zip(*elems, strict=True)
        assert list(indices) == list(range(1, len(indices) + 1)), f"{base}: indices {indices} are not 1..n"
        assert list(positions) == list(range(positions[0], positions[0] + len(positions))), f"{base}: not contiguous"
        svs = [sv for _, sv, _ in variables(case.root) if sv.get("name").startswith(f"{base}[")]
        same = {(sv.get("causality"), sv.get("variability"), sv.get("initial"), sv[0].tag, sv[0].get("unit"))
                for sv in svs}
        assert len(same) == 1, f"{base}: elements differ in {same}"
    for _, sv, _ in variables(case.root):
        assert sv.get("description"), sv.get("name")


def test_value_references_are_unique_per_type(case: Case) -> None:
    seen: dict[tuple[str, int], str] = {}
    for _, sv, typed in variables(case.root):
        key = (typed.tag, int(sv.get("valueReference")))
        assert key not in seen, f"{sv.get('name')} and {seen[key]} share value reference {key}"
        seen[key] = sv.get("name")


def _unknowns(root: ET.Element, section: str) -> list[tuple[int, list[int]]]:
    node = root.find(f"ModelStructure/{section}")
    out = []
    for u in [] if node is None else node:
        deps = u.get("dependencies")
        assert deps is not None, f"{section}: index {u.get('index')} has no dependencies attribute"
        assert u.get("dependenciesKind") is None or len(u.get("dependenciesKind").split()) == len(deps.split())
        out.append((int(u.get("index")), [int(d) for d in deps.split()]))
    return out


def test_model_structure_is_complete_and_names_only_allowed_dependencies(case: Case) -> None:
    by_index = {i: sv for i, sv, _ in variables(case.root)}
    causality = {i: sv.get("causality", "local") for i, sv in by_index.items()}
    outputs = _unknowns(case.root, "Outputs")
    assert [i for i, _ in outputs] == sorted(i for i, c in causality.items() if c == "output")
    for i, deps in outputs:  # co-simulation: an output may depend directly on inputs only
        assert deps == sorted(set(deps)), by_index[i].get("name")
        assert all(causality[d] == "input" for d in deps), (by_index[i].get("name"), deps)
    initial = _unknowns(case.root, "InitialUnknowns")
    expected = sorted(i for i, sv in by_index.items() if causality[i] == "calculatedParameter"
                      or (causality[i] == "output" and effective_initial(sv) in ("approx", "calculated")))
    assert [i for i, _ in initial] == expected
    for i, deps in initial:  # known in initialization mode: inputs, exact parameters, the independent variable
        assert deps == sorted(set(deps)), by_index[i].get("name")
        for d in deps:
            ok = causality[d] in ("input", "independent") or (
                causality[d] == "parameter" and effective_initial(by_index[d]) == "exact")
            assert ok, (by_index[i].get("name"), by_index[d].get("name"))
    assert case.root.find("ModelStructure/Derivatives") is None  # co-simulation only: no states exposed


def _perturbed(v: Any) -> Any:
    """A different value within the variable's declared range."""
    if v.type == "Boolean":
        return v.start != "true"
    if v.type == "Integer":
        start, hi = int(v.start), v.max
        return start + 1 if hi is None or start + 1 <= int(hi) else start - 1
    start = float(v.start)
    new = start + 0.01 * max(1.0, abs(start))
    return new if v.max is None or new <= float(v.max) else start - 0.01 * max(1.0, abs(start))


def _read(h: FmuHarness, vs: Sequence[Any]) -> list[str]:
    get = {"Real": h.fmu.getReal, "Integer": h.fmu.getInteger, "Boolean": h.fmu.getBoolean}
    return [repr(get[v.type]([v.valueReference])[0]) for v in vs]


def _set(h: FmuHarness, v: Any, value: Any) -> None:
    {"Real": h.fmu.setReal, "Integer": h.fmu.setInteger, "Boolean": h.fmu.setBoolean}[v.type]([v.valueReference],
                                                                                             [value])


def test_declared_dependencies_cover_what_the_fmu_does(case: Case) -> None:
    """Perturb every known and read every unknown: a change must be a declared dependency."""
    md = case.md
    declared_init = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    declared_run = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    knowns = [v for v in md.modelVariables if v.causality == "input"
              or (v.causality == "parameter" and v.initial in (None, "exact"))]
    unknowns = [u.variable for u in md.initialUnknowns]
    h = case.make()
    h.fmu.setupExperiment(startTime=0.0)
    h.fmu.enterInitializationMode()
    base = _read(h, unknowns)
    seen_init = 0
    for k in knowns:
        _set(h, k, _perturbed(k))
        changed = {u.name for u, a, b in zip(unknowns, base, _read(h, unknowns), strict=True) if a != b}
        _set(h, k, float(k.start) if k.type == "Real" else int(k.start) if k.type == "Integer"
             else k.start == "true")
        assert changed <= {u for u, deps in declared_init.items() if k.name in deps}, (k.name, changed)
        seen_init += len(changed)
    assert seen_init > 0  # the probe sees something
    assert not h.logged(ERROR), h.messages
    h.fmu.exitInitializationMode()
    h.fmu.doStep(0.0, H)
    outs = [v for v in md.modelVariables if v.causality == "output"]
    for k in (v for v in md.modelVariables if v.causality == "input"):  # direct feedthrough, without a step
        before = _read(h, outs)
        _set(h, k, _perturbed(k))
        changed = {o.name for o, a, b in zip(outs, before, _read(h, outs), strict=True) if a != b}
        assert changed <= {o for o, deps in declared_run.items() if k.name in deps}, (k.name, changed)


def test_default_experiment(case: Case) -> None:
    ex = case.root.find("DefaultExperiment")
    assert ex is not None
    start, stop, step = (float(ex.get(a)) for a in ("startTime", "stopTime", "stepSize"))
    assert start < stop and 0.0 < step <= stop - start
    assert abs((stop - start) / step - round((stop - start) / step)) < 1e-9
    md = case.md.defaultExperiment  # as fmpy reads it: 0-1 s at 1 ms, as docs/fmus.md says, for both FMUs
    assert (float(md.startTime), float(md.stopTime), float(md.stepSize)) == (start, stop, step) == (0.0, 1.0, 1e-3)


HONOURED = {  # each true flag and the test here that shows it holds
    "canHandleVariableCommunicationStepSize": "test_a_step_of_2h_equals_two_steps_of_h",
    "canGetAndSetFMUstate": "test_fmu_state_of_the_closed_loop_replays_bit_identically",
    "canSerializeFMUstate": "test_fmu_state_of_the_closed_loop_replays_bit_identically",
    "canNotUseMemoryManagementFunctions": "(pythonfmu allocates nothing through the callbacks)",
    "needsExecutionTool": "(the FMU runs Python: see docs/fmus.md, What a host machine needs)",
}
NOT_CLAIMED = ("canInterpolateInputs", "canRunAsynchronuously", "canBeInstantiatedOnlyOncePerProcess",
               "providesDirectionalDerivative")


def test_capability_flags(case: Case) -> None:
    cs = case.root.find("CoSimulation")
    assert case.root.find("ModelExchange") is None
    true = {k for k, v in cs.attrib.items() if v == "true"}
    assert true <= set(HONOURED), true - set(HONOURED)
    assert {"canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate", "canSerializeFMUstate"} <= true
    fmpy_cs = case.md.coSimulation  # and fmpy reads them so
    assert fmpy_cs.canHandleVariableCommunicationStepSize and fmpy_cs.canGetAndSetFMUstate
    assert fmpy_cs.canSerializeFMUstate
    assert not any(cs.get(k) == "true" for k in NOT_CLAIMED)
    assert int(cs.get("maxOutputDerivativeOrder", "0")) == 0
    assert cs.get("modelIdentifier") == case.fmu.stem
    with zipfile.ZipFile(case.fmu) as zf:  # the native loader and pythonfmu's binary, for this platform
        names = set(zf.namelist())
    assert {f"binaries/linux64/{case.fmu.stem}.so", f"binaries/linux64/{case.fmu.stem}{REAL_SUFFIX}"} <= names


def test_unsupported_functions_are_refused_not_crashes(case: Case) -> None:
    h = case.make()
    h.initialize()
    u = next(v for v in case.md.modelVariables if v.causality == "input")
    y = next(v for v in case.md.modelVariables if v.causality == "output" and v.type == "Real")
    for call in (lambda: h.fmu.getDirectionalDerivative([u.valueReference], [y.valueReference], [1.0]),
                 lambda: h.fmu.setRealInputDerivatives([u.valueReference], [1], [1.0]),
                 lambda: h.fmu.getRealOutputDerivatives([y.valueReference], [1]),
                 h.fmu.cancelStep):
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == ERROR
    h.fmu.doStep(0.0, H)  # still usable


# ---- call sequences -----------------------------------------------------------------------------------------------

@cache
def _signals(key: str, n: int) -> tuple[list[str], tuple[tuple[float, ...], ...]]:
    names, rows = crosscheck.INPUTS[key](crosscheck.grid(0.0, n * H, H))
    return names, tuple(tuple(r) for r in rows)


def _outputs(md: Any) -> list[Any]:
    return [v for v in md.modelVariables if v.causality == "output"]


def _drive(h: FmuHarness, key: str, n: int, k0: int = 0, steps: Sequence[float] | None = None) -> list[tuple]:
    """Set the inputs at t_k, doStep, read every output (as repr: bit-exact, NaN-safe); n steps from k0."""
    names, rows = _signals(key, k0 + n)
    outs = _outputs(h.md)
    got = []
    for k in range(k0, k0 + n):
        h.set(dict(zip(names, rows[k], strict=True)))
        h.fmu.doStep(k * H, H if steps is None else steps[k - k0])
        got.append(tuple(_read(h, outs)))
    return got


def _start(h: FmuHarness, key: str, params: Mapping[str, Any] | None = None) -> FmuHarness:
    names, rows = _signals(key, 1)
    h.initialize({**(params or {}), **dict(zip(names, rows[0], strict=True))})
    return h


def test_after_initialisation_every_parameter_reads_back_what_was_set(case: Case) -> None:
    """Issue 31: a derived value goes into a calculatedParameter, never into a parameter the host set (or left at
    its start value, as here): a host or an SSP tool that caches parameters must never show a stale value."""
    params = [v for v in case.md.modelVariables if v.causality == "parameter"]
    h = _start(case.make(), case.key)
    get = {"Real": h.fmu.getReal, "Integer": h.fmu.getInteger, "Boolean": h.fmu.getBoolean}
    start = {"Real": float, "Integer": int, "Boolean": lambda text: text == "true"}
    got = {v.name: get[v.type]([v.valueReference])[0] for v in params}
    assert got == {v.name: start[v.type](v.start) for v in params}
    derived = [v for v in case.md.modelVariables if v.causality == "calculatedParameter"]
    assert all(math.isfinite(float(x)) for x in _read(h, derived))
    if case.key == "controller":  # the gains and the box in use, derived by the rules from the start values 0
        assert {v.name.split("[")[0] for v in derived} == {f"{n}_used" for n in ("kp", "ki_p", "ki_v", "kd",
                                                                                    "b_p", "b_v")}
        used = dict(zip((v.name for v in derived), h.fmu.getReal([v.valueReference for v in derived]), strict=True))
        assert all(used[f"{n}[{j}]"] > 0 for n in ("kp_used", "ki_p_used", "kd_used", "b_p_used", "b_v_used")
                   for j in (1, 2, 3))  # (the rule's ki_v is 0)


def test_lifecycle_terminate_reset_rerun_is_bit_identical(case: Case) -> None:
    h = _start(case.make(), case.key)
    first, first_log = _drive(h, case.key, 150), list(h.messages)
    h.fmu.terminate()
    assert _read(h, _outputs(h.md)) == list(first[-1])  # outputs stay readable after fmi2Terminate
    h.messages.clear()
    with pytest.raises(FMICallException):
        h.fmu.doStep(150 * H, H)
    assert "terminated" in h.logged(ERROR)[0]
    h.fmu.reset()
    h.messages.clear()
    _start(h, case.key)
    assert _drive(h, case.key, 150) == first
    assert h.messages == first_log
    h.fmu.terminate()
    assert not h.logged(ERROR)


def test_a_step_of_2h_equals_two_steps_of_h(case: Case) -> None:
    """Variable communication steps: with the inputs held, doStep(t, 2h) == doStep(t, h); doStep(t + h, h)."""
    names, rows = _signals(case.key, 40)
    held = dict(zip(names, rows[20], strict=True))
    a, b = _start(case.make(), case.key), _start(case.make(), case.key)
    _drive(a, case.key, 20)
    _drive(b, case.key, 20)
    outs = _outputs(a.md)
    for t, h in ((20 * H, 2 * H), (22 * H, 4 * H), (26 * H, 2 * H)):
        a.set(held)
        a.fmu.doStep(t, h)
        for i in range(round(h / H)):
            b.set(held)
            b.fmu.doStep(t + i * H, H)
        assert _read(a, outs) == _read(b, outs), t
    assert _drive(a, case.key, 10, k0=28) == _drive(b, case.key, 10, k0=28)


PLANT_Y = ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"]
CTRL_U = ["u[1]", "u[2]", "u[3]"]


def _loop(plant: FmuHarness, ctrl: FmuHarness, k0: int, n: int) -> list[tuple]:
    """The closed loop's samples as exact text (repr of every float), for bit-for-bit comparisons."""
    return [(*map(repr, y), *map(repr, u), *mode) for y, u, mode in plant.closed_loop(ctrl, k0, n, H)]


def _loop_pair(make_plant: Callable[[], FmuHarness], make_controller: Callable[[], FmuHarness],
               plant_params: Mapping[str, Any] | None = None, ctrl_params: Mapping[str, Any] | None = None):
    plant = make_plant()
    plant.initialize(plant_params)
    ctrl = make_controller()
    ctrl.initialize({**dict(zip(PLANT_Y, plant.get(PLANT_Y), strict=True)), **(ctrl_params or {})})
    return plant, ctrl


def test_fmu_state_of_the_closed_loop_replays_bit_identically(make_plant, make_controller) -> None:
    """Both FMUs' state (the controller's hidden law state included) mid-run: set and deserialized."""
    plant, ctrl = _loop_pair(make_plant, make_controller)
    _loop(plant, ctrl, 0, 120)  # under the NMTF law, synchronised, nothing handed over yet
    states = [f.fmu.getFMUstate() for f in (plant, ctrl)]
    blobs = [f.fmu.serializeFMUstate(s) for f, s in zip((plant, ctrl), states, strict=True)]
    first = _loop(plant, ctrl, 120, 160)
    assert first[-1][-3:] == (1, 1, 1)  # the continuation crosses every hand-off
    for f, s in zip((plant, ctrl), states, strict=True):
        f.fmu.setFMUstate(s)
    assert _loop(plant, ctrl, 120, 160) == first
    other_plant, other_ctrl = _loop_pair(make_plant, make_controller, {"payload.mass": 2.0}, {"lambda": 40.0})
    for f, b in zip((other_plant, other_ctrl), blobs, strict=True):
        f.fmu.setFMUstate(f.fmu.deSerializeFMUstate(b))
    assert _loop(other_plant, other_ctrl, 120, 160) == first
    for f, s in zip((plant, ctrl), states, strict=True):
        f.fmu.freeFMUstate(s)


def test_two_closed_loops_in_one_process_do_not_share_state(make_plant, make_controller) -> None:
    q0_i = {f"q0[{j + 1}]": math.radians(a) for j, a in enumerate((60.0, -80.0, 80.0))}
    qf_i = {f"q_target[{j + 1}]": math.radians(a) for j, a in enumerate((40.0, -90.0, 90.0))}
    alone_ii = _loop(*_loop_pair(make_plant, make_controller), 0, 150)
    alone_i = _loop(*_loop_pair(make_plant, make_controller, q0_i, qf_i), 0, 150)
    ii, i = _loop_pair(make_plant, make_controller), _loop_pair(make_plant, make_controller, q0_i, qf_i)
    got_ii, got_i = [], []
    for k in range(150):  # interleaved, sample by sample
        got_ii += _loop(*ii, k, 1)
        got_i += _loop(*i, k, 1)
    assert got_ii == alone_ii and got_i == alone_i and got_i != got_ii


WRONG_STATE = {  # name: (what to do to an instantiated FMU, words the error message must contain)
    "doStep-before-initialization": (lambda h: h.fmu.doStep(0.0, H), "not initialized"),
    "doStep-in-initialization-mode": (lambda h: (h.fmu.setupExperiment(startTime=0.0),
                                                 h.fmu.enterInitializationMode(), h.fmu.doStep(0.0, H)),
                                      "not initialized"),
    "doStep-after-terminate": (lambda h: (h.initialize(), h.fmu.doStep(0.0, H), h.fmu.terminate(),
                                          h.fmu.doStep(H, H)), "terminated"),
}


@pytest.mark.parametrize("name", list(WRONG_STATE))
def test_calls_in_the_wrong_state_are_refused(case: Case, name: str) -> None:
    h = case.make()
    call, words = WRONG_STATE[name]
    with pytest.raises(FMICallException) as info:
        call(h)
    assert info.value.status != 0
    assert words in h.logged(ERROR)[-1], h.messages
    h.fmu.reset()  # and the instance is usable again
    _start(h, case.key)
    _drive(h, case.key, 3)


def test_set_on_an_output_and_unknown_references_are_refused(case: Case) -> None:
    h = _start(case.make(), case.key)
    y = next(v for v in _outputs(case.md) if v.type == "Real")
    assert h.status_of(lambda: h.fmu.setReal([y.valueReference], [1.0])) == ERROR
    assert y.name in h.logged(ERROR)[-1]
    assert h.status_of(lambda: h.fmu.getReal([999_999])) == ERROR and "999999" in h.logged(ERROR)[-1]
    with pytest.raises(FMICallException) as refused:
        h.fmu.doStep(0.0, H)
    assert refused.value.status == ERROR and y.name in h.logged(ERROR)[-1]
    h.fmu.reset()
    assert h.status_of(lambda: h.fmu.setReal([999_999], [1.0])) == ERROR
    assert "999999" in h.logged(ERROR)[-1]
    h.fmu.reset()
    _start(h, case.key)
    _drive(h, case.key, 3)


@pytest.mark.parametrize(("kind", "guid", "said"), [
    (0, None, "this FMU is for co-simulation only (fmi2CoSimulation), fmi2ModelExchange was requested"),
    (1, "{00000000-0000-0000-0000-000000000000}", "GUID {00000000-0000-0000-0000-000000000000} is not this FMU's"),
])
def test_model_exchange_and_another_fmus_guid_are_refused_at_instantiate(case: Case, request, kind: int,
                                                                         guid: str | None, said: str) -> None:
    """fmi2Instantiate returns NULL and logs one error (FMI 2.0: an FMU checks the GUID and the type it supports)."""
    unzipdir = request.getfixturevalue(f"{case.key}_dir")
    lib = ctypes.CDLL(str(unzipdir / "binaries" / "linux64" / f"{case.md.coSimulation.modelIdentifier}.so"))
    messages: list[tuple[int, str]] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda _e, _n, status, _c, text: messages.append((status, text.decode())))
    callbacks.allocateMemory, callbacks.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    addLoggerProxy(ctypes.byref(callbacks))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                                    ctypes.c_int, ctypes.c_int]
    c = lib.fmi2Instantiate(b"refused", kind, (guid or case.md.guid).encode(), f"file://{unzipdir}/resources".encode(),
                            ctypes.addressof(callbacks), 0, 0)  # logging off: errors are delivered all the same
    assert c is None
    assert messages == [(ERROR, messages[0][1])] and said in messages[0][1], messages


# ---- bad input: a table across both FMUs, in a host process of its own ------------------------------------------

GOOD = {"plant": {"u[1]": 10.0, "u[2]": 50.0, "u[3]": -20.0},
        "controller": {"q[1]": math.radians(45.0), "q[2]": math.radians(-30.0), "q[3]": math.radians(150.0),
                       "qd[1]": 0.0, "qd[2]": 0.0, "qd[3]": 0.0}}
BAD_INPUT = [  # (FMU, kind, variable or "step", value): kind input (at a doStep), step (size), parameter
    ("plant", "input", "u[2]", math.nan), ("plant", "input", "u[1]", math.inf), ("plant", "input", "u[3]", -math.inf),
    ("plant", "step", "step", 0.0), ("plant", "step", "step", -1e-3), ("plant", "step", "step", math.nan),
    ("plant", "parameter", "payload.mass", -50.0), ("plant", "parameter", "payload.mass", math.inf),
    ("plant", "parameter", "payload.offset", math.nan), ("plant", "parameter", "q0[2]", math.radians(50.0)),
    ("plant", "parameter", "payload.mass", 1e6), ("plant", "parameter", "payload.offset", 5.0),
    ("controller", "parameter", "model.payload_mass", 1e6),
    ("plant", "parameter", "u_max[1]", 0.0), ("plant", "parameter", "integrator.max_step", -1e-3),
    ("controller", "input", "q[1]", math.nan), ("controller", "input", "qd[3]", math.inf),
    ("controller", "step", "step", -1e-3), ("controller", "step", "step", math.inf),
    ("controller", "parameter", "q_target[1]", math.radians(170.0)),
    ("controller", "parameter", "q_target[3]", math.radians(-46.0)),
    ("controller", "parameter", "model.payload_mass", -2.25), ("controller", "parameter", "sample_period", 0.0),
    ("controller", "parameter", "eta", 1.5), ("controller", "parameter", "lambda", -math.inf),
    ("controller", "parameter", "kp[2]", -1.0), ("controller", "parameter", "variant", 7),
    # runaway work and values that used to fail inside arithmetic (issue 16): refused by their declared range
    ("plant", "parameter", "qd0[1]", 1e308), ("plant", "parameter", "integrator.max_step", 1e-12),
    ("controller", "parameter", "lambda", 5e-324), ("controller", "parameter", "sample_period", 1e-9),
    # bounds declared where the gain rule's searches scale with the value (issue 32 H2: 1e300 never returned)
    ("controller", "parameter", "u_max[1]", 1e300), ("controller", "parameter", "u_min[3]", -1e300),
    ("controller", "parameter", "b_v[2]", -0.5),
]


def _case_id(c: tuple) -> str:
    return f"{c[0]}-{c[2]}={c[3]!r}"


def bad_input_host(fmus: Mapping[str, str], workdir: str) -> None:
    """Run every BAD_INPUT case in this process and print one JSON line each (tests call it in a subprocess)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import FmuHarness as Harness  # tests/fmu/conftest.py
    from fmpy import extract

    dirs = {k: Path(extract(p, unzipdir=f"{workdir}/{k}")) for k, p in fmus.items()}
    mds = {k: read_model_description(str(d)) for k, d in dirs.items()}
    made = iter(range(10_000))

    def new(key: str) -> Any:
        return Harness(dirs[key], mds[key], f"{key}{next(made)}")

    def steps(h: Any, key: str, k0: int, n: int) -> list[list[str]]:
        out = []
        for k in range(k0, k0 + n):
            h.set(GOOD[key])
            h.fmu.doStep(k * H, H)
            out.append(_read(h, _outputs(h.md)))
        return out

    for key, kind, name, value in BAD_INPUT:
        clean = new(key)
        clean.initialize(GOOD[key])
        expected = steps(clean, key, 0, 4)
        h = new(key)
        result = {"id": _case_id((key, kind, name, value)), "status": 0, "message": "", "unchanged": None}
        try:
            if kind == "parameter":
                h.fmu.setupExperiment(startTime=0.0)
                h.fmu.enterInitializationMode()
                h.set_any(GOOD[key])
                result["set_status"] = h.try_set_any({name: value})
                result["exit_status"] = h.status_of(h.fmu.exitInitializationMode)
            else:
                h.initialize(GOOD[key])
                steps(h, key, 0, 2)
            before = _read(h, _outputs(h.md))
            try:
                if kind == "step":
                    h.fmu.doStep(2 * H, value)
                else:
                    h.set({**GOOD[key], **({name: value} if kind == "input" else {})})
                    h.fmu.doStep(2 * H if kind == "input" else 0.0, H)
            except FMICallException as exc:
                result["status"] = exc.status
            errors = h.logged(ERROR)
            result["message"] = errors[-1] if errors else ""
            if kind == "parameter":
                result["logged_at_set"] = any(name in m and "refused" in m for m in errors)
                h.fmu.reset()
                h.initialize(GOOD[key])
                result["recovered"] = steps(h, key, 0, 4) == expected
            else:
                result["unchanged"] = _read(h, _outputs(h.md)) == before
                result["recovered"] = steps(h, key, 2, 2) == expected[2:]
        except Exception as exc:  # reported, the test fails on it
            result["exception"] = f"{type(exc).__name__}: {exc}"
        h.free()
        clean.free()
        print(json.dumps(result), flush=True)
    print("host finished", flush=True)


@pytest.fixture(scope="module")
def bad_input_results(plant_fmu: Path, controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    work = tmp_path_factory.mktemp("bad_input_host")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import test_compliance as t; "
            "t.bad_input_host({'plant': sys.argv[2], 'controller': sys.argv[3]}, sys.argv[4])")
    done = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), str(plant_fmu),
                           str(controller_fmu), str(work)], capture_output=True, text=True, timeout=300,
                          check=False, cwd=work)
    lines = done.stdout.strip().splitlines()
    return {"returncode": done.returncode, "stderr": done.stderr, "last": lines[-1] if lines else "",
            "cases": {r["id"]: r for r in map(json.loads, lines[:-1])}}


def test_bad_input_table_covers_both_fmus_and_the_host_survives(bad_input_results: dict) -> None:
    assert len(BAD_INPUT) >= 30 and {c[0] for c in BAD_INPUT} == set(KEYS)
    assert bad_input_results["returncode"] == 0, bad_input_results["stderr"][-3000:]
    assert bad_input_results["last"] == "host finished"
    assert set(bad_input_results["cases"]) == {_case_id(c) for c in BAD_INPUT}


@pytest.mark.parametrize("bad", BAD_INPUT, ids=_case_id)
def test_bad_input_is_refused_named_and_survivable(bad_input_results: dict, bad: tuple) -> None:
    _, kind, name, _ = bad
    r = bad_input_results["cases"][_case_id(bad)]
    assert "exception" not in r, r
    assert r["status"] == ERROR, r  # refused with fmi2Error (not Discard: a shorter step would not help)
    assert (name if kind != "step" else "communication step size") in r["message"], r
    if kind == "parameter":
        assert r["logged_at_set"], r  # at once, when it was set
        assert r["set_status"] == ERROR and r["exit_status"] == ERROR, r  # the set, and the initialization
    else:
        assert r["unchanged"], r  # the refused step changed nothing
    assert r["recovered"], r  # and the FMU runs on (the next good step, or after fmi2Reset)


# ---- cross-check artifacts -----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cross_check_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("xc")
    assert main(["build-fmus", "--out", str(out / "fmus"), "--cross-check", str(out / "xc")]) == 0
    return out / "xc"


@pytest.mark.parametrize("model", ["PumaPlant", "NmtfController"])
def test_cross_check_files_follow_the_rules(cross_check_dir: Path, model: str) -> None:
    folder = crosscheck.model_dir(cross_check_dir, model)
    files = {p.name for p in folder.iterdir()}
    assert files == {f"{model}{s}" for s in (".fmu", "_in.csv", "_ref.csv", "_ref.opt")}
    md = read_model_description(str(folder / f"{model}.fmu"))
    kinds = {v.name: v.causality for v in md.modelVariables}
    for suffix in ("_in.csv", "_ref.csv"):
        path = folder / f"{model}{suffix}"
        assert path.stat().st_size < 1_000_000
        lines = path.read_text().splitlines()
        header = lines[0].split(",")
        assert all(h.startswith('"') and h.endswith('"') for h in header) and header[0] == '"time"'
        names = [h.strip('"') for h in header[1:]]
        assert all(n in kinds for n in names)
        assert float(lines[1].split(",")[0]) == 0.0  # no units line: data from line 2
        data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        assert data.shape[1] == len(header) and np.all(np.diff(data[:, 0]) > 0)
        if suffix == "_in.csv":
            assert sorted(names) == sorted(n for n, c in kinds.items() if c == "input")
        else:
            assert len(names) <= 10 and all(kinds[n] == "output" for n in names)
    opt = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    assert (opt["StartTime"], opt["StopTime"], opt["StepSize"]) == (0.0, crosscheck.STOP_TIME, crosscheck.STEP_SIZE)
    ref = read_csv(str(folder / f"{model}_ref.csv"))
    assert ref["time"][0] == opt["StartTime"] and ref["time"][-1] == opt["StopTime"]
    assert validate_test_fmu(str(folder)) == []  # fmpy's checker of exported cross-check FMUs


def test_fmpy_s_vendor_repository_validator_validates_both_fmus(cross_check_dir: Path) -> None:
    """Issue 31: laid out as XC/<Model>/ the validator found nothing to check ("Validated 0 FMUs")."""
    done = subprocess.run([sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(cross_check_dir)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "0 problems found" in done.stdout and "Validated 2 FMUs" in done.stdout, done.stdout
    assert crosscheck.model_dir(cross_check_dir, "PumaPlant").parts[-7:-2] == (
        "fmus", "2.0", "cs", "linux64", "puma-nmtf")


@pytest.mark.parametrize("model", ["PumaPlant", "NmtfController"])
def test_replaying_the_input_file_reproduces_the_reference(cross_check_dir: Path, model: str) -> None:
    folder = crosscheck.model_dir(cross_check_dir, model)
    opt = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    ref = read_csv(str(folder / f"{model}_ref.csv"))
    names = list(ref.dtype.names[1:])
    result = simulate_fmu(str(folder / f"{model}.fmu"), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                          output_interval=opt["StepSize"], relative_tolerance=opt["RelTol"],
                          input=read_csv(str(folder / f"{model}_in.csv")), output=names)
    assert np.array_equal(result["time"], ref["time"])
    for n in names:
        assert np.array_equal(result[n].astype(float), ref[n]), n


def test_the_references_are_the_models_own_numbers(cross_check_dir: Path) -> None:
    """The plant reference is puma_plant.dynamics; the controller's is the in-process loop's torque, shifted."""
    inp = read_csv(str(crosscheck.model_dir(cross_check_dir, "PumaPlant") / "PumaPlant_in.csv"))
    ref = read_csv(str(crosscheck.model_dir(cross_check_dir, "PumaPlant") / "PumaPlant_ref.csv"))
    arm = dynamics.ArmModel.from_params(P)
    x = (*P.start, 0.0, 0.0, 0.0)
    t = list(ref["time"])
    for k in range(len(t) - 1):
        u = tuple(min(max(float(inp[f"u[{j}]"][k]), -m), m) for j, m in zip((1, 2, 3), P.u_max, strict=True))
        x, _ = dynamics.clamp_to_range(dynamics.integrate(arm, x, u, t[k + 1] - t[k], 1e-3), P.q_min, P.q_max)
        assert [ref[n][k + 1] for n in PLANT_Y] == list(x), k
    ctrl = read_csv(str(crosscheck.model_dir(cross_check_dir, "NmtfController") / "NmtfController_ref.csv"))
    q0 = P.start
    qf = P.target
    rec = run_inprocess(P, P, nmtf.default_config(P, qf, H), q0, (0.0, 0.0, 0.0), crosscheck.STOP_TIME)
    got = np.column_stack([ctrl[n] for n in CTRL_U])
    np.testing.assert_array_equal(got[1:], rec.u[:-1])
    np.testing.assert_array_equal(got[0], dynamics.gravity(arm, q0))
