"""NMTF+ in the benchmark: its row beside NMTF with honest timing, and a study over seeded random moves.

The NMTF+ row is ``run_inprocess`` with the law the controller FMU runs under ``law = 1`` (equal to it bit for
bit, tests prove it), on the same plant and record length as NMTF's row. Its timing is measured on the solver
objects the run uses: the first plan's wall time (all its starts) is the user's dead time, charged as holding
still: J_dead = J + t_dead (lambda + sum_j |g_j(q0)|) with the plant's own g. Re-plan wall times (median, p99,
max) and iterations are what must fit the re-plan period for the modelled one-period latency to be true.

Random moves: q0 and q_target uniform inside the joint ranges less a margin, the largest joint change at
least ``min_move_deg``, every other move with the full load (known to the controllers), from one seed. Each
move's optimum is the time-fuel problem of ``orchestrator.optimum`` (exact substeps, the plant's joint ranges) solved
from several starts: on the 2N grid from NMTF's trajectory, from NMTF+'s and from NMTF+'s first plan, and on
the first plan's own grid from it; the cheapest converged solution is kept. IPOPT is a local method and its
default start leaves the bounds, so these land in different local optima (up to 6 % apart on some moves): the
reference is the best known piecewise-constant input for the plant, not a proven global optimum.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from nmtf_controller import nmtf, plus
from nmtf_controller.choices import NMTF_PLUS
from puma_plant import dynamics
from puma_plant.params import Puma600, load_puma600

from .. import optimum
from .. import scenario as scenarios
from ..cosim.inprocess import Record, run_inprocess
from ..mapping import believed_arm, controller_config, plant_arm, plant_drive, plus_config, rest_counts, world
from .cases import metrics

REST_WITHIN = 2.0  # s: every random move must be at rest by then


@dataclass(frozen=True)
class PlusRun:
    """One NMTF+ run: the record, its metrics and what its solvers took."""

    record: Record
    metrics: dict[str, Any]
    first_plan_s: float  # wall time of the first plan, all starts
    first_iterations: int
    replan_s: tuple[float, ...]  # wall time of every re-plan
    replan_iterations: tuple[int, ...]
    context_s: float  # building the solvers (loading the compiled problem), once per process and setting
    first: Any  # the first plan (nmtf_controller.plan.Plan)
    dead_cost: float  # t_dead (lambda + sum |g(q0)|), N m s

    @property
    def cost_with_dead_time(self) -> float:
        return self.metrics["cost_to_rest"] + self.dead_cost

    def info(self) -> dict[str, Any]:
        state = self.record.final_state
        r = np.array(self.replan_s) * 1e3 if self.replan_s else np.array([math.nan])
        return {"first_plan_ms": self.first_plan_s * 1e3, "first_iterations": self.first_iterations,
                "replans": getattr(state, "replans", 0), "missed": getattr(state, "missed", 0),
                "replan_ms_median": float(np.median(r)), "replan_ms_p99": float(np.percentile(r, 99)),
                "replan_ms_max": float(r.max()), "replan_iterations_median": float(np.median(self.replan_iterations))
                if self.replan_iterations else math.nan,
                "replan_iterations_max": max(self.replan_iterations, default=0), "context_ms": self.context_s * 1e3,
                "cost_with_dead_time": self.cost_with_dead_time, "payload_estimate": getattr(state, "payload", 0.0)}


def with_plus(s: scenarios.Scenario) -> scenarios.Scenario:
    """The scenario under NMTF+ (its other NMTF+ settings as they are)."""
    return replace(s, controller=replace(s.controller, law=NMTF_PLUS))


def run_plus(s: scenarios.Scenario, plant: Puma600, believed: Puma600, cfg: nmtf.ControllerConfig, t_end: float
             ) -> PlusRun:
    """NMTF+ on the scenario (its controller.* NMTF+ settings, or the defaults), timed."""
    pcfg = plus_config(with_plus(s))
    started = time.perf_counter()
    ctx = replace(plus.make_context(cfg, pcfg, believed), timings=[])
    context_s = time.perf_counter() - started
    ctx.first.timings, ctx.replan.timings, ctx.rescue.timings = [], [], []
    rec = run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, t_end, s.plant.max_step, plus_ctx=ctx,
                        **world(s))
    first, iterations = ctx.first.timings, ctx.replan.timings + ctx.rescue.timings
    replans = [sec for _, sec in ctx.timings]  # each re-plan's wall time, all its solves
    ctx.first.timings = ctx.replan.timings = ctx.rescue.timings = None
    first_plan = plus.first_plan(ctx, s.move.q0, s.move.qd0).plan  # the same (deterministic) plan, untimed
    lam = s.controller.lam
    m = metrics(rec.t, rec.q, rec.qd, rec.u, s.move.q_target, lam, plant.u_max, rest_counts(s))
    t_dead = sum(sec for _, sec in first)
    g0 = dynamics.gravity(dynamics.ArmModel.from_params(plant), s.move.q0)
    return PlusRun(rec, m, t_dead, sum(it for it, _ in first), tuple(replans), tuple(it for it, _ in iterations),
                   context_s, first_plan, t_dead * (lam + sum(abs(v) for v in g0)))


# ---- random moves --------------------------------------------------------------------------------------------

def random_moves(n: int, seed: int, lam: float = 100.0, sample_period: float = 1e-3, min_move_deg: float = 10.0,
                 margin_deg: float = 5.0) -> list[scenarios.Scenario]:
    """``n`` seeded random moves across the joint ranges; the odd ones carry the full load (known)."""
    arm = load_puma600()
    rng = random.Random(seed)
    lo = [v + math.radians(margin_deg) for v in arm.q_min]
    hi = [v - math.radians(margin_deg) for v in arm.q_max]
    out = []
    while len(out) < n:
        q0 = tuple(rng.uniform(lo[j], hi[j]) for j in range(3))
        qf = tuple(rng.uniform(lo[j], hi[j]) for j in range(3))
        if max(abs(a - b) for a, b in zip(q0, qf, strict=True)) < math.radians(min_move_deg):
            continue
        load = arm.full_load_mass if len(out) % 2 else 0.0
        i = len(out) + 1
        out.append(scenarios.Scenario(
            name=f"random-{seed}-{i:03d}",
            description=f"random move {i} of seed {seed}: ({', '.join(f'{math.degrees(v):.1f}' for v in q0)}) -> "
                        f"({', '.join(f'{math.degrees(v):.1f}' for v in qf)}) deg, payload {load:g} kg",
            move=scenarios.Move(q0=q0, q_target=qf),
            controller=scenarios.ControllerSettings(lam=lam, sample_period=sample_period, model_payload_mass=load),
            plant=scenarios.PlantSettings(payload_mass=load),
            run=scenarios.RunSettings(end_time=REST_WITHIN)))
    return out


@dataclass(frozen=True)
class MoveResult:
    label: str
    payload: float
    J_opt: float
    T_opt: float
    nmtf: dict[str, Any]  # metrics
    plus: dict[str, Any]
    plus_info: dict[str, Any]
    peak_ok: bool  # no torque beyond its bound in either run
    replan_ms: tuple[float, ...]  # every re-plan's wall time
    other_starts_gain: float  # relative drop of the first plan's J with all three starts (0: the first start won)


def study(moves: list[scenarios.Scenario], grid: int, log=lambda _m: None) -> list[MoveResult]:
    """NMTF and NMTF+ against each move's best known optimum (module docstring)."""
    out = []
    for i, s in enumerate(moves, start=1):
        log(f"random moves: {i}/{len(moves)}")
        plant, believed = plant_arm(s), believed_arm(s)
        cfg = controller_config(s)
        lam, qf = s.controller.lam, s.move.q_target
        rec = run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, REST_WITHIN, s.plant.max_step, **world(s))
        m = metrics(rec.t, rec.q, rec.qd, rec.u, qf, lam, plant.u_max, rest_counts(s))
        p = run_plus(s, plant, believed, cfg, REST_WITHIN)
        problem = optimum.Problem(plant, s.move.q0, qf, lam, s.move.qd0, plant_drive(s))
        guesses = []
        for r, mm in ((rec, m), (p.record, p.metrics)):
            T = mm["time_to_rest"] if math.isfinite(mm["time_to_rest"]) else REST_WITHIN
            guesses.append(optimum.guess_from_samples(r.t, r.q, r.qd, r.u, T, 2 * grid))
        first = optimum.Guess(p.first.T, np.array(p.first.x).reshape(-1, 6), np.array(p.first.u).reshape(-1, 3))
        best = None
        for n, guess in ((2 * grid, guesses[0]), (2 * grid, guesses[1]), (2 * grid, first), (first.u.shape[0], first)):
            sol = optimum.solve(problem, n, guess)
            if sol.success and (best is None or sol.cost(lam) < best.cost(lam)):
                best = sol
        J_opt, T_opt = (best.cost(lam), best.T) if best is not None else (math.nan, math.nan)
        bound = np.array(plant.u_max) * (1 + 1e-12)
        peak_ok = bool((np.abs(rec.u) <= bound).all() and (np.abs(p.record.u) <= bound).all())
        every = plus.make_context(cfg, replace(plus_config(with_plus(s)), starts=len(plus.STARTS)), believed)
        best_first = plus.first_plan(every, s.move.q0, s.move.qd0).plan
        out.append(MoveResult(s.name, s.plant.payload_mass, J_opt, T_opt, m, p.metrics, p.info(), peak_ok,
                              tuple(1e3 * v for v in p.replan_s), max(0.0, 1.0 - best_first.J / p.first.J)))
    return out


