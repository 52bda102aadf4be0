"""Scenarios as data: a frozen Scenario loaded from TOML, every key checked by name, type and range.

Angles are in degrees at this edge and converted to radians here; everything past this module is SI.
A scenario may carry a ``[sweep]`` table mapping dotted keys (``controller.lam``) to lists of values: the
sweep runs every combination.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from nmtf_controller.choices import COUPLINGS, LAWS, MIN_SAMPLE_PERIOD, NMTF, NMTF_PLUS, VARIANTS
from nmtf_controller.plus import replan_samples
from puma_plant import time_grid
from puma_plant.actuator import NO_FAULT, NO_PULSE, ActuatorFault, TorquePulse
from puma_plant.dynamics import MIN_STEP
from puma_plant.params import DRIVE_PRESETS, VELOCITY_OUTPUTS, load_puma600

from . import random_moves
from .cosim import INITIAL_INPUTS
from .random_moves import RandomMoves

Vec3 = tuple[float, float, float]
_ARM = load_puma600()  # the defaults below that are model numbers come from puma600.toml
RECORDS = ("loop", "all")  # run.record: what the master records every sample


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
    end_game: bool = True  # stop each joint within the sample its plan ends in; all hand off together
    b_p: Vec3 | None = None  # rad; None: the box rule's
    b_v: Vec3 | None = None  # rad/s
    model_payload_mass: float = 0.0  # kg: what the controller believes
    model_payload_offset: float = _ARM.payload.offset  # m
    law: str = NMTF  # or NMTF_PLUS (choices.LAWS)
    replan_period: float = 0.02  # s, NMTF+ only
    plan_starts: int = 1  # NMTF+ only: starts of the first plan
    plan_max_iter: int = 15  # NMTF+ only: a re-plan's iteration budget
    estimate_payload: bool = True  # NMTF+ only
    model_preset: str = "ideal"  # NMTF+ only: the drives its model knows, "ideal" or a plant preset's friction and
    model_viscous: Vec3 | None = None  # armature; N m s/rad, None: the model preset's (likewise below)
    model_coulomb: Vec3 | None = None  # N m
    model_armature: Vec3 | None = None  # kg m^2


@dataclass(frozen=True)
class PlantSettings:
    payload_mass: float = 0.0  # kg: what the arm really carries
    payload_offset: float = _ARM.payload.offset  # m
    max_step: float = 1e-3  # s, the integrator's largest internal step
    preset: str = "ideal"  # the drives: "ideal" (the paper's arm) or "puma560_like" (puma_plant/puma560_like.toml)
    viscous: Vec3 | None = None  # N m s/rad; None: the preset's (likewise below)
    coulomb: Vec3 | None = None  # N m
    armature: Vec3 | None = None  # kg m^2
    actuator_time_constant: Vec3 | None = None  # s
    encoder_resolution: Vec3 | None = None  # rad
    velocity_output: str | None = None  # "exact" | "difference"


@dataclass(frozen=True)
class RunSettings:
    end_time: float = 1.0  # s
    coupling: str = "gauss-seidel"
    plant_steps_per_sample: int = 1
    rest_hold: float = 0.0  # s; > 0: stop once at rest for this long
    record: str = "loop"  # "loop": the connected signals, mode and sync; "all": every output of both FMUs
    initial_inputs: str = "propagate"  # or "start-values": a host that leaves the controller's inputs at their start
    # values until the first step


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    move: Move
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = PlantSettings()
    run: RunSettings = RunSettings()
    fault: ActuatorFault = NO_FAULT  # [fault]: the plant's actuator fault (fault.* of the plant FMU)
    disturbance: TorquePulse = NO_PULSE  # [disturbance]: an external torque the master feeds into tau_ext
    sweep: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    source: str = ""
    random: RandomMoves | None = None  # [random]: every point of the sweep at each of these moves

    def identity(self) -> Scenario:
        """What decides a run's results: the scenario without its description and source (which say how it was
        reached: a point of a study grown by ``--set random.moves=...`` is the same point)."""
        return replace(self, description="", source="")

    @property
    def disturbed(self) -> bool:
        """A fault or an external torque acts: the run is judged against the hindsight bound."""
        return self.fault.declared or (self.disturbance.joint != 0 and self.disturbance.duration > 0
                                       and self.disturbance.torque != 0)

    @property
    def disturbance_end(self) -> float:
        """s: when the last declared disturbance ends (0 for none)."""
        ends = [self.fault.end] if self.fault.declared else []
        if self.disturbance.joint != 0:
            ends.append(self.disturbance.start + self.disturbance.duration)
        return max(ends, default=0.0)

    @property
    def is_study(self) -> bool:
        """More than one point: a sweep, random moves, or both (``nmtf sweep`` runs it)."""
        return bool(self.sweep) or self.random is not None

    def n_points(self) -> int:
        """How many points :meth:`iter_points` yields, without making them."""
        combos = math.prod(len(v) for v in self.sweep.values()) if self.sweep else 1
        return combos * (self.random.moves if self.random else 1)

    def iter_points(self) -> Iterator[tuple[dict[str, Any], Scenario]]:
        """Every point, lazily, as (assignment, scenario without sweep or random moves): at each random move
        (``random.move`` = its index) if there are random moves, each combination of the sweep values; [self] if
        neither. The order is fixed: point i is always the same point, and the moves are the outer loop, so a
        study grown by more moves keeps its points' numbers and only the new moves' points are new."""
        base = replace(self, sweep={}, random=None)
        keys = list(self.sweep)
        combos = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(self.sweep[k] for k in keys))]
        if self.random is None:
            for assignment in combos:
                yield assignment, _assign(base, assignment)
            return
        for m in random_moves.moves(self.random, _ARM.q_min, _ARM.q_max):
            for assignment in combos:
                yield {**assignment, "random.move": m.index}, _with_move(_assign(base, assignment), m)

    def points(self) -> list[tuple[dict[str, Any], Scenario]]:
        """:meth:`iter_points` as a list (for studies small enough to hold)."""
        return list(self.iter_points())


RANDOM_KEYS = ("move.q0_deg", "move.q_target_deg", "plant.payload_mass", "controller.model_payload_mass")  # what
# each random move sets (_with_move): a study's [random] owns these keys


def _with_move(s: Scenario, m: random_moves.DrawnMove) -> Scenario:
    """``s`` moving as random move ``m``: its start, target and payload (carried, and known to the controller)."""
    return replace(s, move=Move(q0=m.q0, q_target=m.q_target),
                   plant=replace(s.plant, payload_mass=m.payload_mass),
                   controller=replace(s.controller, model_payload_mass=m.payload_mass))


def point_label(assignment: dict[str, Any]) -> str:
    """A sweep point's settings as one line: ``controller.lam=100, plant.payload_mass=2.25`` ("" for none)."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in assignment.items())


