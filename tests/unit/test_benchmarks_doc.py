"""docs/benchmarks.md's hand-written text cites no figure its generated tables do not hold: a regeneration on another
machine, or after a change to the code, cannot leave the prose contradicting the tables.

Every number in the text outside the generated part (``<!-- BEGIN nmtf bench`` ... ``<!-- END nmtf bench -->``),
code excepted, is either a figure of the generated part (the same number; with a unit of time, % or ° after it,
the same number with the same unit, so "40 min" is not matched by some "40" in a table) or one of the method's
settings listed here, which are inputs of the benchmark, not its results."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "benchmarks.md"
BEGIN, END = "<!-- BEGIN nmtf bench", "<!-- END nmtf bench -->"
UNITS = ("ms", "µs", "min", "s", "%", "°")
NUMBER = re.compile(r"(?<![\w.])(\d+(?: \d{3})*(?:\.\d+)?(?:e[-+]?\d+)?)(?![\w.]\w|\w)(?:\s?(ms|µs|min|s|%|°)(?!\w))?")
SETTINGS = {  # number (and unit) in the prose -> the setting it is
    "1 %": "the guard's threshold: a departure worth 1 % of the plan's cost",
    "0.1 %": "the global bounds' margin for maxima between grid points",
    "0.001": "the same margin, in the formula",
    "5°": "random moves: the margin from the joint ranges",
    "10°": "random moves: the smallest largest joint change",
    "1°": "the global bounds' grid of (q2, q3)",
    "0.05°": "the rest box (docs/metrics.md)",
    "0.15 s": "the tracking error's 2 % settling at the chosen gains",
    "0.04": "omega dT of the tracking gains",
    "0.02": "the smallest rho tried",
    "0.98": "the largest rho tried",
    "1e-12": "the re-bound dynamics' test tolerance",
    "300": "the re-bound dynamics' test states",
}


def prose_and_tables(text: str) -> tuple[str, str]:
    """The hand-written text (fenced code and inline code removed) and the generated part of ``text``."""
    start, end = text.index(BEGIN), text.index(END)
    prose = text[:start] + text[end + len(END):]
    prose = re.sub(r"```.*?```", " ", prose, flags=re.S)
    prose = re.sub(r"`[^`]*`", " ", prose)
    return prose, text[start:end]


def _numbers(text: str) -> list[tuple[str, str]]:
    return [(n.replace(" ", ""), unit or "") for n, unit in NUMBER.findall(text)]


def _key(number: str, unit: str) -> str:
    return number + ("" if unit in ("", "°") else " ") + unit


def cited(text: str) -> tuple[list[str], set[str]]:
    """The numbers of the hand-written text that are neither a figure of the generated part nor a setting, and the
    settings the text needed."""
    prose, tables = prose_and_tables(text)
    figures = {_key(n, u) for n, u in _numbers(tables)} | {n for n, _ in _numbers(tables)}
    missing, settings = [], set()
    for number, unit in _numbers(prose):
        key = _key(number, unit)
        setting = key if key in SETTINGS else number if unit == "" and number in SETTINGS else None
        if setting is not None:  # a setting first: a table may hold the same number by chance (0.98 did)
            settings.add(setting)
        elif key not in figures:
            missing.append(key)
    return missing, settings


def uncited(text: str) -> list[str]:
    return cited(text)[0]


def test_the_hand_written_text_cites_only_figures_of_the_generated_tables() -> None:
    missing = uncited(DOC.read_text(encoding="utf-8"))
    assert not missing, f"docs/benchmarks.md's prose cites figures its generated tables do not hold: {missing}"


def test_every_setting_listed_is_one_the_text_needs() -> None:
    assert cited(DOC.read_text(encoding="utf-8"))[1] == set(SETTINGS)


def test_the_check_sees_a_figure_the_tables_do_not_hold() -> None:
    """The check can fail: a figure that is not in the tables, or one whose unit differs, is reported."""
    page = (f"NMTF costs 1.3 to 3.52 times the optimum; re-plans take 12 ms, the run 40 min; 1 % guard.\n{BEGIN} -->\n"
            f"| case-i | 3.52 | 12.2 | 40 |\nre-plans: median 12.2 ms\n{END}\n")
    assert uncited(page) == ["1.3", "12 ms", "40 min"]
    assert uncited(page.replace("12 ms", "12.2 ms").replace("1.3 to ", "").replace(", the run 40 min", "")) == []
