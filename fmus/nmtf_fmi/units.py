"""SI units our FMUs may declare, as FMI 2.0 ``UnitDefinitions`` (base-unit exponents and display units)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

_DEG = 180.0 / math.pi  # display value = factor * value


@dataclass(frozen=True)
class Unit:
    """One FMI unit: exponents of the SI base units, optional display units ``(name, factor)``, and the physical
    quantity a value in it is (Modelica's SI names; None for a pure number), which names its ``SimpleType``."""

    base: tuple[tuple[str, int], ...]
    display: tuple[tuple[str, float], ...] = ()
    quantity: str | None = None


# name -> definition. Names follow the FMI/Modelica convention ("N.m", "rad/s2").
UNITS: dict[str, Unit] = {
    "1": Unit(()),
    "s": Unit((("s", 1),), quantity="Time"),
    "m": Unit((("m", 1),), quantity="Length"),
    "kg": Unit((("kg", 1),), quantity="Mass"),
    "kg.m2": Unit((("kg", 1), ("m", 2)), quantity="MomentOfInertia"),
    "rad": Unit((("rad", 1),), (("deg", _DEG),), quantity="Angle"),
    "rad/s": Unit((("rad", 1), ("s", -1)), (("deg/s", _DEG),), quantity="AngularVelocity"),
    "rad/s2": Unit((("rad", 1), ("s", -2)), (("deg/s2", _DEG),), quantity="AngularAcceleration"),
    "N.m": Unit((("kg", 1), ("m", 2), ("s", -2)), quantity="Torque"),
    "J": Unit((("kg", 1), ("m", 2), ("s", -2)), quantity="Energy"),
    "W": Unit((("kg", 1), ("m", 2), ("s", -3)), quantity="Power"),
    "N.m.s": Unit((("kg", 1), ("m", 2), ("s", -1)), quantity="AngularImpulse"),  # a cost: torque over time
    "Hz": Unit((("s", -1),), quantity="Frequency"),
    "N.m.s/rad": Unit((("kg", 1), ("m", 2), ("s", -1), ("rad", -1)), quantity="RotationalDampingConstant"),
    "N.m/rad": Unit((("kg", 1), ("m", 2), ("s", -2), ("rad", -1)), quantity="RotationalSpringConstant"),
    "N.m/(rad.s)": Unit((("kg", 1), ("m", 2), ("s", -3), ("rad", -1)), quantity="RotationalIntegralGain"),
}


def check_unit(name: str, display: str | None = None) -> None:
    """Raise ``ValueError`` unless ``name`` (and ``display``, if given) are defined here."""
    if name not in UNITS:
        raise ValueError(f"unit {name!r} is not defined in nmtf_fmi.units.UNITS (known: {', '.join(UNITS)})")
    if display is not None and display not in dict(UNITS[name].display):
        raise ValueError(f"display unit {display!r} is not defined for unit {name!r}")


def type_definitions(units: set[tuple[str, str | None]]) -> Element | None:
    """The ``TypeDefinitions`` element: one Real ``SimpleType`` per (unit, display unit) in ``units`` whose unit is
    a quantity, named after it (``Angle``; ``Angle.deg`` where the same unit also appears with no display unit),
    sorted by name; None if there is none."""
    root = Element("TypeDefinitions")
    for name, unit, display in sorted((type_name(u, d, units), u, d) for u, d in units if UNITS[u].quantity):
        attrib = {"quantity": UNITS[unit].quantity, "unit": unit}
        if display is not None:
            attrib["displayUnit"] = display
        SubElement(SubElement(root, "SimpleType", name=name), "Real", attrib)
    return root if len(root) else None


def type_name(unit: str, display: str | None, units: set[tuple[str, str | None]]) -> str | None:
    """The SimpleType of a Real in ``unit`` shown in ``display`` (None for a pure number)."""
    quantity = UNITS[unit].quantity
    if quantity is None:
        return None
    shared = sum(1 for u, _ in units if u == unit) > 1
    return f"{quantity}.{display or unit}" if shared else quantity


def unit_definitions(names: set[str]) -> Element:
    """The ``UnitDefinitions`` element for the units in ``names``, sorted by name."""
    root = Element("UnitDefinitions")
    for name in sorted(names):
        check_unit(name)
        unit = UNITS[name]
        node = SubElement(root, "Unit", name=name)
        SubElement(node, "BaseUnit", {k: str(e) for k, e in unit.base})
        for display, factor in unit.display:
            SubElement(node, "DisplayUnit", name=display, factor=repr(factor))
    return root
