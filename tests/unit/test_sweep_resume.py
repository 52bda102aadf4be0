"""What a rerun of a sweep into the same folder may reuse: a finished point of the same scenario point, run by the
same code, without an error. Everything else runs again."""

from __future__ import annotations

import importlib.util
import json
import types
from pathlib import Path

import pytest

from orchestrator import scenario, sweep


def _tiny_sweep(tmp_path: Path) -> scenario.Scenario:
    path = tmp_path / "tiny.toml"
    path.write_text('name = "tiny"\ndescription = "two short points"\n[move]\nq0_deg = [45.0, -30.0, 150.0]\n'
                    'q_target_deg = [0.0, -60.0, 210.0]\n[run]\nend_time = 0.03\n'
                    '[sweep]\n"controller.lam" = [50.0, 100.0]\n')
    return scenario.load(path)


def test_the_code_digest_follows_every_source_file(tmp_path, monkeypatch) -> None:
    roots = {}
    for package in ("puma_plant", "nmtf_controller", "nmtf_fmi", "orchestrator"):
        roots[package] = tmp_path / package
        roots[package].mkdir()
        (roots[package] / "a.py").write_text(f"# {package}\n")
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name: types.SimpleNamespace(submodule_search_locations=[str(roots[name])]))
    first = sweep.code_digest()
    assert sweep.code_digest() == first
    (roots["nmtf_controller"] / "a.py").write_text("# changed\n")
    second = sweep.code_digest()
    (roots["orchestrator"] / "data.toml").write_text("x = 1\n")  # data files count too
    third = sweep.code_digest()
    (roots["orchestrator"] / "notes.txt").write_text("not code\n")
    assert len({first, second, third}) == 3 and sweep.code_digest() == third


def test_the_fingerprint_is_of_the_point_and_the_code() -> None:
    a, b = scenario.load("case-ii"), scenario.load("case-ii", ["controller.lam=50"])
    assert sweep.fingerprint(a, "code") == sweep.fingerprint(scenario.load("case-ii"), "code")
    assert sweep.fingerprint(a, "code") != sweep.fingerprint(a, "other code")
    assert sweep.fingerprint(a, "code") != sweep.fingerprint(b, "code")


@pytest.mark.parametrize(("change", "reused"), [
    ({}, True),
    ({"fingerprint": "another"}, False),  # another code or point
    ({"assignment": {"controller.lam": 10.0}}, False),
    ({"error": "controller FMU refused fmi2DoStep"}, False),  # a point that failed runs again
])
def test_a_finished_point_is_reused_only_if_same_code_same_point_and_no_error(tmp_path, change, reused) -> None:
    summary = {"assignment": {"controller.lam": 100.0}, "fingerprint": "print", "error": None, "label": "x"}
    path = sweep.point_file(tmp_path, 0)
    assert path == tmp_path / "points" / "0000" / "point-0000000.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({**summary, **change}))
    done = sweep.load_done(tmp_path, 0, {"controller.lam": 100.0}, "print")
    assert (done is not None) == reused
    path.write_text('{"assignment": ')  # cut short by a crash: runs again
    assert sweep.load_done(tmp_path, 0, {"controller.lam": 100.0}, "print") is None


def test_a_rerun_after_a_code_change_runs_every_point_again(fmus, tmp_path, monkeypatch) -> None:
    s, out = _tiny_sweep(tmp_path), tmp_path / "out"
    starts: list[tuple[int, str]] = []

    def progress(done: int, total: int, label: str) -> None:
        if label in ("start", "resumed"):
            starts.append((done, label))

    sweep.run_sweep(s, out, fmus, 1, progress)
    sweep.run_sweep(s, out, fmus, 1, progress)
    monkeypatch.setattr(sweep, "code_digest", lambda: "the code changed")
    sweep.run_sweep(s, out, fmus, 1, progress)
    assert starts == [(0, "start"), (2, "resumed"), (0, "start")]