# ---- schema: key -> (type, check) per table; degrees converted on load ----

@dataclass(frozen=True)
class _Rule:
    """A key's range: ``text`` says it (in messages and ``nmtf run --help``), ``holds`` tests it."""

    text: str
    holds: Any

    def __call__(self, v: Any) -> str | None:
        return None if self.holds(v) else f"must be {self.text}"


_POSITIVE = _Rule("> 0", lambda v: v > 0)
_NON_NEGATIVE = _Rule(">= 0", lambda v: v >= 0)
_ALL_POSITIVE = _Rule("> 0 (each)", lambda v: all(x > 0 for x in v))
_AT_LEAST_ONE = _Rule(">= 1", lambda v: v >= 1)
_ALL_NON_NEGATIVE = _Rule(">= 0 (each)", lambda v: all(x >= 0 for x in v))


def _one_of(options: tuple[str, ...]) -> _Rule:
    return _Rule(f"one of {', '.join(options)}", lambda v: v in options)


_VEC = "vec3"
# table -> key -> (type, range or None, unit): the file's keys (angles in degrees at this edge)
_SCHEMA: dict[str, dict[str, tuple[Any, _Rule | None, str]]] = {
    "move": {"q0_deg": (_VEC, None, "deg"), "q_target_deg": (_VEC, None, "deg"), "qd0_deg_s": (_VEC, None, "deg/s")},
    "controller": {
        "lam": (float, _POSITIVE, "N m"),
        "eta": (float, _Rule("in [0, 1]", lambda v: 0 <= v <= 1), ""),
        "sample_period": (float, _Rule(f">= {MIN_SAMPLE_PERIOD:g}", lambda v: v >= MIN_SAMPLE_PERIOD), "s"),
        "sync": (bool, None, ""),
        "sync_every": (int, _NON_NEGATIVE, "samples"),
        "variant": (str, _one_of(VARIANTS), ""),
        "end_game": (bool, None, ""),
        "b_p_deg": (_VEC, _ALL_POSITIVE, "deg"),
        "b_v_deg_s": (_VEC, _ALL_POSITIVE, "deg/s"),
        "model_payload_mass": (float, _NON_NEGATIVE, "kg"),
        "model_payload_offset": (float, None, "m"),
        "law": (str, _one_of(LAWS), ""),
        "replan_period": (float, _POSITIVE, "s"),
        "plan_starts": (int, _Rule("in 1..3", lambda v: 1 <= v <= 3), ""),
        "plan_max_iter": (int, _AT_LEAST_ONE, "iterations"),
        "estimate_payload": (bool, None, ""),
        "model_preset": (str, _one_of(DRIVE_PRESETS), ""),
        "model_viscous": (_VEC, _ALL_NON_NEGATIVE, "N m s/rad"), "model_coulomb": (_VEC, _ALL_NON_NEGATIVE, "N m"),
        "model_armature": (_VEC, _ALL_NON_NEGATIVE, "kg m^2"),
    },
    "plant": {"payload_mass": (float, _NON_NEGATIVE, "kg"), "payload_offset": (float, None, "m"),
              "max_step": (float, _Rule(f">= {MIN_STEP:g}", lambda v: v >= MIN_STEP), "s"),
              "preset": (str, _one_of(DRIVE_PRESETS), ""),
              "viscous": (_VEC, _ALL_NON_NEGATIVE, "N m s/rad"), "coulomb": (_VEC, _ALL_NON_NEGATIVE, "N m"),
              "armature": (_VEC, _ALL_NON_NEGATIVE, "kg m^2"),
              "actuator_time_constant": (_VEC, _ALL_NON_NEGATIVE, "s"),
              "encoder_resolution_deg": (_VEC, _ALL_NON_NEGATIVE, "deg"),
              "velocity_output": (str, _one_of(VELOCITY_OUTPUTS), "")},
    "run": {
        "end_time": (float, _POSITIVE, "s"),
        "coupling": (str, _one_of(COUPLINGS), ""),
        "plant_steps_per_sample": (int, _AT_LEAST_ONE, ""),
        "rest_hold": (float, _NON_NEGATIVE, "s"),
        "record": (str, _one_of(RECORDS), ""),
        "initial_inputs": (str, _one_of(INITIAL_INPUTS), ""),
    },
    "fault": {"joint": (int, _Rule("in 0..3 (0: none)", lambda v: 0 <= v <= 3), ""),
              "start": (float, _NON_NEGATIVE, "s"), "duration": (float, _NON_NEGATIVE, "s"),
              "scale": (float, _Rule("in [0, 1] (0: a dropout)", lambda v: 0 <= v <= 1), "")},
    "disturbance": {"joint": (int, _Rule("in 0..3 (0: none)", lambda v: 0 <= v <= 3), ""),
                    "start": (float, _NON_NEGATIVE, "s"), "duration": (float, _NON_NEGATIVE, "s"),
                    "torque": (float, None, "N m")},
}
_TOP = {"name": str, "description": str}


