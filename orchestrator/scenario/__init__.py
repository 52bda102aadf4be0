"""Scenarios as data: a frozen Scenario (:mod:`.model`) loaded from TOML (:mod:`.files`), every key checked by name,
type and range (:mod:`.schema`). Angles are in degrees in the file and radians past it; a ``[sweep]`` runs every
combination of its values, a ``[random]`` table every point at each of its random moves."""

from .files import load, shipped, shipped_dir, split_lambda
from .model import (
    ARM,
    RANDOM_KEYS,
    RECORDS,
    ControllerSettings,
    Move,
    PlantSettings,
    RunSettings,
    Scenario,
    ScenarioError,
    point_label,
)
from .schema import MAX_SAMPLES, MAX_SUBSTEPS, SCHEMA, keys_help, parse

__all__ = ["ARM", "MAX_SAMPLES", "MAX_SUBSTEPS", "RANDOM_KEYS", "RECORDS", "SCHEMA", "ControllerSettings", "Move",
           "PlantSettings", "RunSettings", "Scenario", "ScenarioError", "keys_help", "load", "parse", "point_label",
           "shipped", "shipped_dir", "split_lambda"]
