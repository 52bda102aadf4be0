"""What a study (``nmtf sweep``: a sweep, random moves, or both) writes once its points are done.

- ``<name>_table.csv``: one row per point, in study order, streamed from the point files (and ``.md`` as well for
  studies of at most ``MARKDOWN_MAX`` points, with the scenario's title and fixed settings);
- ``summary.json``: per metric the count, median, p90 and worst over the points that have it, and how many
  points reached rest and how many failed; with ``--optimum`` also the distributions of J/J_opt and T/T_opt;
- figures for a study of several points: histograms of time to rest and of J, and fuel against time to rest
  (one dot per point); for a lambda sweep, the time-fuel trade-off (``plots.tradeoff_figure``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from . import results
from .scenario import Scenario

MARKDOWN_MAX = 1000
# summary.json: metric -> how to read it from a point's metrics, and whether larger is worse
SUMMARY_METRICS = {
    "time_to_rest": (lambda m: m.get("time_to_rest"), True),
    "cost_to_rest": (lambda m: m.get("cost_to_rest"), True),
    "fuel_to_rest": (lambda m: m.get("fuel_to_rest"), True),
    "settling_time_2pct": (lambda m: m.get("settling_time_2pct"), True),
    "overshoot_max_pct": (lambda m: max(m["overshoot_pct"]) if m.get("overshoot_pct") else None, True),
    "peak_torque_ratio": (lambda m: max(m["peak_torque_ratio"]) if m.get("peak_torque_ratio") else None, True),
}
OPTIMUM_METRICS = ("J_ratio", "T_ratio")  # with --optimum: J / J_opt and T to rest / T_opt


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def distribution(values: Iterable[float]) -> dict[str, float | int | None]:
    """count, median, p90 and worst (the largest) of ``values``."""
    a = np.fromiter(values, dtype=float)
    if not a.size:
        return {"count": 0, "median": None, "p90": None, "worst": None}
    return {"count": int(a.size), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "worst": float(a.max())}


def summarize(summaries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """summary.json's content: points, failed, at rest, and each metric's distribution over the points with it."""
    columns: dict[str, list[float]] = {k: [] for k in SUMMARY_METRICS}
    ratios: dict[str, list[float]] = {k: [] for k in OPTIMUM_METRICS}
    points = failed = at_rest = solved = 0
    for s in summaries:
        points += 1
        failed += bool(s.get("error"))
        m = s.get("metrics") or {}
        at_rest += _finite(m.get("time_to_rest")) is not None
        for key, (read, _) in SUMMARY_METRICS.items():
            v = _finite(read(m)) if m else None
            if v is not None:
                columns[key].append(v)
        opt = s.get("optimum")
        if opt:
            solved += 1
            for key in OPTIMUM_METRICS:
                v = _finite(opt.get(key))
                if v is not None:
                    ratios[key].append(v)
    out = {"points": points, "failed": failed, "reached_rest": at_rest,
           "metrics": {k: distribution(v) for k, v in columns.items()}}
    if solved:
        out["against_the_optimum"] = {"points": solved, **{k: distribution(v) for k, v in ratios.items()}}
    return out


def write_study(out_dir: Path, s: Scenario, summaries: list[dict[str, Any]]) -> list[Path]:
    """The table (CSV, and Markdown for small studies), summary.json and the figures; the paths written.
    ``summaries`` is :func:`orchestrator.sweep.run_sweep`'s list, or [] for a study too large to hold: then
    everything is streamed from the point files."""
    from .sweep import iter_summaries, write_table

    def again() -> Iterable[dict[str, Any]]:
        return summaries if summaries else iter_summaries(out_dir, s)

    files = write_table(out_dir, s, again(), markdown=s.n_points() <= MARKDOWN_MAX)
    files.append(results.write_json(out_dir / "summary.json", summarize(again())))
    if s.n_points() > 1:
        files += _figures(out_dir, s, again())
    return files


def _figures(out_dir: Path, s: Scenario, summaries: Iterable[dict[str, Any]]) -> list[Path]:
    from .plots import study_figure

    t, j, fuel = [], [], []
    for x in summaries:
        m = x.get("metrics") or {}
        t.append(_finite(m.get("time_to_rest")) or math.nan)
        j.append(_finite(m.get("cost_to_rest")) or math.nan)
        fuel.append(_finite(m.get("fuel_to_rest")) or math.nan)
    return [study_figure(out_dir / f"{s.name}_distribution.png", np.array(t), np.array(j), np.array(fuel),
                         f"{s.name}: {len(t)} points")]
