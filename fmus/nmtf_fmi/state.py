"""FMU state as an immutable byte string: exact floats, tuples stay tuples, and no code runs on load.

The state is pickled (protocol 5: floats bit for bit, including -0.0 and NaN) and unpickled with a
``find_class`` that only admits the classes a slave lists; plain containers (dict, list, tuple, set,
frozenset), numbers, strings, bytes, bool and None need no class lookup at all.
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Iterable
from typing import Any

FORMAT = "nmtf_fmi.state/1"


class StateError(ValueError):
    """A byte string that is not a state of this FMU class."""


class _Unpickler(pickle.Unpickler):
    def __init__(self, data: bytes, allowed: frozenset[tuple[str, str]]):
        super().__init__(io.BytesIO(data))
        self._allowed = allowed

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._allowed:
            return super().find_class(module, name)
        raise StateError(f"FMU state refers to {module}.{name}, which is not an allowed state class")


def dump_state(owner: str, values: dict[str, Any]) -> bytes:
    """Serialize ``values`` (attribute name -> value) for FMU class ``owner``."""
    return pickle.dumps((FORMAT, owner, values), protocol=5)


def load_state(data: bytes, owner: str, names: Iterable[str], classes: Iterable[type] = ()) -> dict[str, Any]:
    """Inverse of :func:`dump_state`; checks the format, the owner and the exact set of attribute names."""
    allowed = frozenset((c.__module__, c.__qualname__) for c in classes)
    try:
        fmt, who, values = _Unpickler(bytes(data), allowed).load()
    except StateError:
        raise
    except Exception as exc:
        raise StateError(f"not an FMU state ({type(exc).__name__}: {exc})") from exc
    if fmt != FORMAT or who != owner or not isinstance(values, dict):
        raise StateError(f"state was written by {who!r} in format {fmt!r}, expected {owner!r} in {FORMAT!r}")
    expected = set(names)
    if set(values) != expected:
        missing, extra = sorted(expected - set(values)), sorted(set(values) - expected)
        raise StateError(f"state attributes do not match this FMU: missing {missing}, unexpected {extra}")
    return values