def _stats(values: list[float]) -> tuple[float, float, float]:
    v = np.array([x for x in values if math.isfinite(x)])
    if v.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.median(v)), float(np.percentile(v, 90)), float(v.max())


def study_lines(results: list[MoveResult], seed: int) -> list[str]:
    """The random-move table (Markdown)."""
    def ratios(key: str, field: str = "cost_to_rest") -> list[float]:
        return [getattr(r, key)[field] / r.J_opt if math.isfinite(r.J_opt) else math.nan for r in results]

    n_plus = ratios("plus")
    dead = [r.plus_info["cost_with_dead_time"] / r.J_opt for r in results]
    t_plus = [r.plus["time_to_rest"] / r.T_opt for r in results]
    rows = [("NMTF, J / J_opt", ratios("nmtf")), ("NMTF+, J / J_opt", n_plus),
            ("NMTF+, J with the first plan's dead time / J_opt", dead), ("NMTF+, time to rest / T_opt", t_plus),
            ("NMTF, time to rest / T_opt", [r.nmtf["time_to_rest"] / r.T_opt for r in results])]
    lines = ["| figure | median | p90 | worst |", "|---|---|---|---|"]
    for name, vals in rows:
        med, p90, worst = _stats(vals)
        lines.append(f"| {name} | {med:.3f} | {p90:.3f} | {worst:.3f} |")
    at_rest = {k: sum(math.isfinite(getattr(r, k)["time_to_rest"]) for r in results) for k in ("nmtf", "plus")}
    first = [r.plus_info["first_plan_ms"] for r in results]
    replan = np.array([v for r in results for v in r.replan_ms] or [math.nan])
    missed = sum(r.plus_info["missed"] for r in results)
    total = sum(r.plus_info["replans"] + r.plus_info["missed"] for r in results)
    loaded = sum(r.payload > 0 for r in results)
    gains = [r.other_starts_gain for r in results]
    won = sum(g > 1e-6 for g in gains)
    finite = [(v, r.label) for v, r in zip(n_plus, results, strict=True) if math.isfinite(v)]
    worst_value, worst_label = max(finite) if finite else (math.nan, "-")
    lines += ["", f"{len(results)} moves of seed {seed} ({loaded} with the full load); at rest within "
              f"{REST_WITHIN:g} s: NMTF {at_rest['nmtf']}, NMTF+ {at_rest['plus']}; no torque beyond its bound in "
              f"{sum(r.peak_ok for r in results)} of {len(results)} moves (both laws). NMTF+ first plan: median "
              f"{np.median(first):.1f} ms, worst {max(first):.1f} ms; re-plans: median {np.median(replan):.1f} ms, "
              f"p99 {np.percentile(replan, 99):.1f} ms, worst {replan.max():.1f} ms, {missed} of {total} missed "
              f"their budget. NMTF+'s worst move: {worst_label} ({worst_value:.3f}). The first plan's other two "
              f"starts (plan_starts = 3) would have lowered its predicted J in {won} of {len(results)} moves, by "
              f"at most {100 * max(gains, default=0.0):.2g} %."]
    return lines
