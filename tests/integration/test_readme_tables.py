"""The README's results table says what `nmtf run` says: each cell recomputed from the same closed loop (the
in-process loop under the one mapping, equal to the co-simulation bit for bit) and from the paper's figures."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from orchestrator import mapping, scenario, verdict
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.metrics import move_metrics

README = Path(__file__).resolve().parents[2] / "README.md"
ROWS = {"I": "case-i", "II": "case-ii", "III": "case-iii", "II, full load": "case-ii-full-load"}


def _table() -> dict[str, list[str]]:
    text = README.read_text()
    start = text.index("## Results against the paper")
    lines = text[start:].splitlines()[4:]
    out = {}
    for line in lines:
        if not line.startswith("| "):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        out[cells[0]] = cells[1:]
    return out


def _metrics(name: str):
    s = scenario.load(name)
    rec = run_inprocess(mapping.plant_arm(s), mapping.believed_arm(s), mapping.controller_config(s), s.move.q0,
                        s.move.qd0, s.run.end_time)
    return move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(s.move.q_target), s.controller.lam,
                        np.array(mapping.plant_arm(s).u_max), rec.mode)


@pytest.mark.parametrize("row", list(ROWS))
def test_the_readme_results_table_is_what_the_run_gives(row: str) -> None:
    cells = _table()[row]
    m = _metrics(ROWS[row])
    ref = verdict.reference()["table-iv"]
    settling, overshoot, rest, cost = cells
    assert re.match(rf"{m.settling_time_2pct:.3f}( s)? ", settling + " ")
    ours = ", ".join(f"{v:.1f}" for v in m.overshoot_pct)
    assert overshoot.split(" / ")[0] == ours
    if ROWS[row] in ref["scenarios"]:
        i = ref["scenarios"].index(ROWS[row])
        assert settling == f"{m.settling_time_2pct:.3f} / {ref['settling_time'][i]:g} s"
        assert overshoot.split(" / ")[1] == ", ".join(f"{v:.1f}" for v in ref["overshoot_pct"][i])
    assert rest == f"{m.time_to_rest:.3f} s"
    assert cost == f"{m.cost_to_rest:.1f} N m s"


def test_the_readme_shows_what_nmtf_run_case_ii_prints(fmus, tmp_path, capsys) -> None:
    pytest.importorskip("casadi", reason="the README shows the optimum's line, which needs the 'optimal' extra")
    from orchestrator.cli import main

    text = README.read_text()
    start = text.index("```\n", text.index("It prints the PI design")) + 4
    shown = [line for line in text[start:text.index("```", start)].splitlines() if not line.startswith("wrote ")]
    assert main(["run", "case-ii", "--out", str(tmp_path), "--fmus", str(fmus["plant"].parent)]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("wrote ")]
    assert printed == shown
