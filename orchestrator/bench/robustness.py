"""NMTF and NMTF+ when the world departs from the plan: actuator dropouts the controller is not told of, and a host
that leaves the controller's inputs at their start values until the first step (``run.initial_inputs``).

Both laws run in process (``run_inprocess``, the FMUs' loop bit for bit) on the scenario with a ``[fault]`` or
``run.initial_inputs = "start-values"`` set, exactly as ``nmtf run`` would run them. A dropout row is judged
against each run's hindsight bound (``optimum.hindsight``: what the run spent until the dropout ended plus the
optimum from where it then was); a start-values row against the move's own optimum (the plant is the ideal one,
only the controller's first view of it is wrong). A benchmark: it measures, it does not pass or fail.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from puma_plant.actuator import ActuatorFault

from .. import optimum
from .. import scenario as scenarios
from ..cosim.inprocess import run_inprocess
from ..mapping import believed_arm, controller_config, plant_arm, plant_drive, rest_counts, world
from .cases import metrics
from .nmtf_plus import run_plus

DROPOUT_CASES = ("case-i", "case-ii", "case-iii")
START_VALUE_CASES = ("case-i", "case-ii", "case-iii", "case-ii-full-load")
DROPOUT = (0.02, 0.02)  # s: start and duration of each joint's dropout
RECORD = 1.5  # s: every run's length (all come to rest well before)


@dataclass(frozen=True)
class LawRun:
    J: float  # N m s, to rest
    T: float  # s, time to rest
    reference: float  # N m s: this run's hindsight bound (dropout) or the move's optimum (start values)
    reference_T: float  # s
    solved: bool  # the reference's solver converged
    surprises: int = 0  # NMTF+: guard firings
    bridged: int = 0  # NMTF+: samples under the paper's law
    replan_ms: tuple[float, ...] = ()

    @property
    def ratio(self) -> float:
        return self.J / self.reference if math.isfinite(self.J) else math.nan


@dataclass(frozen=True)
class Row:
    case: str
    what: str  # "dropout, joint j" or "start values"
    nmtf: LawRun
    plus: LawRun


def disturbed(name: str, what: str, joint: int = 0) -> scenarios.Scenario:
    """The shipped scenario ``name`` with a 20 ms dropout of ``joint`` at 20 ms, or with the start-value host."""
    s = scenarios.load(name)
    s = replace(s, run=replace(s.run, end_time=RECORD))
    if what == "dropout":
        return replace(s, fault=ActuatorFault(joint, DROPOUT[0], DROPOUT[1], 0.0))
    return replace(s, run=replace(s.run, initial_inputs="start-values"))


def _judge(s: scenarios.Scenario, rec_t, q, qd, u, m: dict[str, Any], grid: int) -> tuple[float, float, bool]:
    """(J, T, converged) of the reference for one run."""
    t_end = s.disturbance_end if s.disturbed else 0.0
    h = optimum.hindsight(plant_arm(s), s.move.q_target, s.controller.lam, rec_t, q, qd, u, t_end, grid,
                          m["time_to_rest"], plant_drive(s))
    return h.J, h.T, h.success


def run_row(name: str, what: str, joint: int, grid: int) -> Row:
    """Both laws on one disturbed case, each against its own reference."""
    s = disturbed(name, what, joint)
    plant, believed, cfg = plant_arm(s), believed_arm(s), controller_config(s)
    qf, lam = s.move.q_target, s.controller.lam
    rec = run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, RECORD, s.plant.max_step, **world(s))
    m = metrics(rec.t, rec.q, rec.qd, rec.u, qf, lam, plant.u_max, rest_counts(s))
    ref = _judge(s, rec.t, rec.q, rec.qd, rec.u, m, grid)
    law0 = LawRun(m["cost_to_rest"], m["time_to_rest"], *ref)
    p = run_plus(s, plant, believed, cfg, RECORD)
    r = p.record
    ref = _judge(s, r.t, r.q, r.qd, r.u, p.metrics, grid)
    state = r.final_state
    law1 = LawRun(p.metrics["cost_to_rest"], p.metrics["time_to_rest"], *ref, state.stale, state.bridged,
                  tuple(1e3 * v for v in p.replan_s))
    label = f"dropout, joint {joint}" if what == "dropout" else "start values"
    return Row(name, label, law0, law1)


def study(grid: int, log: Callable[[str], None] = lambda _m: None) -> list[Row]:
    """Every row: the dropouts of each joint of each case, then the start-value host on each case."""
    plan = [(n, "dropout", j) for n in DROPOUT_CASES for j in (1, 2, 3)]
    plan += [(n, "start-values", 0) for n in START_VALUE_CASES]
    rows = []
    for i, (name, what, joint) in enumerate(plan, start=1):
        log(f"robustness: {i}/{len(plan)} {name} {what} {joint or ''}".rstrip())
        rows.append(run_row(name, what, joint, grid))
    return rows


def lines(rows: list[Row]) -> list[str]:
    """The robustness table (Markdown) and a summary line."""
    out = ["| case | what departs from the plan | NMTF J (N m s) | NMTF T (s) | NMTF+ J | NMTF+ T | reference J "
           "(NMTF+'s) | NMTF+ J / reference | NMTF+ T / reference T | NMTF+ surprises / samples bridged |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b = r.nmtf, r.plus
        out.append(f"| {r.case} | {r.what} | {_g(a.J)} | {_g(a.T, 3)} | {_g(b.J)} | {_g(b.T, 3)} | {_g(b.reference)}"
                   f"{'' if b.solved else ' (not converged)'} | {_r(b.ratio)} | {_r(b.T / b.reference_T)} | "
                   f"{b.surprises} / {b.bridged} |")
    drops = [r for r in rows if r.what.startswith("dropout")]
    starts = [r for r in rows if not r.what.startswith("dropout")]
    walls = np.array([v for r in rows for v in r.plus.replan_ms] or [math.nan])
    out += ["", f"Reference: a dropout row's is the hindsight bound of each run (what it spent until the dropout "
            f"ended at {sum(DROPOUT) * 1e3:g} ms plus the coupled optimum from its state then); a start-values "
            "row's is the move's coupled optimum."]
    if drops:
        out.append(f"Dropouts: {sum(math.isfinite(r.plus.J) for r in drops)} of {len(drops)} NMTF+ runs at rest; "
                   f"NMTF+ J <= NMTF J in {sum(r.plus.J <= r.nmtf.J for r in drops)} of {len(drops)}; NMTF+ J / its "
                   f"bound: worst {_r(max(r.plus.ratio for r in drops))}, NMTF's J / its own bound: worst "
                   f"{_r(max(r.nmtf.ratio for r in drops))}.")
    if starts:
        out.append(f"Start values: NMTF+ J / J_opt worst {_r(max(r.plus.ratio for r in starts))}, T / T_opt "
                   f"worst {_r(max(r.plus.T / r.plus.reference_T for r in starts))}.")
    out.append(f"NMTF+ re-plans in these runs: median {np.median(walls):.1f} ms, p99 "
               f"{np.percentile(walls, 99):.1f} ms, worst {walls.max():.1f} ms (wall time, this machine).")
    return out


def _g(v: float, digits: int = 4) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{digits}g}"


def _r(v: float) -> str:
    """A ratio, to the third decimal."""
    return "-" if not math.isfinite(v) else f"{v:.3f}"
