"""A scenario file's keys, checked by name, type and range (:data:`SCHEMA`), degrees converted to radians, and the
checks of a whole point (run length, NMTF+'s settings), a ``[sweep]`` and a ``[random]`` table."""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, replace
from typing import Any

from nmtf_controller.choices import COUPLINGS, LAWS, MIN_SAMPLE_PERIOD, NMTF_PLUS, VARIANTS
from nmtf_controller.plus import replan_samples
from puma_plant import time_grid
from puma_plant.actuator import NO_FAULT, NO_PULSE, ActuatorFault, TorquePulse
from puma_plant.dynamics import MIN_STEP
from puma_plant.params import DRIVE_PRESETS, VELOCITY_OUTPUTS

from .. import random_moves
from ..cosim import INITIAL_INPUTS
from ..random_moves import RandomMoves
from .model import (
    ARM,
    RECORDS,
    ControllerSettings,
    Move,
    PlantSettings,
    RunSettings,
    Scenario,
    ScenarioError,
    Vec3,
    assign,
    point_label,
)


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
SCHEMA: dict[str, dict[str, tuple[Any, _Rule | None, str]]] = {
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
        "model_armature": (_VEC, _ALL_NON_NEGATIVE, "kg m^2"), "model_time_constant": (_VEC, _ALL_NON_NEGATIVE, "s"),
        "model_encoder_resolution_deg": (_VEC, _ALL_NON_NEGATIVE, "deg"),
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
            raise ScenarioError(f"{where}: expected a list of 3 numbers, got {shown(value)}")
        out = tuple(float(x) for x in value)
        if not all(math.isfinite(x) for x in out):
            raise ScenarioError(f"{where}: values must be finite, got {shown(value)}")
        return out
    if kind == _LIST:
        if not (isinstance(value, list) and value and all(_is_number(x) for x in value)):
            raise ScenarioError(f"{where}: expected a non-empty list of numbers, got {shown(value)}")
        return tuple(float(x) for x in value)
    if kind is float:
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ScenarioError(f"{where}: expected a finite number, got {shown(value)}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {shown(value)}")
        return value
    if not isinstance(value, kind):
        raise ScenarioError(f"{where}: expected {kind.__name__}, got {shown(value)}")
    return value


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_table(raw: dict, table: str, where: str, schema: dict | None = None) -> dict[str, Any]:
    """``raw``'s keys checked by name, type and range against ``schema`` (default: ``SCHEMA[table]``)."""
    schema = SCHEMA[table] if schema is None else schema
    out = {}
    for key, value in raw.items():
        if key not in schema:
            raise ScenarioError(f"{where}: unknown key {table}.{key} (known: {', '.join(schema)})")
        kind, check, _unit = schema[key]
        typed = _typed(value, kind, f"{where}: {table}.{key}")
        problem = check(typed) if check else None
        if problem:
            raise ScenarioError(f"{where}: {table}.{key} {problem}, got {shown(value)}")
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
        if key not in _TOP and key not in SCHEMA and key not in ("sweep", "random"):
            raise ScenarioError(f"{where}: unknown key {key}")
    for key, kind in _TOP.items():
        if key not in raw:
            raise ScenarioError(f"{where}: missing key {key}")
        _typed(raw[key], kind, f"{where}: {key}")
    tables = {}
    for table in SCHEMA:
        value = raw.get(table, {})
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: {table} must be a table")
        tables[table] = _check_table(value, table, where)
    randoms = _parse_random(raw["random"], where) if "random" in raw else None
    mv = tables["move"]
    if randoms is not None and not mv:  # the first random move stands for the study where one move is needed
        first = random_moves.draw(randoms, 0, ARM.q_min, ARM.q_max)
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
    if "model_encoder_resolution_deg" in c:
        c["model_encoder_resolution"] = _rad(c.pop("model_encoder_resolution_deg"))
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
        for j, (v, lo, hi) in enumerate(zip(value, ARM.q_min, ARM.q_max, strict=True)):
            if not lo <= v <= hi:
                raise ScenarioError(f"{where}: {key}[{j + 1}] = {math.degrees(v):g} deg is outside joint {j + 1}'s "
                                    f"range [{math.degrees(lo):g}, {math.degrees(hi):g}] deg")
    lo, hi = ARM.payload_offset_range
    for key, mass, offset in (("plant", s.plant.payload_mass, s.plant.payload_offset),
                              ("controller.model", s.controller.model_payload_mass, s.controller.model_payload_offset)):
        table, _, prefix = key.partition(".")
        name = f"{table}.{prefix + '_' if prefix else ''}payload"
        if mass > ARM.payload_mass_max:
            raise ScenarioError(f"{where}: {name}_mass = {mass:g} kg is more than the {ARM.payload_mass_max:g} kg "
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
        if table not in _SWEEPABLE or name not in SCHEMA[table] or "_deg" in name:
            tables = ", ".join(f"{t}.*" for t in _SWEEPABLE)
            raise ScenarioError(f"{where}: sweep.{key} is not a sweepable key ({tables})")
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{where}: sweep.{key} must be a non-empty list")
        checked = tuple(_check_table({name: v}, table, f"{where}: sweep")[name] for v in values)
        out[key] = checked
    for assignment in itertools.product(*out.values()):
        _check_point(assign(base, dict(zip(out, assignment, strict=True))), f"{where}: sweep point "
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
        if not 0 <= x <= ARM.payload_mass_max:
            raise ScenarioError(f"{where}: random.payload_mass = {x:g} kg is outside [0, {ARM.payload_mass_max:g}] kg")
    angles = {key[: -len("_deg")]: math.radians(values.pop(key)) for key in ("min_move_deg", "margin_deg")
              if key in values}
    spec = RandomMoves(**values, **angles)  # what the table leaves out: RandomMoves' own defaults
    if any(b - a <= 2 * spec.margin for a, b in zip(ARM.q_min, ARM.q_max, strict=True)):
        raise ScenarioError(f"{where}: random.margin_deg = {math.degrees(spec.margin):g} leaves no room in a "
                            "joint's range")
    try:
        random_moves.draw(spec, 0, ARM.q_min, ARM.q_max)
    except ValueError as exc:
        raise ScenarioError(f"{where}: random: {exc}; lower random.min_move_deg or random.margin_deg") from None
    return spec


def keys_help() -> str:
    """Every scenario key with its type, unit, range and default, from the schema (``nmtf run --help``)."""
    lines = []
    for table, keys in {**SCHEMA, "random": _RANDOM}.items():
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


def shown(value: Any, limit: int = 120) -> str:
    """``repr(value)``, cut where it is long: a refused value is named, not echoed whole (a million-element list
    made a 3 MB line)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text):,} characters)"
