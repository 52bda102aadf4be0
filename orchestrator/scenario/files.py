"""Scenario files: the shipped ones (``orchestrator/scenarios/*.toml``) or a path, ``name@lambda``, and
``--set key=value`` overrides, loaded through :mod:`.schema`."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from .model import Scenario, ScenarioError
from .schema import SCHEMA, parse, shown


def shipped_dir():
    return resources.files("orchestrator") / "scenarios"


def shipped() -> dict[str, str]:
    """Name -> description of the scenarios shipped with the package."""
    out = {}
    for entry in sorted(shipped_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            s = load(entry.name[: -len(".toml")])
            out[s.name] = s.description
    return out


def load(name_or_path: str | Path, sets: Sequence[str] = (), force: bool = False) -> Scenario:
    """A scenario: shipped (by name) or a TOML file (by path), every key checked by name, type and range.

    Parameters
    ----------
    name_or_path : str or Path
        A shipped scenario's name (``case-ii``, see :func:`shipped`) or the path of a ``.toml`` file, optionally
        followed by ``@LAM``: lambda (N m) overridden (``case-ii@500``).
    sets : sequence of str
        ``key=value`` overrides with the file's dotted keys and units (``plant.payload_mass=2.25``,
        ``move.q_target_deg=[0, -60, 200]``, ``controller.variant=paper``), checked like the file's own keys;
        a value is read as TOML, or as a string where it is not TOML.
    force : bool
        Accept a run longer than the run-length limits (``MAX_SAMPLES`` samples, ``MAX_SUBSTEPS`` plant substeps);
        every other check applies.

    Returns
    -------
    Scenario
        Frozen; angles in radians (the file's are in degrees), everything SI.

    Raises
    ------
    ScenarioError
        An unknown name, a missing or unreadable file, invalid TOML, or a key that is unknown, of the wrong
        type or out of range; the message names the file and the key.
    """
    name, lam = split_lambda(str(name_or_path))
    raw, where = _read_raw(name)
    changes = [*([f"controller.lam={lam:g}"] if lam is not None else []), *sets]
    for item in changes:
        _apply_set(raw, item, where)
    if changes:
        where = f"{where} with {', '.join(changes)}"
        raw["description"] = f"{raw.get('description', '')}; here with {', '.join(changes)}"
    return parse(raw, where, force)


def split_lambda(arg: str) -> tuple[str, float | None]:
    """``NAME@LAM`` -> (NAME, LAM); anything else -> (arg, None)."""
    head, sep, tail = arg.rpartition("@")
    if not sep or not head:
        return arg, None
    try:
        lam = float(tail)
    except ValueError:
        return arg, None
    if not (math.isfinite(lam) and lam > 0):
        raise ScenarioError(f"{arg}: lambda must be a finite number > 0 N m, got {shown(tail)}")
    return head, lam


def _read_raw(name_or_path: str | Path) -> tuple[dict, str]:
    path = Path(name_or_path)
    shipped_entry = shipped_dir() / f"{name_or_path}.toml"
    if path.suffix == ".toml" or path.is_file() or (path.exists() and not shipped_entry.is_file()):
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file" + (" (a folder)" if path.is_dir() else ""))
        text, where = path.read_bytes(), str(path)
    else:  # a shipped name, even where a folder of that name is here (nmtf sweep NAME's own results folder)
        entry = shipped_entry
        if not entry.is_file():
            names = ", ".join(n[:-5] for n in sorted(e.name for e in shipped_dir().iterdir()) if n.endswith(".toml"))
            raise ScenarioError(f"unknown scenario {name_or_path!r} (shipped: {names})")
        text, where = entry.read_bytes(), f"{name_or_path}.toml"
    try:
        return tomllib.loads(text.decode("utf-8")), where
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: not a scenario: its TOML nests deeper than Python's parser can follow") \
            from None


def _apply_set(raw: dict, item: str, where: str) -> None:
    """One ``table.key=value`` into the parsed TOML (checked later, with the file's own keys)."""
    key, sep, text = item.partition("=")
    table, _, name = key.strip().partition(".")
    if not sep or not name or (table not in SCHEMA and table != "random"):
        raise ScenarioError(f"{where}: --set {item!r}: expected TABLE.KEY=VALUE with TABLE one of "
                            f"{', '.join(SCHEMA)}, random")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except RecursionError:
        raise ScenarioError(f"{where}: --set {shown(item)}: its value nests deeper than Python's parser can "
                            "follow") from None
    except tomllib.TOMLDecodeError:
        value = text.strip()  # a bare word: a string (controller.variant=paper)
    entry = raw.setdefault(table, {})
    if not isinstance(entry, dict):
        raise ScenarioError(f"{where}: {table} must be a table")
    entry[name] = value
