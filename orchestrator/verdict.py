"""How good a run was: the paper's own figures for its cases, and the coupled optimum's J and T for any move.

The optimum (``optimum``: the three joints' time-fuel problem, free final time, the same bounds and cost,
grids of 100 and 200 intervals warm-started from the run itself) takes a few seconds; it is kept on disk
(``<cache>/optima``) per move, payload, lambda and code, so a rerun reports it at once. It needs the ``optimal``
extra (casadi); without it the verdict says how to get it.

A disturbed run (an actuator fault or an external torque) is also judged against the hindsight bound
(``optimum.hindsight``): what the run spent until the disturbance ended plus the optimum from the state it
was then in, the honest reference for a controller that was not told of the disturbance.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import math
import tomllib
from importlib import resources
from typing import Any

import numpy as np

from . import disk_cache, mapping, optimum
from . import scenario as scenarios
from .metrics import MoveMetrics

GRID = 100  # the optimum's coarse grid (the fine one is 2 GRID), as `nmtf bench`'s default
BEATEN = 1e-3  # a run cheaper than the optimum by more than this share shows a local optimum: solve from the run


def reference() -> dict[str, Any]:
    """The paper's figures (``paper_results.toml``): Tables IV-VI."""
    return tomllib.loads((resources.files("orchestrator") / "paper_results.toml").read_text())


def paper_figures(s: scenarios.Scenario) -> dict[str, Any] | None:
    """Table IV's settling time (s) and overshoot (%) for a shipped Table IV case run as shipped; else None."""
    ref = reference()["table-iv"]
    if s.name not in ref["scenarios"] or s != _shipped(s.name):
        return None
    i = ref["scenarios"].index(s.name)
    return {"table": "IV", "settling_time_2pct": ref["settling_time"][i], "overshoot_pct": ref["overshoot_pct"][i]}


def _shipped(name: str) -> scenarios.Scenario | None:
    try:
        return scenarios.load(name)
    except scenarios.ScenarioError:
        return None


def optimum_figures(s: scenarios.Scenario, rec, m: MoveMetrics) -> dict[str, Any] | None:
    """The coupled optimum's J (N m s) and T (s) for this move and their ratios to the run's; None without casadi.

    ``rec`` (a ``master.Recording``) warm-starts the solver on a cache miss, and again where the run costs less than
    the optimum found so far (the solver is local: warm-started from one law's run it can settle in a worse optimum
    than another law reaches); the better of the two is kept, so the cache holds the best optimum found."""
    if importlib.util.find_spec("casadi") is None:
        return None
    drive = mapping.plant_drive(s)
    key = (s.move, mapping.plant_arm(s), s.controller.lam, GRID) + (() if drive.rigid else (drive,))
    path = disk_cache.entry("optima", key, _code_digest(), ".json")
    with disk_cache.exclusive(path):  # the points of one move (one per law, say) solve it once between them
        try:
            found = json.loads(path.read_text())
        except (OSError, ValueError):
            found = None
        beaten = (found is not None and found["success"] and math.isfinite(m.cost_to_rest)
                  and m.cost_to_rest < (1.0 - BEATEN) * found["J_opt"])
        if found is None or beaten:
            new = _solve(s, rec, m)
            if found is None or (new["success"] and new["J_opt"] < found["J_opt"]):
                found = new
                disk_cache.store(path, lambda f: json.dump(found, f))
    out = {**found, **ratios(found, m.cost_to_rest, m.time_to_rest)}
    if s.disturbed:
        out["hindsight"] = hindsight_figures(s, rec, m)
    out["rigid_plant"] = drive.ideal_dynamics
    out["lag_ignored"] = drive.time_constant != (0.0, 0.0, 0.0)
    return out


def ratios(optimum: dict[str, Any], cost_to_rest: float | None, time_to_rest: float | None) -> dict[str, float]:
    """A run's J / J_opt and T to rest / T_opt against ``optimum`` (NaN where the run has no such figure)."""
    def ratio(v: float | None, ref: float) -> float:
        return v / ref if v is not None and math.isfinite(v) else math.nan

    return {"J_ratio": ratio(cost_to_rest, optimum["J_opt"]), "T_ratio": ratio(time_to_rest, optimum["T_opt"])}


