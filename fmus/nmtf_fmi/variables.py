"""A declarative variable table: one row per (possibly indexed) FMI variable.

A row with ``size=n`` stands for the FMI scalars ``name[1]`` .. ``name[n]``. :func:`fmi_index` (and its
inverse in :func:`parse_fmi_name`) is the only place where the 0-based index used inside Python meets the
1-based index of FMI structured names.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from pythonfmu.enums import Fmi2Causality as Causality
from pythonfmu.enums import Fmi2Initial as Initial
from pythonfmu.enums import Fmi2Variability as Variability

from .units import check_unit

Bound = float | Sequence[float] | None
Check = Callable[[Any, int, Any], "str | None"]  # (slave, 0-based index, value) -> problem or None

__all__ = [
    "Bound",
    "Causality",
    "Check",
    "Initial",
    "Scalar",
    "Variability",
    "Variable",
    "bounds_problem",
    "expand",
    "fmi_index",
    "fmi_name",
    "parse_fmi_name",
]


def fmi_index(index: int) -> int:
    """The 1-based FMI index of 0-based element ``index``."""
    return index + 1


def fmi_name(base: str, index: int | None) -> str:
    """FMI name of element ``index`` (0-based) of ``base``: ``fmi_name("q", 0) == "q[1]"``; None: scalar."""
    return base if index is None else f"{base}[{fmi_index(index)}]"


def parse_fmi_name(name: str) -> tuple[str, int | None]:
    """Inverse of :func:`fmi_name`: ``"q[2]" -> ("q", 1)``, ``"payload.mass" -> ("payload.mass", None)``."""
    if name.endswith("]") and "[" in name:
        base, _, idx = name[:-1].rpartition("[")
        return base, int(idx) - fmi_index(0)
    return name, None


@dataclass(frozen=True)
class Variable:
    """One row of an FMU's variable table.

    Storage is either ``attr`` (an instance attribute: a float for scalars; for indexed rows a sequence,
    element ``offset + i``, which must be a list if the row can be set) or ``get`` (a computed value,
    ``get(slave, i)``). Inputs and parameters must use ``attr``. Declared ``min``/``max`` go into the model
    description and are enforced when a parameter is set, together with ``check`` (returns a problem text,
    e.g. ``"must be > 0"``, or None).

    ``depends_on`` lists the inputs an output depends on directly (run-time ``ModelStructure/Outputs``);
    ``()`` declares no direct feedthrough. ``initial_depends_on`` lists the inputs/parameters an output
    depends on at initialization (``InitialUnknowns``); None omits the attribute (depends on all). In both,
    ``"x"`` means every element of row ``x`` and ``"x[j]"`` the element with this element's index.
    """

    name: str
    causality: Causality
    variability: Variability
    description: str  # may contain "{j}": the 1-based index
    unit: str | None = None  # required for Real
    size: int | None = None
    attr: str | None = None
    offset: int = 0
    get: Callable[[Any, int], Any] | None = None
    initial: Initial | None = None
    start: Any = None  # written into ``attr`` at registration; None: keep the attribute's value
    type: str = "Real"
    display_unit: str | None = None
    min: Bound = None
    max: Bound = None
    finite: bool = True  # parameters must be finite
    check: Check | None = None
    on_set: Callable[[Any], None] | None = None  # called after an accepted set
    depends_on: tuple[str, ...] = ()
    initial_depends_on: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if (self.attr is None) == (self.get is None):
            raise ValueError(f"{self.name}: give exactly one of attr= or get=")
        if self.causality in (Causality.input, Causality.parameter) and self.attr is None:
            raise ValueError(f"{self.name}: inputs and parameters need attr= (they are stored, not computed)")
        if self.type == "Real":
            if self.unit is None:
                raise ValueError(f"{self.name}: every Real needs a unit")
            check_unit(self.unit, self.display_unit)
        if not self.description:
            raise ValueError(f"{self.name}: every variable needs a description")

    @property
    def fmi_initial(self) -> Initial | None:
        """``initial`` as written to the model description: explicit, or the FMI default for the causality."""
        if self.initial is not None or self.causality == Causality.input:
            return self.initial
        if self.causality == Causality.parameter:
            return Initial.exact
        return Initial.calculated

    def indices(self) -> range | tuple[None]:
        """0-based element indices, or ``(None,)`` for a scalar."""
        return (None,) if self.size is None else range(self.size)


@dataclass(frozen=True)
class Scalar:
    """One FMI scalar variable expanded from a :class:`Variable` row."""

    name: str
    row: Variable
    index: int | None  # 0-based; None for a scalar row

    @property
    def position(self) -> int:
        """0-based element index used for ``attr``/``get``/bounds (0 for a scalar row)."""
        return 0 if self.index is None else self.index

    @property
    def element(self) -> int | None:
        """Index of this scalar in the row's ``attr`` sequence (``offset`` + index); None for a scalar row."""
        return None if self.index is None else self.row.offset + self.index

    @property
    def description(self) -> str:
        return self.row.description.format(j=fmi_index(self.position))

    def bound(self, which: str) -> float | None:
        """Declared ``min`` or ``max`` of this element, or None."""
        b = getattr(self.row, which)
        if b is None or isinstance(b, int | float):
            return b
        return float(b[self.position])

    def resolve(self, refs: Sequence[str], table: dict[str, Variable]) -> list[str]:
        """Expand dependency references (``"x"``, ``"x[j]"``, ``"x[2]"``) into FMI scalar names."""
        names: list[str] = []
        for ref in refs:
            if ref.endswith("[j]"):
                base = ref[:-3]
                _row(table, base, self.name)
                names.append(fmi_name(base, self.position))
                continue
            base, idx = parse_fmi_name(ref)
            row = _row(table, base, self.name)
            names.extend([fmi_name(base, idx)] if idx is not None else [fmi_name(base, i) for i in row.indices()])
        return names