def _typed(value: Any, kind: Any, where: str) -> Any:
    if kind == _VEC:
        if not (isinstance(value, list) and len(value) == 3 and all(_is_number(x) for x in value)):
            raise ScenarioError(f"{where}: expected a list of 3 numbers, got {_shown(value)}")
        out = tuple(float(x) for x in value)
        if not all(math.isfinite(x) for x in out):
            raise ScenarioError(f"{where}: values must be finite, got {_shown(value)}")
        return out
    if kind == _LIST:
        if not (isinstance(value, list) and value and all(_is_number(x) for x in value)):
            raise ScenarioError(f"{where}: expected a non-empty list of numbers, got {_shown(value)}")
        return tuple(float(x) for x in value)
    if kind is float:
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ScenarioError(f"{where}: expected a finite number, got {_shown(value)}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {_shown(value)}")
        return value
    if not isinstance(value, kind):
        raise ScenarioError(f"{where}: expected {kind.__name__}, got {_shown(value)}")
    return value


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_table(raw: dict, table: str, where: str, schema: dict | None = None) -> dict[str, Any]:
    """``raw``'s keys checked by name, type and range against ``schema`` (default: ``_SCHEMA[table]``)."""
    schema = _SCHEMA[table] if schema is None else schema
    out = {}
    for key, value in raw.items():
        if key not in schema:
            raise ScenarioError(f"{where}: unknown key {table}.{key} (known: {', '.join(schema)})")
        kind, check, _unit = schema[key]
        typed = _typed(value, kind, f"{where}: {table}.{key}")
        problem = check(typed) if check else None
        if problem:
            raise ScenarioError(f"{where}: {table}.{key} {problem}, got {_shown(value)}")
        out[key] = typed
    return out


