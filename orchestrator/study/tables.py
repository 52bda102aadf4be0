"""A study's table, one row per point (CSV streamed, Markdown for small studies, Parquet where pyarrow is installed),
and the table cell's one number format."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .. import results
from ..scenario import RANDOM_KEYS, Scenario, point_label

TABLE_COLUMNS = (
    ("overshoot j1 (%)", lambda m: m["overshoot_pct"][0]),
    ("overshoot j2 (%)", lambda m: m["overshoot_pct"][1]),
    ("overshoot j3 (%)", lambda m: m["overshoot_pct"][2]),
    ("settling 2% (s)", lambda m: m["settling_time_2pct"]),
    ("settling 0.5 deg (s)", lambda m: m["settling_time_half_deg"]),
    ("time to rest (s)", lambda m: m["time_to_rest"]),
    ("fuel to rest (N m s)", lambda m: m.get("fuel_to_rest")),
    ("J to rest (N m s)", lambda m: m["cost_to_rest"]),
    ("peak |u|/u_max", lambda m: max(m["peak_torque_ratio"])),
)


def fmt(v: Any) -> str:
    """A table cell: a float to 4 significant digits, "-" for none or not finite.

    Parameters
    ----------
    v : Any
        The cell's value (a float, another value shown as ``str``, or None).

    Returns
    -------
    str
        The cell's text.
    """
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


MOVE_COLUMNS = (  # which move a point is (its summary's "move")
    *((f"q0 j{j + 1} (deg)", lambda mv, j=j: mv["q0_deg"][j]) for j in range(3)),
    *((f"q_target j{j + 1} (deg)", lambda mv, j=j: mv["q_target_deg"][j]) for j in range(3)),
    ("move size (deg)", lambda mv: mv["size_deg"]),
    ("payload carried (kg)", lambda mv: mv["payload_carried_kg"]),
    ("payload believed (kg)", lambda mv: mv["payload_believed_kg"]),
)
OPTIMUM_COLUMNS = (("J_opt (N m s)", "J_opt"), ("T_opt (s)", "T_opt"), ("J/J_opt", "J_ratio"), ("T/T_opt", "T_ratio"))
TABLE_HEADER = ["#", "point", *(name for name, _ in MOVE_COLUMNS), *(name for name, _ in TABLE_COLUMNS),
                "T_sync (s)", *(name for name, _ in OPTIMUM_COLUMNS), "error"]


def table_row(s: dict[str, Any], index: int) -> list[Any]:
    """Point ``index``'s row of the study's table (columns :data:`TABLE_HEADER`; the optimum's columns empty
    where the study did not solve it).

    Parameters
    ----------
    s : dict
        The point's summary (``point.summary_of``).
    index : int
        The point's index in the study (the ``#`` column).

    Returns
    -------
    list
        ``#``, the point's label, its move (q0 and q_target per joint, deg; move size, deg; payloads carried and
        believed, kg), the metrics (overshoot %; settling and time to rest, s; fuel and J to rest, N m s; peak
        |u|/u_max), T_sync (s), J_opt (N m s), T_opt (s), J/J_opt, T/T_opt, and the error ("" for none); None
        where a value is missing.
    """
    m, mv, opt = s["metrics"], s.get("move"), s.get("optimum") or {}
    return [index, s["label"], *((f(mv) if mv else None) for _, f in MOVE_COLUMNS),
            *((f(m) if m else None) for _, f in TABLE_COLUMNS), s.get("T_sync"),
            *(opt.get(key) for _, key in OPTIMUM_COLUMNS), s["error"] or ""]


FIXED = ("controller.lam", "controller.sample_period", "controller.eta", "controller.variant", "controller.law",
         "controller.model_payload_mass", "plant.payload_mass", "run.coupling")  # shown above a sweep's table


def fixed_settings(s: Scenario) -> str:
    """The settings every point of ``s`` shares (of those in :data:`FIXED`), as one line: neither a swept key nor
    one the random moves set (their payloads are named instead).

    Parameters
    ----------
    s : Scenario
        The study.

    Returns
    -------
    str
        ``key=value`` pairs (SI units: lambda in N m, the sample period in s, payloads in kg), then for random
        moves their count, seed and payloads (kg).
    """
    values: dict[str, Any] = {}
    for key in FIXED:
        if key not in s.sweep and not (s.random is not None and key in RANDOM_KEYS):
            table, _, name = key.partition(".")
            values[key] = getattr(getattr(s, table), name)
    line = point_label(values)
    if s.random is not None:
        payloads = ", ".join(f"{v:g}" for v in s.random.payload_mass)
        line += (f"; {s.random.moves} random moves (seed {s.random.seed}), each carrying one of [{payloads}] kg, "
                 "known to the controller")
    return line


def write_table(out_dir: Path, s: Scenario, summaries: Iterable[dict[str, Any]],
                markdown: bool = True) -> list[Path]:
    """The study's table as CSV, streamed from ``summaries``, (``markdown``) as Markdown, with the scenario's
    title and fixed settings above it, and as Parquet where pyarrow is installed (the ``parquet`` extra).

    Parameters
    ----------
    out_dir : Path
        Where the tables go (made if missing).
    s : Scenario
        The study (its name, description and fixed settings).
    summaries : iterable of dict
        The points' summaries in study order (a row's ``#`` is the summary's ``index`` where it has one).
    markdown : bool
        Also the Markdown table (it is held in memory until written).

    Returns
    -------
    list of Path
        ``<name>_table.csv``, then ``<name>_table.md`` (with ``markdown``) and ``<name>_table.parquet`` (with
        pyarrow).
    """
    rows = (table_row(x, x.get("index", i)) for i, x in enumerate(summaries))
    files = write_markdown_csv(out_dir, f"{s.name}_table", TABLE_HEADER, rows,
                               [f"## {s.name}: {s.description}", "", f"Fixed: {fixed_settings(s)}.", ""], markdown)
    parquet = write_parquet(files[0])
    return files if parquet is None else [*files, parquet]


TEXT_COLUMNS = ("point", "error")  # the table's other columns are numbers (empty: none; "#" an integer)


def write_parquet(csv_path: Path) -> Path | None:
    """The study table ``csv_path`` as ``.parquet`` beside it, converted in batches (memory stays flat for any
    study size), typed: the point and error as text, ``#`` as int64, every other column float64 with nulls where
    the CSV is empty. None when pyarrow is not installed.

    Parameters
    ----------
    csv_path : Path
        The study's table as CSV (columns :data:`TABLE_HEADER`).

    Returns
    -------
    Path or None
        ``csv_path`` with the suffix ``.parquet``; None without pyarrow.
    """
    try:
        import pyarrow.csv  # here: the parquet extra, loaded only for the table's Parquet copy
        import pyarrow.parquet  # here: as the line above
    except ImportError:
        return None
    types = {name: pyarrow.string() if name in TEXT_COLUMNS else pyarrow.int64() if name == "#" else pyarrow.float64()
             for name in TABLE_HEADER}
    options = pyarrow.csv.ConvertOptions(column_types=types, strings_can_be_null=False)
    path = csv_path.with_suffix(".parquet")
    with results.atomic(path, binary=True) as f:
        reader = pyarrow.csv.open_csv(csv_path, convert_options=options)
        with pyarrow.parquet.ParquetWriter(f, reader.schema) as writer:
            for batch in reader:
                writer.write_batch(batch)
    return path


def write_markdown_csv(out_dir: Path, stem: str, header: list[str], rows: Iterable[list[Any]],
                       preamble: Sequence[str] = (), markdown: bool = True) -> list[Path]:
    """``<stem>.csv`` (the rows written as they come) and, with ``markdown``, ``<stem>.md`` (``preamble`` above).

    Parameters
    ----------
    out_dir : Path
        Where the files go (made if missing).
    stem : str
        The files' name without suffix.
    header : list of str
        The column names.
    rows : iterable of list
        The rows (None for an empty cell).
    preamble : sequence of str
        Markdown lines above the table.
    markdown : bool
        Also ``<stem>.md``.

    Returns
    -------
    list of Path
        ``<stem>.csv``, then ``<stem>.md`` with ``markdown``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out_dir / f"{stem}.csv", out_dir / f"{stem}.md"
    lines = [*preamble, "| " + " | ".join(h.replace("|", "\\|") for h in header) + " |", "|" + "---|" * len(header)]
    with results.atomic(csv_path, newline="") as f:  # a literal | in a header would split its Markdown column
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow(["" if v is None else v for v in r])
            if markdown:
                lines.append("| " + " | ".join(fmt(v) for v in r) + " |")
    if not markdown:
        return [csv_path]
    with results.atomic(md_path) as f:
        f.write("\n".join(lines) + "\n")
    return [csv_path, md_path]
