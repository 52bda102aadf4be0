"""What a study (``nmtf sweep``: a sweep, random moves, or both) writes once its points are done.

- ``<name>_table.csv``: one row per point, in study order, streamed from the point files (and ``.md`` as well for
  studies of at most ``MARKDOWN_MAX`` points, with the scenario's title and fixed settings);
- ``summary.json``: per metric the count, median, p90 and worst over the points that have it, and how many
  points reached rest and how many failed; with ``--optimum`` also the distributions of J/J_opt and T/T_opt;
- figures for a study of several points: histograms of time to rest and of J, and fuel against time to rest
  (one dot per point); for a lambda sweep, the time-fuel trade-off (``plots.tradeoff_figure``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from . import results
from .scenario import Scenario, point_label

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


class _Tally:
    """The running counts and metric values of a set of points (one group, or the whole study)."""

    def __init__(self) -> None:
        self.columns: dict[str, list[float]] = {k: [] for k in SUMMARY_METRICS}
        self.ratios: dict[str, list[float]] = {k: [] for k in OPTIMUM_METRICS}
        self.points = self.failed = self.at_rest = self.solved = 0

    def add(self, s: dict[str, Any]) -> None:
        self.points += 1
        self.failed += bool(s.get("error"))
        m = s.get("metrics") or {}
        self.at_rest += _finite(m.get("time_to_rest")) is not None
        for key, (read, _) in SUMMARY_METRICS.items():
            v = _finite(read(m)) if m else None
            if v is not None:
                self.columns[key].append(v)
        opt = s.get("optimum")
        if opt:
            self.solved += 1
            for key in OPTIMUM_METRICS:
                v = _finite(opt.get(key))
                if v is not None:
                    self.ratios[key].append(v)

    def result(self) -> dict[str, Any]:
        out = {"points": self.points, "failed": self.failed, "reached_rest": self.at_rest,
               "metrics": {k: distribution(v) for k, v in self.columns.items()}}
        if self.solved:
            out["against_the_optimum"] = {"points": self.solved,
                                          **{k: distribution(v) for k, v in self.ratios.items()}}
        return out


def summarize(summaries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """summary.json's content for one set of points: points, failed, at rest, and each metric's distribution over
    the points with it (with the optimum: J/J_opt and T/T_opt's)."""
    tally = _Tally()
    for s in summaries:
        tally.add(s)
    return tally.result()


def group_of(s: Scenario, summary: dict[str, Any]) -> dict[str, Any]:
    """The point's group: its values of the swept keys (not its random move)."""
    return {k: summary["assignment"][k] for k in s.sweep}


def group_label(s: Scenario, summary: dict[str, Any]) -> str:
    """:func:`group_of` as the label the summary, figures and report show (the study's name for a study that
    sweeps nothing)."""
    return point_label(group_of(s, summary)) or s.name


def grouped(s: Scenario, summaries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """summary.json: for a study that sweeps keys, the totals and one entry per group (per combination of the swept
    keys' values, in the sweep's order), pooled distributions left out (a median over two laws describes neither);
    for a study that sweeps nothing (random moves only), the one set's :func:`summarize`."""
    if not s.sweep:
        return summarize(summaries)
    tallies: dict[str, tuple[dict[str, Any], _Tally]] = {}
    total = _Tally()
    for x in summaries:
        label = group_label(s, x)
        if label not in tallies:
            tallies[label] = (group_of(s, x), _Tally())
        tallies[label][1].add(x)
        total.add(x)
    order = [point_label(dict(zip(s.sweep, combo, strict=True)))
             for combo in itertools.product(*s.sweep.values())]
    groups = [{"group": tallies[label][0], "label": label, **tallies[label][1].result()}
              for label in order if label in tallies]
    return {"points": total.points, "failed": total.failed, "reached_rest": total.at_rest,
            "grouped_by": list(s.sweep), "groups": groups}


def comparison_rows(summary: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The study's comparison (its end's first words): per group the points at rest, then the median, p90 and
    worst of J/J_opt (where the optimum was solved), time to rest and fuel."""
    from .sweep import fmt

    groups = summary.get("groups") or [{"label": "all points", **summary}]
    with_opt = any("against_the_optimum" in g for g in groups)
    header = ["group", "at rest", *(["J/J_opt median", "p90", "worst"] if with_opt else []),
              "time to rest (s) median", "p90", "worst", "fuel (N m s) median", "p90", "worst"]

    def three(d: dict[str, Any] | None) -> list[str]:
        d = d or {}
        return [fmt(d.get(k)) for k in ("median", "p90", "worst")]

    rows = []
    for g in groups:
        opt = three((g.get("against_the_optimum") or {}).get("J_ratio")) if with_opt else []
        rows.append([g["label"], f"{g['reached_rest']} / {g['points']}", *opt,
                     *three(g["metrics"]["time_to_rest"]), *three(g["metrics"]["fuel_to_rest"])])
    return header, rows


def comparison_lines(summary: dict[str, Any]) -> list[str]:
    """:func:`comparison_rows` as aligned text for the terminal."""
    header, rows = comparison_rows(summary)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in [header, *rows]]


def _optimum_key(s: Scenario, summary: dict[str, Any]) -> str:
    """What a point's optimum depends on: its move and the swept keys other than the controller's (lambda aside)."""
    import json

    shared = {k: v for k, v in summary.get("assignment", {}).items()
              if k == "controller.lam" or not k.startswith("controller.")}
    return json.dumps([summary.get("move"), shared], sort_keys=True)


def best_optima(s: Scenario, summaries: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per optimum (:func:`_optimum_key`), the best one the study's points found: the solver is local, and the
    points of one move (one per law) may each have settled in another."""
    best: dict[str, dict[str, Any]] = {}
    for x in summaries:
        opt = x.get("optimum") or {}
        if opt.get("success") and _finite(opt.get("J_opt")) is not None:
            key = _optimum_key(s, x)
            if key not in best or opt["J_opt"] < best[key]["J_opt"]:
                best[key] = opt
    return best


def with_best_optimum(s: Scenario, summary: dict[str, Any], best: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The point's summary against the best optimum its move has in the study (J_opt, T_opt and the ratios
    recomputed where another point found a better one)."""
    opt = summary.get("optimum")
    b = best.get(_optimum_key(s, summary)) if opt else None
    if b is None or not b["J_opt"] < opt.get("J_opt", math.inf):
        return summary
    from .verdict import ratios

    m = summary.get("metrics") or {}
    better = {**opt, "J_opt": b["J_opt"], "T_opt": b["T_opt"], "N": b.get("N"), "status": b.get("status"),
              **ratios(b, _finite(m.get("cost_to_rest")), _finite(m.get("time_to_rest"))),
              "from_another_point": True}
    return {**summary, "optimum": better}


def write_study(out_dir: Path, s: Scenario, summaries: list[dict[str, Any]], replay: str | None = None,
                extra_figures: Iterable[Path] = ()) -> list[Path]:
    """The table (CSV, and Markdown for small studies), summary.json, the figures and ``report.html`` (its
    worst points replayed by ``replay --point N``; default ``nmtf run <name>``); the paths written.
    ``summaries`` is :func:`orchestrator.sweep.run_sweep`'s list, or [] for a study too large to hold: then
    everything is streamed from the point files."""
    from .report import write_report
    from .sweep import iter_summaries, write_table

    def read() -> Iterable[dict[str, Any]]:
        return summaries if summaries else iter_summaries(out_dir, s)

    best = best_optima(s, read())

    def again() -> Iterable[dict[str, Any]]:
        return (with_best_optimum(s, x, best) for x in read())

    files = write_table(out_dir, s, again(), markdown=s.n_points() <= MARKDOWN_MAX)
    summary = grouped(s, again())
    files.append(results.write_json(out_dir / "summary.json", summary))
    figures = [*(_figures(out_dir, s, again()) if s.n_points() > 1 else []), *extra_figures]
    files += figures
    files.append(write_report(out_dir, s, summary, again(), figures, replay or f"nmtf run {s.name}"))
    return files


def _figures(out_dir: Path, s: Scenario, summaries: Iterable[dict[str, Any]]) -> list[Path]:
    """The distributions (histograms, all points), and per group the CDFs and, where the moves differ, J/J_opt
    against the move's size."""
    from .plots import cdf_figure, scatter_figure, study_figure

    t, j, fuel = [], [], []
    groups: dict[str, dict[str, list[float]]] = {}
    for i, x in enumerate(summaries):
        m = x.get("metrics") or {}
        t.append(_finite(m.get("time_to_rest")) or math.nan)
        j.append(_finite(m.get("cost_to_rest")) or math.nan)
        fuel.append(_finite(m.get("fuel_to_rest")) or math.nan)
        g = groups.setdefault(group_label(s, x), {"J": [], "ratio": [], "time": [], "size": [], "index": []})
        g["J"].append(j[-1])
        g["time"].append(t[-1])
        g["ratio"].append(_finite((x.get("optimum") or {}).get("J_ratio")) or math.nan)
        g["size"].append(_finite((x.get("move") or {}).get("size_deg")) or math.nan)
        g["index"].append(x.get("index", i))
    arrays = {label: {k: np.array(v, dtype=float) for k, v in g.items()} for label, g in groups.items()}
    title = f"{s.name}: {len(t)} points" + (f", by {', '.join(s.sweep)}" if s.sweep else "")
    files = [study_figure(out_dir / f"{s.name}_distribution.png", np.array(t), np.array(j), np.array(fuel),
                          f"{s.name}: {len(t)} points"),
             cdf_figure(out_dir / f"{s.name}_cdf.png", arrays, title)]
    sizes = np.concatenate([g["size"] for g in arrays.values()])
    if np.isfinite(sizes).any() and np.nanmax(sizes) - np.nanmin(sizes) > 1e-9:
        files.append(scatter_figure(out_dir / f"{s.name}_scatter.png", arrays, title))
    return files
