"""Scenarios as data: a frozen Scenario loaded from TOML, every key checked by name, type and range.

Angles are in degrees at this edge and converted to radians here; everything past this module is SI.
A scenario may carry a ``[sweep]`` table mapping dotted keys (``controller.lam``) to lists of values: the
sweep runs every combination.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from nmtf_controller import switching
from nmtf_controller.pi_loop import COUPLINGS
from puma_plant.params import load_puma600

Vec3 = tuple[float, float, float]
_ARM = load_puma600()  # the defaults below that are model numbers come from puma600.toml
RECORDS = ("loop", "all")  # run.record: what the master records every sample
VARIANTS = switching.VARIANTS
LAWS = ("nmtf", "nmtf+")  # controller.law: the paper's law, or the re-planned coupled optimum (law 0 / 1 of the FMU)


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Move:
    q0: Vec3  # rad
    q_target: Vec3  # rad
    qd0: Vec3 = (0.0, 0.0, 0.0)  # rad/s


@dataclass(frozen=True)
class ControllerSettings:
    lam: float = 100.0  # N m
    eta: float = 0.5
    sample_period: float = 1e-3  # s
    sync: bool = True
    sync_every: int = 0
    variant: str = "stated"
    b_p: Vec3 | None = None  # rad; None: the controller's default
    b_v: Vec3 | None = None  # rad/s
    model_payload_mass: float = 0.0  # kg: what the controller believes
    model_payload_offset: float = _ARM.payload.offset  # m
    law: str = "nmtf"  # or "nmtf+"
    replan_period: float = 0.02  # s, NMTF+ only
    plan_starts: int = 1  # NMTF+ only: starts of the first plan
    plan_max_iter: int = 15  # NMTF+ only: a re-plan's iteration budget
    estimate_payload: bool = True  # NMTF+ only


@dataclass(frozen=True)
class PlantSettings:
    payload_mass: float = 0.0  # kg: what the arm really carries
    payload_offset: float = _ARM.payload.offset  # m
    max_step: float = 1e-3  # s, the integrator's largest internal step


@dataclass(frozen=True)
class RunSettings:
    end_time: float = 1.0  # s
    coupling: str = "gauss-seidel"
    plant_steps_per_sample: int = 1
    rest_hold: float = 0.0  # s; > 0: stop once at rest for this long
    record: str = "loop"  # "loop": the connected signals, mode and sync; "all": every output of both FMUs


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    move: Move
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = PlantSettings()
    run: RunSettings = RunSettings()
    sweep: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    source: str = ""

    def points(self) -> list[tuple[dict[str, Any], Scenario]]:
        """Every combination of the sweep values as (assignment, scenario without sweep); [self] if none."""
        base = replace(self, sweep={})
        if not self.sweep:
            return [({}, base)]
        keys = list(self.sweep)
        out = []
        for combo in itertools.product(*(self.sweep[k] for k in keys)):
            assignment = dict(zip(keys, combo, strict=True))
            out.append((assignment, _assign(base, assignment)))
        return out


def point_label(assignment: dict[str, Any]) -> str:
    """A sweep point's settings as one line: ``controller.lam=100, plant.payload_mass=2.25`` ("" for none)."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in assignment.items())


# ---- schema: key -> (type, check) per table; degrees converted on load ----

def _positive(v: float) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _unit_interval(v: float) -> str | None:
    return None if 0 <= v <= 1 else "must be in [0, 1]"


def _one_of(options: tuple[str, ...]):
    return lambda v: None if v in options else f"must be one of {', '.join(options)}"


_VEC = "vec3"
_SCHEMA: dict[str, dict[str, tuple[Any, Any]]] = {
    "move": {"q0_deg": (_VEC, None), "q_target_deg": (_VEC, None), "qd0_deg_s": (_VEC, None)},
    "controller": {
        "lam": (float, _positive),
        "eta": (float, _unit_interval),
        "sample_period": (float, _positive),
        "sync": (bool, None),
        "sync_every": (int, _non_negative),
        "variant": (str, _one_of(VARIANTS)),
        "b_p_deg": (_VEC, lambda v: None if all(x > 0 for x in v) else "must be > 0"),
        "b_v_deg_s": (_VEC, lambda v: None if all(x > 0 for x in v) else "must be > 0"),
        "model_payload_mass": (float, _non_negative),
        "model_payload_offset": (float, None),
        "law": (str, _one_of(LAWS)),
        "replan_period": (float, _positive),
        "plan_starts": (int, lambda v: None if 1 <= v <= 3 else "must be in 1..3"),
        "plan_max_iter": (int, lambda v: None if v >= 1 else "must be >= 1"),
        "estimate_payload": (bool, None),
    },
    "plant": {"payload_mass": (float, _non_negative), "payload_offset": (float, None), "max_step": (float, _positive)},
    "run": {
        "end_time": (float, _positive),
        "coupling": (str, _one_of(COUPLINGS)),
        "plant_steps_per_sample": (int, lambda v: None if v >= 1 else "must be >= 1"),
        "rest_hold": (float, _non_negative),
        "record": (str, _one_of(RECORDS)),
    },
}
_TOP = {"name": str, "description": str}


