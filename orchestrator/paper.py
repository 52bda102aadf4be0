"""The paper's Tables IV-VI reproduced by co-simulation, with the paper's numbers beside ours."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import scenario as scenarios

if TYPE_CHECKING:  # the sweep (and its process pool) is imported when a table is built, not by `nmtf --help`
    from .sweep import ProgressFn

TABLES = ("table-iv", "table-v", "table-vi")


def reference() -> dict[str, Any]:
    """The paper's figures (``paper_results.toml``)."""
    return tomllib.loads((resources.files("orchestrator") / "paper_results.toml").read_text())


def _diff(ours: float | None, theirs: float) -> float | None:
    return None if ours is None else ours - theirs


def _overshoot_cells(m: dict | None, paper: list[float]) -> list[Any]:
    cells = []
    for j in range(3):
        ours = m["overshoot_pct"][j] if m else None
        cells += [ours, paper[j], _diff(ours, paper[j])]
    return cells


_OS_HEADER = [f"{w} j{j}" for j in (1, 2, 3) for w in ("overshoot % ours", "paper", "diff")]


def table_iv(out_dir: Path, fmus: dict[str, Path], workers: int | None, progress: ProgressFn | None):
    from .sweep import run_sweep, write_markdown_csv

    ref = reference()["table-iv"]
    header = ["case", "settling 2% (s) ours", "paper", "diff", *_OS_HEADER, "time to rest (s)", "J (N m s)"]
    rows = []
    for name, ts, os_ in zip(ref["scenarios"], ref["settling_time"], ref["overshoot_pct"], strict=True):
        (summary,) = run_sweep(scenarios.load(name), out_dir / name, fmus, workers, progress)
        m = summary["metrics"]
        ours_ts = m["settling_time_2pct"] if m else None
        rows.append([name, ours_ts, ts, _diff(ours_ts, ts), *_overshoot_cells(m, os_),
                     m["time_to_rest"] if m else None, m["cost_to_rest"] if m else None])
    return write_markdown_csv(out_dir, "table-iv", header, rows)


def _sweep_table(key: str, label: str) -> Callable:
    def make(out_dir: Path, fmus: dict[str, Path], workers: int | None, progress: ProgressFn | None):
        from .sweep import run_sweep, write_markdown_csv

        ref = reference()[key]
        s = scenarios.load(ref["scenario"])
        summaries = run_sweep(s, out_dir / ref["scenario"], fmus, workers, progress)
        by_value = {sm["assignment"][ref["key"]]: sm for sm in summaries}
        header = [label, *_OS_HEADER, "settling 2% (s)", "time to rest (s)", "J (N m s)"]
        rows = []
        for value, os_ in zip(ref["values"], ref["overshoot_pct"], strict=True):
            sm = by_value.get(value)
            m = sm["metrics"] if sm else None
            rows.append([value, *_overshoot_cells(m, os_), m["settling_time_2pct"] if m else None,
                         m["time_to_rest"] if m else None, m["cost_to_rest"] if m else None])
        return write_markdown_csv(out_dir, key, header, rows)

    return make


BUILDERS = {
    "table-iv": table_iv,
    "table-v": _sweep_table("table-v", "lambda (N m)"),
    "table-vi": _sweep_table("table-vi", "sample period (s)"),
}
