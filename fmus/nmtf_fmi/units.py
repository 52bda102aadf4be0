"""SI units our FMUs may declare, as FMI 2.0 ``UnitDefinitions`` (base-unit exponents and display units)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

_DEG = 180.0 / math.pi  # display value = factor * value


@dataclass(frozen=True)
class Unit:
    """One FMI unit: exponents of the SI base units and optional display units ``(name, factor)``."""

    base: tuple[tuple[str, int], ...]
    display: tuple[tuple[str, float], ...] = ()


# name -> definition. Names follow the FMI/Modelica convention ("N.m", "rad/s2").
UNITS: dict[str, Unit] = {
    "1": Unit(()),
    "s": Unit((("s", 1),)),
    "m": Unit((("m", 1),)),
    "kg": Unit((("kg", 1),)),
    "kg.m2": Unit((("kg", 1), ("m", 2))),
    "rad": Unit((("rad", 1),), (("deg", _DEG),)),
    "rad/s": Unit((("rad", 1), ("s", -1)), (("deg/s", _DEG),)),
    "rad/s2": Unit((("rad", 1), ("s", -2)), (("deg/s2", _DEG),)),
    "N.m": Unit((("kg", 1), ("m", 2), ("s", -2))),
    "J": Unit((("kg", 1), ("m", 2), ("s", -2))),
    "W": Unit((("kg", 1), ("m", 2), ("s", -3))),
    "N.m.s": Unit((("kg", 1), ("m", 2), ("s", -1))),  # a cost integral of torque over time
    "Hz": Unit((("s", -1),)),
    "N.m.s/rad": Unit((("kg", 1), ("m", 2), ("s", -1), ("rad", -1))),
    "N.m/rad": Unit((("kg", 1), ("m", 2), ("s", -2), ("rad", -1))),
    "N.m/(rad.s)": Unit((("kg", 1), ("m", 2), ("s", -3), ("rad", -1))),
}


def check_unit(name: str, display: str | None = None) -> None:
    """Raise ``ValueError`` unless ``name`` (and ``display``, if given) are defined here."""
    if name not in UNITS:
        raise ValueError(f"unit {name!r} is not defined in nmtf_fmi.units.UNITS (known: {', '.join(UNITS)})")
    if display is not None and display not in dict(UNITS[name].display):
        raise ValueError(f"display unit {display!r} is not defined for unit {name!r}")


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
