"""What a study (``nmtf sweep``: a sweep, random moves, or both) writes once its points are done.

- ``<name>_table.csv``: one row per point, in study order, streamed from the point files (and ``.md`` as well for
  studies of at most ``MARKDOWN_MAX`` points, with the scenario's title and fixed settings) (:mod:`.tables`);
- ``summary.json`` (:mod:`.summary`);
- figures for a study of several points (:mod:`.figures`);
- ``report.html`` (:mod:`.report`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .. import results
from ..scenario import Scenario
from .figures import write_figures
from .folder import iter_summaries
from .report import write_report
from .summary import best_optima, grouped, with_best_optimum
from .tables import write_table

MARKDOWN_MAX = 1000


def write_study(out_dir: Path, s: Scenario, summaries: list[dict[str, Any]], replay: str | None = None,
                extra_figures: Iterable[Path] = ()) -> list[Path]:
    """The table (CSV, and Markdown for small studies), summary.json, the figures and ``report.html`` (its
    worst points replayed by ``replay --point N``; default ``nmtf run <name>``); the paths written.
    ``summaries`` is :func:`.loop.run_sweep`'s list, or [] for a study too large to hold: then
    everything is streamed from the point files.

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    s : Scenario
        The study.
    summaries : list of dict
        :func:`.loop.run_sweep`'s, or [].
    replay : str, optional
        The command that names the study (default: ``nmtf run <name>``).
    extra_figures : iterable of Path
        More figures, shown in the report and among the paths written.

    Returns
    -------
    list of Path
        The tables, ``summary.json``, the figures (the extra ones last) and ``report.html``.
    """
    def read() -> Iterable[dict[str, Any]]:
        return summaries if summaries else iter_summaries(out_dir, s)

    best = best_optima(s, read())

    def again() -> Iterable[dict[str, Any]]:
        return (with_best_optimum(s, x, best) for x in read())

    files = write_table(out_dir, s, again(), markdown=s.n_points() <= MARKDOWN_MAX)
    summary = grouped(s, again())
    files.append(results.write_json(out_dir / "summary.json", summary))
    figures = [*(write_figures(out_dir, s, again()) if s.n_points() > 1 else []), *extra_figures]
    files += figures
    files.append(write_report(out_dir, s, summary, again(), figures, replay or f"nmtf run {s.name}"))
    return files