def _plant_table(p: dict[str, Any]) -> dict[str, Any]:
    """The [plant] table with the encoder resolution in radians."""
    p = dict(p)
    if "encoder_resolution_deg" in p:
        p["encoder_resolution"] = _rad(p.pop("encoder_resolution_deg"))
    return p


def _rad(v: Vec3) -> Vec3:
    return tuple(math.radians(x) for x in v)  # type: ignore[return-value]


def parse(raw: dict, where: str, force: bool = False) -> Scenario:
    """Build a Scenario from parsed TOML; ``where`` names the file in every message; ``force`` lets a run past
    the run-length limits (``MAX_SAMPLES``, ``MAX_SUBSTEPS``)."""
    for key in raw:
        if key not in _TOP and key not in _SCHEMA and key not in ("sweep", "random"):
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
    randoms = _parse_random(raw["random"], where) if "random" in raw else None
    mv = tables["move"]
    if randoms is not None and not mv:  # the first random move stands for the study where one move is needed
        first = random_moves.draw(randoms, 0, _ARM.q_min, _ARM.q_max)
        mv = {"q0_deg": tuple(map(math.degrees, first.q0)), "q_target_deg": tuple(map(math.degrees, first.q_target))}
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
    if not NAME.fullmatch(raw["name"]) or raw["name"] in (".", ".."):
        raise ScenarioError(f"{where}: name = {raw['name']!r}: a scenario's name names its output files, so it must "
                            "be letters, digits, '.', '_' or '-' only (not empty, not '.' or '..')")
    scenario = Scenario(
        name=raw["name"],
        description=raw["description"],
        move=move,
        controller=ControllerSettings(**c),
        plant=PlantSettings(**_plant_table(tables["plant"])),
        run=RunSettings(**tables["run"]),
        fault=ActuatorFault(**tables["fault"]),
        disturbance=TorquePulse(**tables["disturbance"]),
        source=where,
        random=randoms,
    )
    _check_point(scenario, where, force)
    return replace(scenario, sweep=_parse_sweep(raw.get("sweep", {}), scenario, where, force))


NAME = re.compile(r"[A-Za-z0-9._-]+")
MAX_SAMPLES = 2_000_000  # samples per run: the recording (about 130 B per sample, 300 B with run.record = "all")
MAX_SUBSTEPS = 50_000_000  # plant RK4 substeps per run (about 10 us each here)