def _typed(value: Any, kind: Any, where: str) -> Any:
    if kind == _VEC:
        if not (isinstance(value, list) and len(value) == 3 and all(_is_number(x) for x in value)):
            raise ScenarioError(f"{where}: expected a list of 3 numbers, got {value!r}")
        out = tuple(float(x) for x in value)
        if not all(math.isfinite(x) for x in out):
            raise ScenarioError(f"{where}: values must be finite, got {value!r}")
        return out
    if kind is float:
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if not isinstance(value, kind):
        raise ScenarioError(f"{where}: expected {kind.__name__}, got {value!r}")
    return value


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_table(raw: dict, table: str, where: str) -> dict[str, Any]:
    out = {}
    for key, value in raw.items():
        if key not in _SCHEMA[table]:
            raise ScenarioError(f"{where}: unknown key {table}.{key} (known: {', '.join(_SCHEMA[table])})")
        kind, check = _SCHEMA[table][key]
        typed = _typed(value, kind, f"{where}: {table}.{key}")
        problem = check(typed) if check else None
        if problem:
            raise ScenarioError(f"{where}: {table}.{key} {problem}, got {value!r}")
        out[key] = typed
    return out


def _rad(v: Vec3) -> Vec3:
    return tuple(math.radians(x) for x in v)  # type: ignore[return-value]


def parse(raw: dict, where: str) -> Scenario:
    """Build a Scenario from parsed TOML; ``where`` names the file in every message."""
    for key in raw:
        if key not in _TOP and key not in _SCHEMA and key != "sweep":
            raise ScenarioError(f"{where}: unknown key {key}")
    for key, kind in _TOP.items():
        if key not in raw:
            raise ScenarioError(f"{where}: missing key {key}")
        _typed(raw[key], kind, f"{where}: {key}")
    tables = {}
    for table in _SCHEMA:
        value = raw.get(table, {})
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: {table} must be a table")
        tables[table] = _check_table(value, table, where)
    mv = tables["move"]
    for key in ("q0_deg", "q_target_deg"):
        if key not in mv:
            raise ScenarioError(f"{where}: missing key move.{key}")
    move = Move(q0=_rad(mv["q0_deg"]), q_target=_rad(mv["q_target_deg"]), qd0=_rad(mv.get("qd0_deg_s", (0, 0, 0))))
    c = dict(tables["controller"])
    if "b_p_deg" in c:
        c["b_p"] = _rad(c.pop("b_p_deg"))
    if "b_v_deg_s" in c:
        c["b_v"] = _rad(c.pop("b_v_deg_s"))
    _check_nmtf_plus(c, tables["run"], where)
    scenario = Scenario(
        name=raw["name"],
        description=raw["description"],
        move=move,
        controller=ControllerSettings(**c),
        plant=PlantSettings(**tables["plant"]),
        run=RunSettings(**tables["run"]),
        source=where,
    )
    return replace(scenario, sweep=_parse_sweep(raw.get("sweep", {}), scenario, where))


def _check_nmtf_plus(c: dict[str, Any], run: dict[str, Any], where: str) -> None:
    """NMTF+ re-plans at samples: the controller FMU's own rule (``plus.replan_samples``), checked on load."""
    from nmtf_controller.plus import replan_samples

    defaults = ControllerSettings()
    if c.get("law", defaults.law) != "nmtf+":
        return
    period, dt = c.get("replan_period", defaults.replan_period), c.get("sample_period", defaults.sample_period)
    try:
        replan_samples(period, dt, 1 if run.get("coupling") == "jacobi" else 0)
    except ValueError as exc:
        raise ScenarioError(f"{where}: controller.{exc}") from None


def _parse_sweep(raw: Any, base: Scenario, where: str) -> dict[str, tuple[Any, ...]]:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: sweep must be a table of dotted keys to lists")
    out = {}
    for key, values in raw.items():
        table, _, name = key.partition(".")
        if table not in ("controller", "plant", "run") or name not in _SCHEMA[table] or "_deg" in name:
            raise ScenarioError(f"{where}: sweep.{key} is not a sweepable key (controller.*, plant.*, run.*)")
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{where}: sweep.{key} must be a non-empty list")
        checked = tuple(_check_table({name: v}, table, f"{where}: sweep")[name] for v in values)
        out[key] = checked
    for assignment in itertools.product(*out.values()):
        _assign(base, dict(zip(out, assignment, strict=True)))
    return out


def _assign(base: Scenario, assignment: dict[str, Any]) -> Scenario:
    s = base
    for key, value in assignment.items():
        table, _, name = key.partition(".")
        s = replace(s, **{table: replace(getattr(s, table), **{name: value})})
    return s


def _shipped_dir():
    return resources.files("orchestrator") / "scenarios"


def shipped() -> dict[str, str]:
    """Name -> description of the scenarios shipped with the package."""
    out = {}
    for entry in sorted(_shipped_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            s = load(entry.name[: -len(".toml")])
            out[s.name] = s.description
    return out


def load(name_or_path: str | Path) -> Scenario:
    """A scenario: shipped (by name) or a TOML file (by path), every key checked by name, type and range.

    Parameters
    ----------
    name_or_path : str or Path
        A shipped scenario's name (``case-ii``, see :func:`shipped`) or the path of a ``.toml`` file.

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
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file")
        text, where = path.read_bytes(), str(path)
    else:
        entry = _shipped_dir() / f"{name_or_path}.toml"
        if not entry.is_file():
            names = ", ".join(n[:-5] for n in sorted(e.name for e in _shipped_dir().iterdir()) if n.endswith(".toml"))
            raise ScenarioError(f"unknown scenario {name_or_path!r} (shipped: {names})")
        text, where = entry.read_bytes(), f"{name_or_path}.toml"
    try:
        raw = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    return parse(raw, where)
