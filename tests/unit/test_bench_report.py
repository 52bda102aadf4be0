"""``nmtf bench`` plumbing: case arguments, the doc region, and one tiny run end to end."""

from __future__ import annotations

import json

import pytest

from orchestrator.bench import DEFAULT_CASES, cases, markdown
from orchestrator.cli import main

SHORT = """name = "short"
description = "a short move for the bench test"
[move]
q0_deg = [45.0, -30.0, 150.0]
q_target_deg = [40.0, -35.0, 155.0]
[run]
end_time = 0.4
"""


def test_case_arguments():
    got = cases.cases_from_args(["case-ii@100000", "lambda-sweep"])
    assert [c.scenario.controller.lam for c in got] == [1e5, 10.0, 100.0, 1000.0, 1e5]
    assert got[1].label == "lambda-sweep (controller.lam=10)"
    assert got[0].label == "case-ii λ=100000" and "controller.lam=100000" in got[0].scenario.description
    assert len(cases.cases_from_args([])) == len(DEFAULT_CASES)
    with pytest.raises(ValueError, match="lambda must be"):
        cases.cases_from_args(["case-ii@-1"])


def test_update_doc_replaces_only_the_generated_region(tmp_path):
    doc = tmp_path / "b.md"
    doc.write_text(f"# title\nhand text\n{markdown.BEGIN}\nold\n{markdown.END}\nafter\n")
    markdown.update_doc(doc, "new table")
    assert doc.read_text() == f"# title\nhand text\n{markdown.BEGIN}\nnew table\n{markdown.END}\nafter\n"
    (tmp_path / "plain.md").write_text("no markers")
    with pytest.raises(ValueError, match="no generated region"):
        markdown.update_doc(tmp_path / "plain.md", "x")


def test_bench_command_on_a_short_move(tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    doc = tmp_path / "doc.md"
    doc.write_text(f"intro\n{markdown.BEGIN}\n{markdown.END}\n")
    argv = ["bench", str(scenario), "--out", str(tmp_path / "out"), "--doc", str(doc), "--grid", "10", "--no-timing",
            "--random", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| NMTF (λ = 100) |" in out and "trapezoid, global bounds + CT" in out
    text = doc.read_text()
    assert text.startswith("intro\n") and "Where NMTF loses" in text
    data = json.loads((tmp_path / "out" / "bench.json").read_text())
    (case,) = data["cases"]
    kinds = [r["kind"] for r in case["rows"]]
    assert kinds[0] == "nmtf" and kinds.count("baseline") >= 1
    if cases.have("casadi"):
        assert {"optimum", "min-time", "nmtf+"} <= set(kinds)
        assert case["J_opt"] < case["rows"][0]["metrics"]["cost_to_rest"]
        assert "Convergence of the optimum" in text and "NMTF+: solver time and re-plans" in text
        (move,) = data["random_moves"]
        assert move["plus"]["cost_to_rest"] < move["nmtf"]["cost_to_rest"]
        assert "Random moves: NMTF and NMTF+ against each move's optimum" in text
        assert "worst move: random-1-001 (" in text
    else:
        assert "pip install .[optimal]" in text
    if cases.have("toppra") and cases.have("ruckig"):
        assert kinds.count("baseline") == 3
