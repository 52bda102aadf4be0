"""One benchmark case run: NMTF and NMTF+ in process, the optimum and the minimum time (CasADi), the planners
tracked by computed torque; every row's metrics from a record of the plant."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from nmtf_controller.choices import NMTF_PLUS
from puma_plant import dynamics
from puma_plant.params import Puma600, load_puma600

from .. import optimum
from .. import scenario as scenarios
from ..cosim.inprocess import run_inprocess
from ..mapping import believed_arm, controller_config, plant_arm, plant_drive
from . import DEFAULT_GRID, nmtf_plus, planners, tracking
from .cases import BenchCase, CaseResult, Log, Row, have, metrics

MIN_RECORD = 1.0  # s, every record is at least this long (and 0.5 s past a plan's end)


def _inverse_dynamics_guess(ref: planners.Reference, arm: Puma600, N: int):
    """A guess for the NLP from a planned reference: its states at the nodes, D q'' + h + g at mid-interval."""
    model = dynamics.ArmModel.from_params(arm)
    nodes = np.linspace(0.0, ref.duration, N + 1)
    x = np.array([np.concatenate(ref.sample(t)[:2]) for t in nodes])
    u = np.zeros((N, 3))
    for k in range(N):
        q, qd, qdd = ref.sample(0.5 * (nodes[k] + nodes[k + 1]))
        (d11, d12, d13, d22, d23, d33), f = dynamics.mass_and_bias(model, tuple(q), tuple(qd))
        tau = np.array([d11 * qdd[0] + d12 * qdd[1] + d13 * qdd[2], d12 * qdd[0] + d22 * qdd[1] + d23 * qdd[2],
                        d13 * qdd[0] + d23 * qdd[1] + d33 * qdd[2]]) + np.array(f)
        u[k] = np.clip(tau, -np.array(arm.u_max), np.array(arm.u_max))
    return optimum.Guess(ref.duration, x, u)


def _solution_info(sol) -> dict[str, Any]:
    return {"N": sol.N, "substeps": sol.substeps, "T": sol.T, "objective": sol.objective, "status": sol.status,
            "success": sol.success, "iterations": sol.iterations, "seconds": sol.seconds}


def run_case(case: BenchCase, grid: int = DEFAULT_GRID, optimal: bool = True, peers: bool = True,
             min_time_cache: dict | None = None, log: Log = lambda _m: None) -> CaseResult:
    """Every method on one case (module docstring)."""
    started = time.perf_counter()
    s = case.scenario
    plant, believed = plant_arm(s), believed_arm(s)
    q0, qd0, qf = s.move.q0, s.move.qd0, s.move.q_target
    lam, dt = s.controller.lam, s.controller.sample_period
    notes: list[str] = []
    rows: list[Row] = []
    convergence: list[dict[str, Any]] = []
    t_end = max(s.run.end_time, MIN_RECORD)

    log(f"{case.label}: NMTF")
    cfg = controller_config(s)
    rec = run_inprocess(plant, believed, cfg, q0, qd0, t_end, s.plant.max_step)
    m = metrics(rec.t, rec.q, rec.qd, rec.u, qf, lam, plant.u_max)
    rows.append(Row(f"NMTF (λ = {lam:g})", "nmtf", m, lam))
    if have("casadi"):
        log(f"{case.label}: NMTF+")
        try:
            p = nmtf_plus.run_plus(s, plant, believed, cfg, t_end)
            rows.append(Row(f"NMTF+ (λ = {lam:g}, re-plan every {s.controller.replan_period * 1e3:g} ms)", NMTF_PLUS,
                            p.metrics,
                            lam, p.info()))
        except ValueError as exc:  # no first plan: reported, not hidden
            notes.append(f"NMTF+ did not run on {case.label}: {exc}")
    else:
        notes.append("NMTF+ left out: CasADi is not installed (pip install .[optimal])")

    result = CaseResult(case.label, s.description, lam, dt, rows, convergence, notes, 0.0)
    if optimal and have("casadi"):
        _optimum_rows(result, plant, s, rec, m, grid, min_time_cache, log)
    elif optimal:
        notes.append("optimum and minimum time left out: CasADi is not installed (pip install .[optimal])")

    log(f"{case.label}: planners + computed torque")
    limits = planners.best_global_limits(q0, qf, planners.full_load_worst_case(load_puma600()))
    refs = [planners.trapezoid(q0, qf, limits)]
    if peers and have("toppra") and have("ruckig"):
        refs += [planners.toppra_reference(q0, qf, believed), planners.ruckig_reference(q0, qf, limits)]
    elif peers:
        notes.append("TOPP-RA and Ruckig left out: toppra/ruckig are not installed (pip install .[peers])")
    labels = {"trapezoid": "trapezoid, global bounds + CT", "TOPP-RA": "TOPP-RA, exact torque + CT",
              "Ruckig": "Ruckig, global bounds + CT"}
    for ref in refs:
        tr = tracking.track(plant, believed, ref, q0, qd0, dt, max(t_end, ref.duration + 0.5),
                            max_step=s.plant.max_step)
        mm = metrics(tr.t, tr.q, tr.qd, tr.u, qf, lam, plant.u_max)
        info = {"plan_duration": ref.duration, "plan_seconds": ref.plan_seconds,
                "saturated_samples": int(tr.saturated.any(axis=1).sum()), **ref.info}
        rows.append(Row(labels[ref.name], "baseline", mm, lam, info))
    result.seconds = time.perf_counter() - started
    return result


def _optimum_rows(result: CaseResult, plant: Puma600, s: scenarios.Scenario, rec, m_nmtf: dict, grid: int,
                  min_time_cache: dict | None, log: Log) -> None:
    q0, qd0, qf, lam = s.move.q0, s.move.qd0, s.move.q_target, s.controller.lam
    t_warm = m_nmtf["time_to_rest"] if math.isfinite(m_nmtf["time_to_rest"]) else float(rec.t[-1])
    drive = plant_drive(s)
    problem = optimum.Problem(plant, q0, qf, lam, qd0, drive)
    sols = {}
    for N in (grid, 2 * grid):
        log(f"{result.label}: optimum, N = {N}")
        sols[N] = optimum.solve(problem, N, optimum.guess_from_samples(rec.t, rec.q, rec.qd, rec.u, t_warm, N))
    log(f"{result.label}: optimum from a second start (trapezoid), N = {grid}")
    lim = planners.best_global_limits(q0, qf, planners.full_load_worst_case(load_puma600()))
    cold = optimum.solve(problem, grid, _inverse_dynamics_guess(planners.trapezoid(q0, qf, lim), plant, grid))
    fine = sols[2 * grid]
    rp, rp_fine = optimum.replay(fine), optimum.replay(fine, optimum.FINE_STEP)
    mo = metrics(rp.t, rp.q, rp.qd, rp.u, qf, lam, plant.u_max)
    result.J_opt, result.T_opt = fine.cost(lam), fine.T  # J of the input itself (= the replay's J to rest)
    result.rows.append(Row(f"optimum, time-fuel (N = {fine.N})", "optimum", mo, lam, _solution_info(fine)))
    result.convergence.append({
        "problem": "time-fuel", "coarse": _solution_info(sols[grid]), "fine": _solution_info(fine),
        "second_start": _solution_info(cold),
        "replay_end_error_deg": rp.end_error_deg, "replay_end_speed_deg_s": rp.end_speed_deg_s,
        "fine_replay_end_error_deg": rp_fine.end_error_deg, "fine_replay_end_speed_deg_s": rp_fine.end_speed_deg_s,
    })
    key = (plant, q0, qd0, qf, drive)
    cache = min_time_cache if min_time_cache is not None else {}
    if key not in cache:
        mt = optimum.Problem(plant, q0, qf, None, qd0, drive)
        mts = {}
        for N in (grid, 2 * grid):
            log(f"{result.label}: minimum time, N = {N}")
            mts[N] = optimum.solve(mt, N, optimum.guess_from_solution(sols[N]))
        cache[key] = mts
    mts = cache[key]
    mt_fine = mts[2 * grid]
    rp_mt, rp_mt_fine = optimum.replay(mt_fine), optimum.replay(mt_fine, optimum.FINE_STEP)
    result.T_min = mt_fine.T
    result.rows.append(Row(f"minimum time (N = {mt_fine.N})", "min-time",
                           metrics(rp_mt.t, rp_mt.q, rp_mt.qd, rp_mt.u, qf, lam, plant.u_max), lam,
                           _solution_info(mt_fine)))
    result.convergence.append({
        "problem": "minimum time", "coarse": _solution_info(mts[grid]), "fine": _solution_info(mt_fine),
        "replay_end_error_deg": rp_mt.end_error_deg, "replay_end_speed_deg_s": rp_mt.end_speed_deg_s,
        "fine_replay_end_error_deg": rp_mt_fine.end_error_deg,
        "fine_replay_end_speed_deg_s": rp_mt_fine.end_speed_deg_s,
    })