def _row(table: dict[str, Variable], base: str, user: str) -> Variable:
    if base not in table:
        raise ValueError(f"{user}: dependency {base!r} is not a variable of this FMU")
    return table[base]


def expand(rows: Sequence[Variable]) -> Iterator[Scalar]:
    """All FMI scalars of a table, in table order (which is value-reference order)."""
    for row in rows:
        for i in row.indices():
            yield Scalar(fmi_name(row.name, i), row, i)


INT32 = (-(2 ** 31), 2 ** 31 - 1)  # what an FMI 2.0 Integer holds (fmi2Integer is a C int)


def declared_problem(s: Scalar, value: Any) -> str | None:
    """Why ``value`` is not a value parameter ``s`` declares: of its type (an Integer within 32 bits, a Boolean,
    a finite Real) and within its ``min``/``max``; None where it is. What a host, or a scenario checked before a
    run, can know without the FMU (its ``check`` rules may refuse more)."""
    row = s.row
    if row.type == "Boolean":
        return None if isinstance(value, bool) else "must be true or false"
    if row.type == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            return "must be an integer"
        lo, hi = s.bound("min"), s.bound("max")
        if not INT32[0] <= value <= INT32[1]:
            return f"must fit in an FMI Integer, {INT32[0]}..{INT32[1]} (a host would cut it to 32 bits)"
        if lo is not None and value < lo:
            return f"must be >= {lo!r}"
        if hi is not None and value > hi:
            return f"must be <= {hi!r}"
        return None
    return bounds_problem(s, value)


def bounds_problem(s: Scalar, value: Any) -> str | None:
    """Why ``value`` is outside what parameter ``s`` declares (finite, ``min``/``max``), or None."""
    row = s.row
    if row.type != "Real":
        return None
    if row.finite and not math.isfinite(value):
        return "must be finite"
    lo, hi = s.bound("min"), s.bound("max")
    unit = "" if row.unit in (None, "1") else f" {row.unit}"
    if lo is not None and not value >= lo:
        return f"must be >= {lo!r}{unit}"
    if hi is not None and not value <= hi:
        return f"must be <= {hi!r}{unit}"
    return None