def hindsight_figures(s: scenarios.Scenario, rec, m: MoveMetrics) -> dict[str, Any]:
    """The hindsight bound of a disturbed run (N m s, s) and the run's J against it."""
    h = optimum.hindsight(mapping.plant_arm(s), s.move.q_target, s.controller.lam, rec.t, rec.column_block("q"),
                          rec.column_block("qd"), rec.column_block("u"), s.disturbance_end, GRID, m.time_to_rest,
                          mapping.plant_drive(s))
    return {"J": h.J, "T": h.T, "t": h.t, "incurred": h.incurred, "J_rest": h.J_rest, "success": h.success,
            "J_ratio": m.cost_to_rest / h.J if math.isfinite(m.cost_to_rest) else math.nan}


def _solve(s: scenarios.Scenario, rec, m: MoveMetrics) -> dict[str, Any]:
    plant = mapping.plant_arm(s)
    t, q, qd, u = rec.t, rec.column_block("q"), rec.column_block("qd"), rec.column_block("u")
    t_warm = m.time_to_rest if math.isfinite(m.time_to_rest) else float(t[-1])
    problem = optimum.Problem(plant, s.move.q0, s.move.q_target, s.controller.lam, s.move.qd0, mapping.plant_drive(s))
    coarse = optimum.solve(problem, GRID, optimum.guess_from_samples(t, q, qd, u, t_warm, GRID))
    fine = optimum.solve(problem, 2 * GRID, optimum.guess_from_solution(coarse) if coarse.success
                         else optimum.guess_from_samples(t, q, qd, u, t_warm, 2 * GRID))
    return {"J_opt": fine.cost(s.controller.lam), "T_opt": fine.T, "N": fine.N, "success": bool(fine.success),
            "status": fine.status}


@functools.cache
def _code_digest() -> str:
    """Of the code and solver the optimum comes from."""
    return disk_cache.code_digest(("orchestrator.optimum",), ("casadi",))


def lines(m: MoveMetrics, ours_paper: dict[str, Any] | None, opt: dict[str, Any] | None) -> list[str]:
    """What ``nmtf run`` prints after its metrics."""
    out = []
    if ours_paper is not None:
        os_ = ", ".join(f"{v:g}" for v in ours_paper["overshoot_pct"])
        ours = ", ".join(f"{v:.1f}" for v in m.overshoot_pct)
        out.append(f"paper (Table {ours_paper['table']})     settling 2 % {ours_paper['settling_time_2pct']:g} s "
                   f"(ours {m.settling_time_2pct:.3g} s); overshoot {os_} % (ours {ours} %)")
    if opt is None:
        out.append("against the optimum  pip install -e \".[optimal]\" (casadi) and rerun: J / J_opt and T / T_opt "
                   "for this move (solved once, cached)")
    elif not opt["success"]:
        out.append(f"against the optimum  the coupled optimum did not converge for this move ({opt['status']})")
    else:
        what = ("the coupled time-fuel optimum of this move" if opt.get("rigid_plant", True) else
                "the coupled time-fuel optimum of this move on this plant, its friction (Coulomb smoothed below "
                "0.01 rad/s) and motor inertia included" + ("; not its actuator lag" if opt.get("lag_ignored")
                                                            else ""))
        out.append(f"against the optimum  J / J_opt {_f(opt['J_ratio'])}, T to rest / T_opt {_f(opt['T_ratio'])} "
                   f"(J_opt {opt['J_opt']:.4g} N m s, T_opt {opt['T_opt']:.4g} s: {what})")
        h = opt.get("hindsight")
        if h is not None:
            out.append(f"against hindsight    J / J_bound {_f(h['J_ratio'])} (J_bound {h['J']:.4g} N m s: "
                       f"{h['incurred']:.4g} spent until the disturbance ended at {h['t']:.4g} s, plus the optimum "
                       f"{h['J_rest']:.4g} from the state then" + ("" if h["success"] else "; did not converge") + ")")
    return out


def _f(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.3g}"
