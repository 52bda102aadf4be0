"""``nmtf bench``: NMTF against the true optimum and the conventional planners, one Markdown report.

For each case (a shipped scenario or a .toml file, ``NAME@LAM`` overriding lambda, sweeps expanded):

- **NMTF**: ``orchestrator.cosim.inprocess.run_inprocess`` with the scenario's controller settings (equal to the FMU
  co-simulation bit for bit);
- **optimum (time-fuel)** and **minimum time**: ``orchestrator.optimum`` on grids N and 2N (needs the ``optimal``
  extra), the 2N solution replayed on the plant gives the row;
- **trapezoid + CT**, **TOPP-RA + CT**, **Ruckig + CT**: ``bench.planners`` references tracked by
  ``bench.tracking`` at the scenario's sample period (TOPP-RA and Ruckig need the ``peers`` extra).

Every row's figures come from ``orchestrator.metrics.move_metrics`` on a record of the plant. Parts whose extra
is missing are left out of the report with a note saying which extra to install. Nothing here passes or fails:
the report states the numbers.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..results import json_ready
from . import DEFAULT_GRID, nmtf_plus, robustness
from .cases import CaseResult, Log, cases_from_args, have
from .machine import environment
from .markdown import render, update_doc
from .run import run_case
from .timing import online_costs

RANDOM_SEED = 1  # the random-move study's seed


def to_json(results: list[CaseResult], costs, env) -> dict[str, Any]:
    cases = []
    for r in results:
        cases.append({"label": r.label, "lam": r.lam, "sample_period": r.sample_period, "J_opt": r.J_opt,
                      "T_opt": r.T_opt, "T_min": r.T_min, "seconds": r.seconds, "notes": r.notes,
                      "rows": [{"method": x.method, "kind": x.kind, "metrics": x.metrics,
                                "fuel_to_rest": x.fuel_to_rest, "info": x.info} for x in r.rows],
                      "convergence": r.convergence})
    return json_ready({"environment": env, "cases": cases, "online_cost": costs})


def run_bench(args: Sequence[str], out_dir: Path, doc: Path | None = None, grid: int = DEFAULT_GRID,
              optimal: bool = True, timing: bool = True, fmu_path: Path | None = None, episodes: int = 5,
              command: str = "nmtf bench", log: Log = lambda _m: None, random_moves: int = 0,
              robust: bool = False) -> tuple[str, list[Path]]:
    """Run every case (and ``random_moves`` seeded random moves, with CasADi; with ``robust`` the robustness
    table, and the random moves again with the start-value host), write ``bench.md`` and ``bench.json`` into
    out_dir (and the doc region); return the Markdown and the files written."""
    started = time.perf_counter()
    cases = cases_from_args(args)
    cache: dict = {}
    results = [run_case(c, grid, optimal, True, cache, log) for c in cases]
    study, random_lines = [], None
    if random_moves and optimal and have("casadi"):
        study = nmtf_plus.study(nmtf_plus.random_moves(random_moves, RANDOM_SEED), grid, log)
        random_lines = nmtf_plus.study_lines(study, RANDOM_SEED)
    robust_rows, robust_lines, start_study = [], None, []
    if robust and optimal and have("casadi"):
        robust_rows = robustness.study(grid, log)
        robust_lines = robustness.lines(robust_rows)
        if random_moves:
            moves = [dataclasses.replace(m, run=dataclasses.replace(m.run, initial_inputs="start-values"))
                     for m in nmtf_plus.random_moves(random_moves, RANDOM_SEED)]
            start_study = nmtf_plus.study(moves, grid, log)
            robust_lines += ["", "The same random moves with the start-value host:", "",
                             *nmtf_plus.study_lines(start_study, RANDOM_SEED)]
    costs = online_costs(fmu_path, episodes, log=log) if timing else None
    solves = [c["fine"]["seconds"] for r in results for c in r.convergence if c["problem"] == "time-fuel"]
    if costs is not None and solves:
        costs.append({"what": "time-fuel optimum (CasADi + IPOPT, 2N grid), offline", "median_us": None,
                      "p99_us": None, "once_ms": 1e3 * float(np.median(solves)),
                      "note": f"median over the {len(solves)} cases; open loop, no feedback"})
    env = environment()
    text = render(results, costs, env, command, time.perf_counter() - started, grid, random_lines, robust_lines)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, js = out_dir / "bench.md", out_dir / "bench.json"
    md.write_text("# nmtf bench\n\n" + text + "\n")
    data = to_json(results, costs, env)
    data["random_moves"] = json_ready([dataclasses.asdict(m) for m in study])
    data["robustness"] = json_ready([dataclasses.asdict(r) for r in robust_rows])
    data["random_moves_start_values"] = json_ready([dataclasses.asdict(m) for m in start_study])
    js.write_text(json.dumps(data, indent=1))
    files = [md, js]
    if doc is not None:
        update_doc(doc, text)
        files.append(doc)
    return text, files
