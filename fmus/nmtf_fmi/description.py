"""Complete the model description pythonfmu writes: units, bounds, ModelStructure dependencies, InitialUnknowns.

pythonfmu 0.7 writes no ``UnitDefinitions``, no ``unit``/``min``/``max``, ``Outputs`` without ``dependencies``
and no ``InitialUnknowns``; :func:`complete_model_description` adds them from the variable table so that
``fmpy.validation.validate_fmu`` finds nothing to report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from xml.etree.ElementTree import Element, SubElement

from .units import type_definitions, type_name, unit_definitions
from .variables import Causality, Initial, Scalar, Variable

# fmiModelDescription children in schema order (FMI 2.0, fmi2ModelDescription.xsd)
_SCHEMA_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
                 "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure")

# causality -> the causalities (and initial) a dependency may have
_KNOWN_AT_RUN_TIME = {Causality.input}
_KNOWN_AT_INIT = {Causality.input, Causality.parameter}


def complete_model_description(root: Element, scalars: Sequence[Scalar],
                               starts: Mapping[str, float] | None = None) -> Element:
    """Add units, bounds and the full ModelStructure to ``root`` (pythonfmu's ``to_xml()`` result), in place.

    ``starts`` (FMI name -> value) rewrites Real start values exactly (pythonfmu writes 16 digits, which do
    not always round-trip a double).
    """
    by_name = {s.name: s for s in scalars}
    table = {s.row.name: s.row for s in scalars}
    index = _annotate_variables(root, by_name, starts or {})
    insert_in_schema_order(root, unit_definitions({s.row.unit for s in scalars if s.row.unit}))
    typed = {(s.row.unit, s.row.display_unit) for s in scalars if s.row.type == "Real" and s.row.unit}
    types = type_definitions(typed)
    if types is not None:
        insert_in_schema_order(root, types)
        for sv in root.find("ModelVariables"):
            s = by_name[sv.get("name")]
            declared = type_name(s.row.unit, s.row.display_unit, typed) if s.row.type == "Real" else None
            if declared is not None:
                sv[0].set("declaredType", declared)
    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    root.append(_model_structure(scalars, table, index))
    return root


def _annotate_variables(root: Element, by_name: dict[str, Scalar], starts: Mapping[str, float]) -> dict[str, int]:
    """Put start/unit/displayUnit/min/max on each type element; return name -> 1-based ModelVariables index."""
    index: dict[str, int] = {}
    for i, sv in enumerate(root.find("ModelVariables"), start=1):
        name = sv.get("name")
        index[name] = i
        s = by_name[name]
        typed = sv[0]
        if "start" in typed.attrib and s.row.type == "Real" and name in starts:
            typed.set("start", repr(float(starts[name])))
        for attr, value in (("unit", s.row.unit), ("displayUnit", s.row.display_unit),
                            ("min", s.bound("min")), ("max", s.bound("max"))):
            if value is not None:
                typed.set(attr, _xml_number(value, s.row.type))
    return index


def insert_in_schema_order(root: Element, node: Element) -> None:
    """Insert ``node`` among ``root``'s children where the FMI 2.0 schema wants it."""
    rank = _SCHEMA_ORDER.index(node.tag)
    position = sum(1 for child in root if child.tag in _SCHEMA_ORDER[:rank])
    root.insert(position, node)


def _model_structure(scalars: Sequence[Scalar], table: dict[str, Variable], index: dict[str, int]) -> Element:
    by_name = {s.name: s for s in scalars}
    structure = Element("ModelStructure")
    outputs = [s for s in scalars if s.row.causality == Causality.output]
    if outputs:
        node = SubElement(structure, "Outputs")
        for s in outputs:
            deps = s.resolve(s.row.depends_on, table)
            _require(s, deps, by_name, _KNOWN_AT_RUN_TIME, "depends_on")
            _unknown(node, index[s.name], deps, index)
    initial = [s for s in scalars if _is_initial_unknown(s)]
    if initial:
        node = SubElement(structure, "InitialUnknowns")
        for s in sorted(initial, key=lambda s: index[s.name]):
            refs = s.row.initial_depends_on
            deps = None if refs is None else s.resolve(refs, table)
            if deps is not None:
                _require(s, deps, by_name, _KNOWN_AT_INIT, "initial_depends_on")
            _unknown(node, index[s.name], deps, index)
    return structure


def _is_initial_unknown(s: Scalar) -> bool:
    """FMI 2.0 section 2.2.8: outputs with initial approx/calculated and calculated parameters."""
    if s.row.causality == Causality.calculatedParameter:
        return True
    return s.row.causality == Causality.output and s.row.fmi_initial in (Initial.approx, Initial.calculated)


def _require(s: Scalar, deps: list[str], by_name: dict[str, Scalar], allowed: set[Causality], what: str) -> None:
    for dep in deps:
        c = by_name[dep].row.causality
        if c not in allowed:
            kinds = " or ".join(sorted(a.name for a in allowed))
            raise ValueError(f"{s.name}: {what} lists {dep} ({c.name}); only {kinds} variables may be listed")


def _unknown(parent: Element, idx: int, deps: list[str] | None, index: dict[str, int]) -> None:
    attrib = {"index": str(idx)}
    if deps is not None:
        attrib["dependencies"] = " ".join(str(i) for i in sorted({index[d] for d in deps}))
    SubElement(parent, "Unknown", attrib)


def _xml_number(value: str | float, kind: str) -> str:
    if isinstance(value, str):
        return value
    return str(int(value)) if kind == "Integer" else repr(float(value))
