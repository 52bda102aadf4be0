"""A study's report: ``<out>/report.html``, one self-contained page to share (its figures inline as data URIs,
no script, no file or network access): the comparison, the figures, the worst points with the command that
replays each, the settings, and the machine and versions it ran on. Written at the end of every study (and so
rewritten on resume)."""

from __future__ import annotations

import base64
import datetime
import html
import importlib.metadata
import os
import platform
import shlex
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .. import results
from ..scenario import Scenario
from .summary import comparison_rows, group_label
from .tables import fixed_settings, fmt

WORST = 5  # points listed per group
PACKAGES = ("puma-nmtf", "numpy", "fmpy", "pythonfmu", "casadi", "matplotlib", "distributed")
STYLE = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:70em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%;border:1px solid #eee}
code,.worst td:last-child{background:#f6f6f6;padding:.1em .3em;font-family:monospace}
.worst td:last-child{text-align:left;white-space:nowrap}h2{margin-top:1.6em}.small{color:#666;font-size:.9em}"""


def _table(header: list[str], rows: Iterable[list[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><tr>{head}</tr>{body}</table>' if cls else f"<table><tr>{head}</tr>{body}</table>"


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}"></figure>'


def worst_points(s: Scenario, summaries: Iterable[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Per group, the ``WORST`` points by J/J_opt (by J where no optimum was solved; points that failed or never
    came to rest first).

    Parameters
    ----------
    s : Scenario
        The study.
    summaries : iterable of dict
        The points' summaries.

    Returns
    -------
    dict of str to list of dict
        Group label -> its worst points, worst first, each summary with its ``index``.
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for i, x in enumerate(summaries):
        groups.setdefault(group_label(s, x), []).append({**x, "index": x.get("index", i)})

    def badness(x: dict[str, Any]) -> tuple[int, float]:
        m, opt = x.get("metrics") or {}, x.get("optimum") or {}
        rest = m.get("time_to_rest")
        if x.get("error") or not isinstance(rest, int | float) or rest != rest:
            return (1, 0.0)
        v = opt.get("J_ratio", m.get("cost_to_rest"))
        return (0, float(v) if isinstance(v, int | float) and v == v else 0.0)

    return {label: sorted(points, key=badness, reverse=True)[:WORST] for label, points in groups.items()}


def machine() -> list[tuple[str, str]]:
    """Where and with what the study ran.

    Returns
    -------
    list of (str, str)
        (what, value): the time written (UTC), the system and its CPUs, Python's version, and each of
        :data:`PACKAGES`' version ("not installed" where missing).
    """
    rows = [("written", datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")),
            ("machine", f"{platform.system()} {platform.release()} {platform.machine()}, {os.cpu_count()} CPUs"),
            ("Python", sys.version.split()[0])]
    for name in PACKAGES:
        try:
            rows.append((name, importlib.metadata.version(name)))
        except importlib.metadata.PackageNotFoundError:
            rows.append((name, "not installed"))
    return rows


def write_report(out_dir: Path, s: Scenario, summary: dict[str, Any], summaries: Iterable[dict[str, Any]],
                 figures: Iterable[Path], replay: str) -> Path:
    """``out_dir/report.html`` for the study ``s``; ``replay`` is the command that names the study (``nmtf run
    <scenario> [--set ...]``), to which ``--point N`` replays a point.

    Parameters
    ----------
    out_dir : Path
        Where the report goes.
    s : Scenario
        The study.
    summary : dict
        summary.json's content (``summary.grouped``).
    summaries : iterable of dict
        The points' summaries, for the worst points.
    figures : iterable of Path
        The figures to show inline (those that are PNG files that exist).
    replay : str
        The command that names the study.

    Returns
    -------
    Path
        ``out_dir/report.html``.
    """
    header, rows = comparison_rows(summary)
    parts = [f"<h1>{html.escape(s.name)}</h1><p>{html.escape(s.description)}</p>",
             f"<p>{summary['points']} points, {summary['reached_rest']} at rest, {summary['failed']} failed.</p>",
             "<h2>Comparison</h2>", _table(header, rows), "<h2>Figures</h2>"]
    parts += [_image(p) for p in figures if p.suffix == ".png" and p.is_file()]
    parts.append("<h2>Worst points</h2><p class=small>By J/J_opt (by J without <code>--optimum</code>); each "
                 "replays with its figures by the command beside it.</p>")
    for label, points in worst_points(s, summaries).items():
        table_rows = []
        for x in points:
            m, opt, mv = x.get("metrics") or {}, x.get("optimum") or {}, x.get("move") or {}
            table_rows.append([x["index"], x.get("label", ""), fmt(mv.get("size_deg")), fmt(opt.get("J_ratio")),
                               fmt(m.get("cost_to_rest")), fmt(m.get("time_to_rest")), x.get("error") or "",
                               f"{replay} --point {x['index']}"])
        parts += [f"<h3>{html.escape(label)}</h3>",
                  _table(["#", "point", "move (deg)", "J/J_opt", "J (N m s)", "time to rest (s)", "error",
                          "replay"], table_rows, "worst")]
    settings = [("scenario", s.source or s.name), ("fixed", fixed_settings(s))]
    settings += [(f"swept {k}", ", ".join(map(str, v))) for k, v in s.sweep.items()]
    parts += ["<h2>Settings</h2>", _table(["", ""], settings), "<h2>Machine and versions</h2>",
              _table(["", ""], machine())]
    page = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(s.name)}: report'
            f"</title><style>{STYLE}</style></head><body>{''.join(parts)}</body></html>\n")
    path = out_dir / "report.html"
    with results.atomic(path) as f:
        f.write(page)
    return path


def replay_command(scenario_arg: str, sets: Iterable[str]) -> str:
    """The ``nmtf run`` command that names the same study.

    Parameters
    ----------
    scenario_arg : str
        The scenario as named on the command line (a name or a path).
    sets : iterable of str
        Its ``--set KEY=VALUE`` overrides.

    Returns
    -------
    str
        The command, each argument quoted for a POSIX shell.
    """
    return " ".join(["nmtf", "run", shlex.quote(scenario_arg), *(f"--set {shlex.quote(x)}" for x in sets)])
