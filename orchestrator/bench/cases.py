"""What ``nmtf bench`` measures and how its results are held: the cases (scenarios, ``NAME@LAM``, sweep points), a
row per method, a case's result, and the metrics of a record. The arms and controller configuration of a scenario
come from ``orchestrator.mapping``, as for a run."""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import scenario as scenarios
from ..metrics import move_metrics
from . import DEFAULT_CASES

Log = Callable[[str], None]


def have(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


@dataclass(frozen=True)
class BenchCase:
    label: str
    scenario: scenarios.Scenario


def cases_from_args(args: Sequence[str]) -> list[BenchCase]:
    """Scenario names or files, each optionally ``@LAM`` (lambda override, as ``scenario.load`` reads it); sweeps
    give one case per point."""
    out = []
    for arg in args or DEFAULT_CASES:
        _, lam = scenarios.split_lambda(arg)
        s = scenarios.load(arg)
        for assignment, point in s.points():
            label = s.name + (f" ({scenarios.point_label(assignment)})" if assignment else "")
            out.append(BenchCase(label + (f" λ={lam:g}" if lam is not None else ""), point))
    return out


@dataclass
class Row:
    method: str
    kind: str  # "nmtf" | "optimum" | "min-time" | "baseline"
    metrics: dict[str, Any]
    lam: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def t_rest(self) -> float:
        return self.metrics["time_to_rest"]

    @property
    def cost(self) -> float:
        return self.metrics["cost_to_rest"]

    @property
    def fuel_to_rest(self) -> float:
        return self.cost - self.lam * self.t_rest


@dataclass
class CaseResult:
    label: str
    description: str
    lam: float
    sample_period: float
    rows: list[Row]
    convergence: list[dict[str, Any]]
    notes: list[str]
    seconds: float
    J_opt: float = math.nan
    T_opt: float = math.nan
    T_min: float = math.nan

    def row(self, kind: str, method: str | None = None) -> Row | None:
        for r in self.rows:
            if r.kind == kind and (method is None or r.method.startswith(method)):
                return r
        return None


def metrics(t, q, qd, u, qf, lam: float, u_max, counts=None) -> dict[str, Any]:
    """``orchestrator.metrics.move_metrics`` of a record, as a plain dict (``counts``: see ``metrics.at_rest``)."""
    return move_metrics(t, q, qd, u, np.array(qf), lam, np.array(u_max),
                        counts=None if counts is None else np.array(counts)).as_dict()