def _check_point(s: Scenario, where: str, force: bool = False) -> None:
    """What the FMUs would refuse at t = 0, said at load in the file's terms (degrees, TOML keys): the joint
    ranges, the payload limits, and (unless ``force``) a run too long to finish in reasonable time."""
    for key, value in (("move.q0_deg", s.move.q0), ("move.q_target_deg", s.move.q_target)):
        for j, (v, lo, hi) in enumerate(zip(value, _ARM.q_min, _ARM.q_max, strict=True)):
            if not lo <= v <= hi:
                raise ScenarioError(f"{where}: {key}[{j + 1}] = {math.degrees(v):g} deg is outside joint {j + 1}'s "
                                    f"range [{math.degrees(lo):g}, {math.degrees(hi):g}] deg")
    lo, hi = _ARM.payload_offset_range
    for key, mass, offset in (("plant", s.plant.payload_mass, s.plant.payload_offset),
                              ("controller.model", s.controller.model_payload_mass, s.controller.model_payload_offset)):
        table, _, prefix = key.partition(".")
        name = f"{table}.{prefix + '_' if prefix else ''}payload"
        if mass > _ARM.payload_mass_max:
            raise ScenarioError(f"{where}: {name}_mass = {mass:g} kg is more than the {_ARM.payload_mass_max:g} kg "
                                "accepted")
        if not lo <= offset <= hi:
            raise ScenarioError(f"{where}: {name}_offset = {offset:g} m is outside [{lo:g}, {hi:g}] m along z3")
    dt = s.controller.sample_period
    samples = time_grid.samples(s.run.end_time, dt)
    per_sample = s.run.plant_steps_per_sample * time_grid.substeps(dt / s.run.plant_steps_per_sample,
                                                                   s.plant.max_step)
    if not force and (samples > MAX_SAMPLES or samples * per_sample > MAX_SUBSTEPS):
        raise ScenarioError(f"{where}: run.end_time = {s.run.end_time:g} s at controller.sample_period = {dt:g} s "
                            f"and plant.max_step = {s.plant.max_step:g} s is {samples:.3g} samples and "
                            f"{samples * per_sample:.3g} plant substeps; a run may have at most {MAX_SAMPLES:.0e} "
                            f"and {MAX_SUBSTEPS:.0e}: shorten run.end_time or lengthen the sample period or the "
                            "plant's step (--force runs it anyway, recording to disk as it goes)")


def _check_nmtf_plus(c: dict[str, Any], run: dict[str, Any], where: str) -> None:
    """NMTF+ re-plans at samples: the controller FMU's own rule (``plus.replan_samples``), checked on load."""

    defaults = ControllerSettings()
    if c.get("law", defaults.law) != NMTF_PLUS:
        return
    period, dt = c.get("replan_period", defaults.replan_period), c.get("sample_period", defaults.sample_period)
    try:
        replan_samples(period, dt, COUPLINGS.index(run.get("coupling", RunSettings().coupling)))  # input_delay
    except ValueError as exc:
        raise ScenarioError(f"{where}: controller.{exc}") from None


_SWEEPABLE = ("controller", "plant", "run", "fault", "disturbance")


def _parse_sweep(raw: Any, base: Scenario, where: str, force: bool = False) -> dict[str, tuple[Any, ...]]:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: sweep must be a table of dotted keys to lists")
    out = {}
    for key, values in raw.items():
        table, _, name = key.partition(".")
        if table not in _SWEEPABLE or name not in _SCHEMA[table] or "_deg" in name:
            tables = ", ".join(f"{t}.*" for t in _SWEEPABLE)
            raise ScenarioError(f"{where}: sweep.{key} is not a sweepable key ({tables})")
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{where}: sweep.{key} must be a non-empty list")
        checked = tuple(_check_table({name: v}, table, f"{where}: sweep")[name] for v in values)
        out[key] = checked
    for assignment in itertools.product(*out.values()):
        _check_point(_assign(base, dict(zip(out, assignment, strict=True))), f"{where}: sweep point "
                     f"{point_label(dict(zip(out, assignment, strict=True)))}", force)
    return out


_LIST = "list"  # a non-empty list of numbers
_RANDOM: dict[str, tuple[Any, _Rule | None, str]] = {
    "moves": (int, _AT_LEAST_ONE, ""), "seed": (int, None, ""),
    "payload_mass": (_LIST, None, "kg"),  # each in [0, payload_mass_max], checked below (naming the value)
    "min_move_deg": (float, _POSITIVE, "deg"), "margin_deg": (float, _NON_NEGATIVE, "deg"),
}


