"""A study's summary (``summary.json``): per metric the count, median, p90 and worst over the points that have it,
how many points reached rest and how many failed, per group of the swept keys; with ``--optimum`` also J/J_opt and
T/T_opt, each point against the best optimum its move has in the study; and the comparison printed first."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from ..scenario import Scenario, point_label
from ..verdict import ratios
from .tables import fmt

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


def finite(v: Any) -> float | None:
    """``v`` as a float where it is a finite number, else None.

    Parameters
    ----------
    v : Any
        A value read from a summary (a number, NaN, None, ...).

    Returns
    -------
    float or None
        ``v``, in its own unit.
    """
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def distribution(values: Iterable[float]) -> dict[str, float | int | None]:
    """count, median, p90 and worst (the largest) of ``values``.

    Parameters
    ----------
    values : iterable of float
        One metric's finite values.

    Returns
    -------
    dict
        ``count`` (int); ``median``, ``p90``, ``worst`` (float, in the values' unit; None without values).
    """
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
        """Count one more point.

        Parameters
        ----------
        s : dict
            The point's summary.
        """
        self.points += 1
        self.failed += bool(s.get("error"))
        m = s.get("metrics") or {}
        self.at_rest += finite(m.get("time_to_rest")) is not None
        for key, (read, _) in SUMMARY_METRICS.items():
            v = finite(read(m)) if m else None
            if v is not None:
                self.columns[key].append(v)
        opt = s.get("optimum")
        if opt:
            self.solved += 1
            for key in OPTIMUM_METRICS:
                v = finite(opt.get(key))
                if v is not None:
                    self.ratios[key].append(v)

    def result(self) -> dict[str, Any]:
        """The counts and distributions so far.

        Returns
        -------
        dict
            ``points``, ``failed``, ``reached_rest``, ``metrics`` and, where optima were solved,
            ``against_the_optimum`` (:func:`summarize`).
        """
        out = {"points": self.points, "failed": self.failed, "reached_rest": self.at_rest,
               "metrics": {k: distribution(v) for k, v in self.columns.items()}}
        if self.solved:
            out["against_the_optimum"] = {"points": self.solved,
                                          **{k: distribution(v) for k, v in self.ratios.items()}}
        return out


def summarize(summaries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """summary.json's content for one set of points: points, failed, at rest, and each metric's distribution over
    the points with it (with the optimum: J/J_opt and T/T_opt's).

    Parameters
    ----------
    summaries : iterable of dict
        The points' summaries.

    Returns
    -------
    dict
        ``points``, ``failed``, ``reached_rest`` (int); ``metrics``: per :data:`SUMMARY_METRICS` key its
        :func:`distribution` (times in s, J and fuel in N m s, overshoot in %); with the optimum also
        ``against_the_optimum``: its ``points`` and the distributions of ``J_ratio`` and ``T_ratio``.
    """
    tally = _Tally()
    for s in summaries:
        tally.add(s)
    return tally.result()


def group_of(s: Scenario, summary: dict[str, Any]) -> dict[str, Any]:
    """The point's group: its values of the swept keys (not its random move).

    Parameters
    ----------
    s : Scenario
        The study.
    summary : dict
        The point's summary.

    Returns
    -------
    dict
        Swept key -> the point's value, in the sweep's order ({} for a study that sweeps nothing).
    """
    return {k: summary["assignment"][k] for k in s.sweep}


def group_label(s: Scenario, summary: dict[str, Any]) -> str:
    """:func:`group_of` as the label the summary, figures and report show (the study's name for a study that
    sweeps nothing).

    Parameters
    ----------
    s : Scenario
        The study.
    summary : dict
        The point's summary.

    Returns
    -------
    str
        ``key=value, ...`` or the study's name.
    """
    return point_label(group_of(s, summary)) or s.name


def grouped(s: Scenario, summaries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """summary.json: for a study that sweeps keys, the totals and one entry per group (per combination of the swept
    keys' values, in the sweep's order), pooled distributions left out (a median over two laws describes neither);
    for a study that sweeps nothing (random moves only), the one set's :func:`summarize`.

    Parameters
    ----------
    s : Scenario
        The study.
    summaries : iterable of dict
        The points' summaries.

    Returns
    -------
    dict
        Sweeping: ``points``, ``failed``, ``reached_rest``, ``grouped_by`` (the swept keys) and ``groups`` (each
        its ``group``, ``label`` and :func:`summarize`); else :func:`summarize`.
    """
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
    worst of J/J_opt (where the optimum was solved), time to rest and fuel.

    Parameters
    ----------
    summary : dict
        :func:`grouped`'s.

    Returns
    -------
    tuple of (list of str, list of list of str)
        The header (time to rest in s, fuel in N m s) and one row per group ("all points" for a study without
        groups), the numbers as :func:`.tables.fmt` writes them.
    """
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
    """:func:`comparison_rows` as aligned text for the terminal.

    Parameters
    ----------
    summary : dict
        :func:`grouped`'s.

    Returns
    -------
    list of str
        The header's line, then one per group.
    """
    header, rows = comparison_rows(summary)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in [header, *rows]]


def _optimum_key(s: Scenario, summary: dict[str, Any]) -> str:
    """What a point's optimum depends on: its move and the swept keys other than the controller's (lambda aside)."""
    shared = {k: v for k, v in summary.get("assignment", {}).items()
              if k == "controller.lam" or not k.startswith("controller.")}
    return json.dumps([summary.get("move"), shared], sort_keys=True)


def best_optima(s: Scenario, summaries: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per optimum (:func:`_optimum_key`), the best one the study's points found: the solver is local, and the
    points of one move (one per law) may each have settled in another.

    Parameters
    ----------
    s : Scenario
        The study.
    summaries : iterable of dict
        The points' summaries.

    Returns
    -------
    dict of str to dict
        Optimum key -> the successful optimum of least J_opt (N m s) among the points that share it.
    """
    best: dict[str, dict[str, Any]] = {}
    for x in summaries:
        opt = x.get("optimum") or {}
        if opt.get("success") and finite(opt.get("J_opt")) is not None:
            key = _optimum_key(s, x)
            if key not in best or opt["J_opt"] < best[key]["J_opt"]:
                best[key] = opt
    return best


def with_best_optimum(s: Scenario, summary: dict[str, Any], best: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The point's summary against the best optimum its move has in the study (J_opt, T_opt and the ratios
    recomputed where another point found a better one).

    Parameters
    ----------
    s : Scenario
        The study.
    summary : dict
        The point's summary.
    best : dict of str to dict
        :func:`best_optima`'s.

    Returns
    -------
    dict
        ``summary`` itself where its optimum is the best (or it has none), else a copy whose ``optimum`` has the
        better J_opt (N m s), T_opt (s), N and status, the ratios recomputed, and ``from_another_point`` (an
        optimum of its own without a finite J_opt, one whose solve failed, is beaten by any).
    """
    opt = summary.get("optimum")
    b = best.get(_optimum_key(s, summary)) if opt else None
    own = finite(opt.get("J_opt")) if opt else None  # a failed solve's NaN, or None once read back from its file
    if b is None or not b["J_opt"] < (math.inf if own is None else own):
        return summary
    m = summary.get("metrics") or {}
    better = {**opt, "J_opt": b["J_opt"], "T_opt": b["T_opt"], "N": b.get("N"), "status": b.get("status"),
              **ratios(b, finite(m.get("cost_to_rest")), finite(m.get("time_to_rest"))),
              "from_another_point": True}
    return {**summary, "optimum": better}
