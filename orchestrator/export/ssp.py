"""The whole closed loop in one file: an SSP 1.0 archive (``.ssp``) that other co-simulation tools can run.

The archive holds ``SystemStructure.ssd`` and both FMUs under ``resources/``. The SSD declares

- the components ``plant`` (``resources/PumaPlant.fmu``) and ``controller`` (``resources/NmtfController.fmu``),
  each with a connector (kind, type, unit) for every input, output and parameter of its FMU;
- the connections ``plant.q[j] -> controller.q[j]``, ``plant.qd[j] -> controller.qd[j]`` and
  ``controller.u[j] -> plant.u[j]``;
- one inline parameter set per component: ``orchestrator.mapping.plant_parameters`` and
  ``controller_parameters`` (the scenario), and for the controller the PI gains and hand-off box designed
  by ``orchestrator.design.design_for_scenario`` for the loop libcosim runs (``jacobi``); without the design
  the gains are left unset and the controller FMU derives its default gains at initialization;
- the units of both FMUs, and a ``DefaultExperiment`` (0 to the scenario's end time) with the Open Simulation
  Platform annotation ``osp:FixedStepAlgorithm baseStepSize`` = the controller's sample period (divided by
  ``plant_steps_per_sample``; the controller then gets an ``osp:StepSizeHint`` of one sample period), so that
  libcosim runs it as it is.

A parallel fixed-step master (libcosim) steps both FMUs over the same interval, which is the orchestrator's
``jacobi`` coupling: the plant holds the torque of the previous sample. libcosim propagates the plant's
initial outputs to the controller's inputs before initialization ends, as ``orchestrator.cosim.master`` does.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, register_namespace, tostring

from fmpy import read_model_description
from nmtf_controller import nmtf

from ..design import design_for_scenario
from ..mapping import controller_parameters, plant_parameters
from ..scenario import Scenario
from .build import cached_fmus, fmu_filename

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION = "com.opensimulationplatform"
COMPONENTS = tuple((key, fmu_filename(key)) for key in ("plant", "controller"))
CONNECTIONS = (
    *((("plant", f"q[{j}]"), ("controller", f"q[{j}]")) for j in (1, 2, 3)),
    *((("plant", f"qd[{j}]"), ("controller", f"qd[{j}]")) for j in (1, 2, 3)),
    *((("controller", f"u[{j}]"), ("plant", f"u[{j}]")) for j in (1, 2, 3)),
)
_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")

for _prefix, _uri in NS.items():
    register_namespace(_prefix, _uri)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def as_jacobi(s: Scenario) -> Scenario:
    """The scenario as libcosim runs it: both FMUs stepped in parallel (the torque one sample late)."""
    return replace(s, run=replace(s.run, coupling="jacobi"))


def loop_parameters(s: Scenario, design: bool = True) -> tuple[dict[str, float], dict[str, float | int | bool]]:
    """The plant's and the controller's parameter bindings for scenario ``s``.

    ``design`` adds the PI gains and hand-off box of ``orchestrator.design.design_for_scenario`` for the
    jacobi loop (what a parallel master runs); ``ValueError`` with the design's verdict if there is none.
    """
    jacobi = as_jacobi(s)
    controller = controller_parameters(jacobi)
    if design:
        d = design_for_scenario(jacobi)
        if not d.ok:
            raise ValueError(f"{s.name}: {d.verdict()} (export without the design to let the FMU derive its "
                             "default gains)")
        controller.update(controller_parameters(jacobi, d.gains, (d.b_p, d.b_v)))
    return plant_parameters(s), controller


def export_ssp(s: Scenario, out: Path, fmus: Mapping[str, Path] | None = None, design: bool = True,
               gains: nmtf.PIGains | None = None) -> Path:
    """Write the closed loop of scenario ``s`` as an SSP 1.0 archive at ``out``; return ``out``.

    ``fmus`` (``{"plant": ..., "controller": ...}``) are packed as they are; None: ``cached_fmus()``. ``design``:
    bind the designed PI gains and box (:func:`loop_parameters`); ``gains``, if given, are bound instead
    of any design. Neither: the controller FMU derives its default gains at initialization, as in ``nmtf run``.
    """
    if s.is_study:
        raise ValueError(f"{s.name} is a sweep: export one point of it (a scenario without [sweep] or [random])")
    if s.disturbance.joint:
        raise ValueError(f"{s.name} has a [disturbance], which our master feeds into the plant's tau_ext: an SSP "
                         "archive has no master of ours to do it (connect a signal to tau_ext in your tool instead), "
                         "so it is not exported; remove the [disturbance] table to export the rest")
    if s.run.initial_inputs != "propagate":
        raise ValueError(f"{s.name} sets run.initial_inputs = {s.run.initial_inputs!r}, a behaviour of the host, not "
                         "of the system: the host that runs the archive decides it; remove the key to export")
    out = Path(out)
    if out.suffix != ".ssp":
        raise ValueError(f"an SSP archive must end in .ssp, got {out.name}")
    fmus = dict(fmus) if fmus else cached_fmus()
    paths = {"plant": Path(fmus["plant"]), "controller": Path(fmus["controller"])}
    plant, controller = loop_parameters(s, design and gains is None)
    if gains is not None:
        controller.update(controller_parameters(as_jacobi(s), gains))
    ssd = system_structure(s, paths, {"plant": plant, "controller": controller})
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for key, name in COMPONENTS:
            zf.write(paths[key], f"resources/{name}")
    return out


def system_structure(s: Scenario, fmus: Mapping[str, Path],
                     params: Mapping[str, Mapping[str, float | int | bool]]) -> bytes:
    """The ``SystemStructure.ssd`` document (UTF-8 bytes) for scenario ``s``, the FMU files ``fmus`` and the
    parameter bindings ``params`` (``{"plant": {...}, "controller": {...}}``)."""
    mds = {key: read_model_description(str(fmus[key])) for key, _ in COMPONENTS}
    plant_steps = s.run.plant_steps_per_sample
    root = Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": s.name,
                                                               "generationTool": "puma-nmtf"})
    system = SubElement(root, _q("ssd", "System"), {"name": "loop", "description": s.description or s.name})
    elements = SubElement(system, _q("ssd", "Elements"))
    for key, name in COMPONENTS:
        hint = s.controller.sample_period if key == "controller" and plant_steps > 1 else None
        _component(elements, key, f"resources/{name}", mds[key], params[key], hint)
    connections = SubElement(system, _q("ssd", "Connections"))
    for (a, a_con), (b, b_con) in CONNECTIONS:
        SubElement(connections, _q("ssd", "Connection"), {"startElement": a, "startConnector": a_con,
                                                          "endElement": b, "endConnector": b_con})
    _units(root, mds.values())
    experiment = SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0",
                                                                   "stopTime": repr(float(s.run.end_time))})
    annotations = SubElement(experiment, _q("ssd", "Annotations"))
    annotation = SubElement(annotations, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
    algorithm = SubElement(annotation, _q("osp", "Algorithm"))
    SubElement(algorithm, _q("osp", "FixedStepAlgorithm"),
               {"baseStepSize": repr(s.controller.sample_period / plant_steps)})
    indent(root)
    return tostring(root, encoding="UTF-8", xml_declaration=True)


def _component(parent: Element, name: str, source: str, md, values: Mapping[str, float | int | bool],
               step_hint: float | None) -> None:
    variables = {v.name: v for v in md.modelVariables}
    unknown = sorted(set(values) - set(variables))
    if unknown:
        raise ValueError(f"{source} has no variable {', '.join(unknown)}")
    comp = SubElement(parent, _q("ssd", "Component"), {"name": name, "source": source,
                                                        "type": "application/x-fmu-sharedlibrary"})
    connectors = SubElement(comp, _q("ssd", "Connectors"))
    for v in md.modelVariables:
        if v.causality in _KINDS:
            con = SubElement(connectors, _q("ssd", "Connector"), {"name": v.name, "kind": _KINDS[v.causality]})
            SubElement(con, _q("ssc", v.type), {"unit": v.unit} if v.type == "Real" and v.unit else {})
    bindings = SubElement(comp, _q("ssd", "ParameterBindings"))
    binding = SubElement(bindings, _q("ssd", "ParameterBinding"))
    values_node = SubElement(binding, _q("ssd", "ParameterValues"))
    pset = SubElement(values_node, _q("ssv", "ParameterSet"), {"version": "1.0", "name": "scenario"})
    plist = SubElement(pset, _q("ssv", "Parameters"))
    for pname, value in values.items():
        v = variables[pname]
        p = SubElement(plist, _q("ssv", "Parameter"), {"name": pname})
        SubElement(p, _q("ssv", v.type), _value(v, value))
    if step_hint is not None:
        annotations = SubElement(comp, _q("ssd", "Annotations"))
        annotation = SubElement(annotations, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
        SubElement(annotation, _q("osp", "StepSizeHint"), {"value": repr(float(step_hint))})


def _value(v, value: float | int | bool) -> dict[str, str]:
    if v.type == "Real":
        attrib = {"value": repr(float(value))}
        if v.unit:
            attrib["unit"] = v.unit
        return attrib
    if v.type == "Integer":
        return {"value": str(int(value))}
    if v.type == "Boolean":
        return {"value": "true" if value else "false"}
    raise ValueError(f"{v.name}: cannot bind a {v.type} parameter")


def _units(root: Element, mds) -> None:
    seen: dict[str, dict[str, str]] = {}
    for md in mds:
        for unit in md.unitDefinitions:
            base = unit.baseUnit
            attrib = {k: str(getattr(base, k)) for k in _BASE_UNITS
                      if base is not None and getattr(base, k, None) not in (None, 0, 0.0)
                      and not (k == "factor" and getattr(base, k) == 1.0)}
            if seen.setdefault(unit.name, attrib) != attrib:
                raise ValueError(f"unit {unit.name!r} is defined differently by the two FMUs")
    units = SubElement(root, _q("ssd", "Units"))
    for name in sorted(seen):
        node = SubElement(units, _q("ssc", "Unit"), {"name": name})
        SubElement(node, _q("ssc", "BaseUnit"), seen[name])