def _parse_random(raw: Any, where: str) -> RandomMoves:
    """The ``[random]`` table (see :mod:`.random_moves`), every key checked; a range that cannot give a move of
    ``min_move_deg`` inside the margins is refused."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: random must be a table")
    values = _check_table(raw, "random", where, _RANDOM)
    for key in ("moves", "seed"):
        if key not in values:
            raise ScenarioError(f"{where}: missing key random.{key}")
    for x in values.get("payload_mass", ()):
        if not 0 <= x <= _ARM.payload_mass_max:
            raise ScenarioError(f"{where}: random.payload_mass = {x:g} kg is outside [0, {_ARM.payload_mass_max:g}] kg")
    angles = {key[: -len("_deg")]: math.radians(values.pop(key)) for key in ("min_move_deg", "margin_deg")
              if key in values}
    spec = RandomMoves(**values, **angles)  # what the table leaves out: RandomMoves' own defaults
    if any(b - a <= 2 * spec.margin for a, b in zip(_ARM.q_min, _ARM.q_max, strict=True)):
        raise ScenarioError(f"{where}: random.margin_deg = {math.degrees(spec.margin):g} leaves no room in a "
                            "joint's range")
    try:
        random_moves.draw(spec, 0, _ARM.q_min, _ARM.q_max)
    except ValueError as exc:
        raise ScenarioError(f"{where}: random: {exc}; lower random.min_move_deg or random.margin_deg") from None
    return spec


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
        raise ScenarioError(f"{arg}: lambda must be a finite number > 0 N m, got {_shown(tail)}")
    return head, lam


def _shown(value: Any, limit: int = 120) -> str:
    """``repr(value)``, cut where it is long: a refused value is named, not echoed whole (a million-element list
    made a 3 MB line)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text):,} characters)"


def _read_raw(name_or_path: str | Path) -> tuple[dict, str]:
    path = Path(name_or_path)
    shipped_entry = _shipped_dir() / f"{name_or_path}.toml"
    if path.suffix == ".toml" or path.is_file() or (path.exists() and not shipped_entry.is_file()):
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file" + (" (a folder)" if path.is_dir() else ""))
        text, where = path.read_bytes(), str(path)
    else:  # a shipped name, even where a folder of that name is here (nmtf sweep NAME's own results folder)
        entry = shipped_entry
        if not entry.is_file():
            names = ", ".join(n[:-5] for n in sorted(e.name for e in _shipped_dir().iterdir()) if n.endswith(".toml"))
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
    if not sep or not name or (table not in _SCHEMA and table != "random"):
        raise ScenarioError(f"{where}: --set {item!r}: expected TABLE.KEY=VALUE with TABLE one of "
                            f"{', '.join(_SCHEMA)}, random")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except RecursionError:
        raise ScenarioError(f"{where}: --set {_shown(item)}: its value nests deeper than Python's parser can "
                            "follow") from None
    except tomllib.TOMLDecodeError:
        value = text.strip()  # a bare word: a string (controller.variant=paper)
    entry = raw.setdefault(table, {})
    if not isinstance(entry, dict):
        raise ScenarioError(f"{where}: {table} must be a table")
    entry[name] = value


def keys_help() -> str:
    """Every scenario key with its type, unit, range and default, from the schema (``nmtf run --help``)."""
    lines = []
    for table, keys in {**_SCHEMA, "random": _RANDOM}.items():
        for name, (kind, rule, unit) in keys.items():
            shape = {_VEC: "3 numbers", _LIST: "list of numbers"}.get(kind) or kind.__name__
            what = ", ".join(x for x in (shape, unit, rule.text if rule else "") if x)
            default = _default(table, name)
            lines.append(f"  {table + '.' + name:33s} {what}" + (f"; default {default}" if default is not None else ""))
    return "\n".join(lines)


def _default(table: str, name: str) -> Any:
    if table == "random":  # RandomMoves' defaults, its angles in the file's degrees
        spec = RandomMoves(moves=1, seed=0)
        value = {"payload_mass": list(spec.payload_mass), "min_move_deg": math.degrees(spec.min_move),
                 "margin_deg": math.degrees(spec.margin)}.get(name)
        return f"{value:g}" if isinstance(value, float) else value
    defaults = {"controller": ControllerSettings(), "plant": PlantSettings(), "run": RunSettings(),
                "fault": NO_FAULT, "disturbance": NO_PULSE}.get(table)
    if defaults is None or not hasattr(defaults, name):
        return None
    value = getattr(defaults, name)
    return f"{value:g}" if isinstance(value, float) else value
