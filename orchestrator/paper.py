"""The paper's Tables IV-VI reproduced by co-simulation, with the paper's numbers beside ours."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from . import scenario as scenarios
from . import verdict
from .study.loop import ProgressFn, run_sweep
from .study.tables import write_markdown_csv

TABLES = ("table-iv", "table-v", "table-vi")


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
    ref = verdict.reference()["table-iv"]
    header = ["case", "settling 2% (s) ours", "paper", "diff", *_OS_HEADER, "time to rest (s)", "J (N m s)"]
    rows = []
    for name, ts, os_ in zip(ref["scenarios"], ref["settling_time"], ref["overshoot_pct"], strict=True):
        (summary,) = run_sweep(scenarios.load(name), out_dir / name, fmus, workers, progress)
        m = summary["metrics"]
        ours_ts = m["settling_time_2pct"] if m else None
        rows.append([name, ours_ts, ts, _diff(ours_ts, ts), *_overshoot_cells(m, os_),
                     m["time_to_rest"] if m else None, m["cost_to_rest"] if m else None])
    return write_markdown_csv(out_dir, "table-iv", header, rows)


def _sweep_table(key: str, label: str, without_end_game: bool = False) -> Callable:
    """A table over one scenario's sweep; ``without_end_game`` adds the overshoot of the same sweep run with the
    paper's sampled law to the end (``controller.end_game = false``)."""
    def make(out_dir: Path, fmus: dict[str, Path], workers: int | None, progress: ProgressFn | None):
        ref = verdict.reference()[key]
        s = scenarios.load(ref["scenario"])
        by_value = _by_value(run_sweep(s, out_dir / ref["scenario"], fmus, workers, progress), ref["key"])
        header = [label, *_OS_HEADER, "settling 2% (s)", "time to rest (s)", "J (N m s)"]
        plain: dict[Any, dict] = {}
        if without_end_game:
            s_plain = replace(s, name=f"{s.name}-no-end-game",
                              controller=replace(s.controller, end_game=False))
            plain = _by_value(run_sweep(s_plain, out_dir / s_plain.name, fmus, workers, progress), ref["key"])
            header += [f"no end game: overshoot % j{j}" for j in (1, 2, 3)]
        rows = []
        for value, os_ in zip(ref["values"], ref["overshoot_pct"], strict=True):
            m = by_value.get(value)
            row = [value, *_overshoot_cells(m, os_), m["settling_time_2pct"] if m else None,
                   m["time_to_rest"] if m else None, m["cost_to_rest"] if m else None]
            if without_end_game:
                p = plain.get(value)
                row += list(p["overshoot_pct"]) if p else [None] * 3
            rows.append(row)
        return write_markdown_csv(out_dir, key, header, rows)

    return make


def _by_value(summaries, key: str) -> dict[Any, dict | None]:
    return {sm["assignment"][key]: sm["metrics"] for sm in summaries}


BUILDERS = {
    "table-iv": table_iv,
    "table-v": _sweep_table("table-v", "lambda (N m)"),
    "table-vi": _sweep_table("table-vi", "sample period (s)", without_end_game=True),
}
