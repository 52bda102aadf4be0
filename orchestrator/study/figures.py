"""A study's figures: histograms of time to rest and of J, fuel against time to rest (one dot per point), and per
group the CDFs and, where the moves differ, J/J_opt against the move's size."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..plots import cdf_figure, scatter_figure, study_figure
from ..scenario import Scenario
from .summary import finite, group_label


def _value(v: Any) -> float:
    """``v`` where it is a finite number (0.0 included), else NaN: what the figures leave out."""
    f = finite(v)
    return math.nan if f is None else f


def write_figures(out_dir: Path, s: Scenario, summaries: Iterable[dict[str, Any]]) -> list[Path]:
    """The distributions (histograms, all points), and per group the CDFs and, where the moves differ, J/J_opt
    against the move's size.

    Parameters
    ----------
    out_dir : Path
        Where the figures go.
    s : Scenario
        The study (its name and swept keys name the files and titles).
    summaries : iterable of dict
        The points' summaries.

    Returns
    -------
    list of Path
        ``<name>_distribution.png``, ``<name>_cdf.png`` and, where the moves' sizes differ, ``<name>_scatter.png``.
    """
    t, j, fuel = [], [], []
    groups: dict[str, dict[str, list[float]]] = {}
    for i, x in enumerate(summaries):
        m = x.get("metrics") or {}
        t.append(_value(m.get("time_to_rest")))
        j.append(_value(m.get("cost_to_rest")))
        fuel.append(_value(m.get("fuel_to_rest")))
        g = groups.setdefault(group_label(s, x), {"J": [], "ratio": [], "time": [], "size": [], "index": []})
        g["J"].append(j[-1])
        g["time"].append(t[-1])
        g["ratio"].append(_value((x.get("optimum") or {}).get("J_ratio")))
        g["size"].append(_value((x.get("move") or {}).get("size_deg")))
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
