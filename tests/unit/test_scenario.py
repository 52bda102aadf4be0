"""Scenario files: the shipped ones load, bad ones are refused with the key and the file named."""

from __future__ import annotations

import math
import re

import pytest

from orchestrator import scenario
from orchestrator.scenario import ScenarioError

GOOD = """
name = "mine"
description = "a test move"
[move]
q0_deg = [10.0, -20.0, 30.0]
q_target_deg = [0.0, -30.0, 40.0]
"""


def _write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_every_shipped_scenario_loads():
    names = scenario.shipped()
    for required in ("case-i", "case-ii", "case-iii", "case-ii-full-load", "lambda-sweep", "dt-sweep"):
        assert required in names
        assert scenario.load(required).name == required


def test_degrees_at_the_edge_radians_inside(tmp_path):
    s = scenario.load(_write(tmp_path, GOOD))
    assert s.move.q0 == pytest.approx(tuple(math.radians(v) for v in (10.0, -20.0, 30.0)))
    assert s.controller.lam == 100.0 and s.run.coupling == "gauss-seidel"


def test_sweeps_expand_to_every_combination(tmp_path):
    text = GOOD + '[sweep]\n"controller.lam" = [10.0, 100.0]\n"controller.eta" = [0.0, 0.5, 1.0]\n'
    points = scenario.load(_write(tmp_path, text)).points()
    assert len(points) == 6
    assert {(p.controller.lam, p.controller.eta) for _, p in points} == {
        (lam, eta) for lam in (10.0, 100.0) for eta in (0.0, 0.5, 1.0)}
    assert all(not p.sweep for _, p in points)


def test_the_paper_sweeps_hold_the_papers_values():
    assert [a["controller.lam"] for a, _ in scenario.load("lambda-sweep").points()] == [10.0, 100.0, 1000.0, 1e5]
    assert [a["controller.sample_period"] for a, _ in scenario.load("dt-sweep").points()] == [
        0.001, 0.002, 0.005, 0.01, 0.02]


@pytest.mark.parametrize("edit, message", [
    ('\n[controller]\nlamda = 5.0\n', "unknown key controller.lamda"),
    ('\nextra = 1\n', "unknown key move.extra"),
    ('\n[controller]\nlam = "big"\n', "controller.lam: expected a finite number"),
    ('\n[controller]\nlam = -1.0\n', "controller.lam must be > 0"),
    ('\n[controller]\neta = 1.5\n', "controller.eta must be in [0, 1]"),
    ('\n[controller]\nsync = 1\n', "controller.sync: expected bool"),
    ('\n[run]\ncoupling = "sideways"\n', "run.coupling must be one of"),
    ('\n[plant]\npayload_mass = -2.0\n', "plant.payload_mass must be >= 0"),
    ('\n[run]\nplant_steps_per_sample = 0\n', "run.plant_steps_per_sample must be >= 1"),
    ('\n[run]\nrecord = "everything"\n', "run.record must be one of"),
    ('\n[sweep]\n"controller.lam" = [10.0, -1.0]\n', "controller.lam must be > 0"),
    ('\n[sweep]\n"move.q0_deg" = [1.0]\n', "not a sweepable key"),
])
def test_bad_files_are_refused_naming_key_and_file(tmp_path, edit, message):
    path = _write(tmp_path, GOOD + edit)
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)


def test_missing_keys_and_bad_toml_and_unknown_names(tmp_path):
    with pytest.raises(ScenarioError, match=r"missing key move\.q_target_deg"):
        scenario.load(_write(tmp_path, GOOD.replace("q_target_deg", "# q_target_deg")))
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scenario.load(_write(tmp_path, "name = [unclosed"))
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        scenario.load("nope")
    with pytest.raises(ScenarioError, match="q0_deg: expected a list of 3 numbers"):
        scenario.load(_write(tmp_path, GOOD.replace("[10.0, -20.0, 30.0]", "[10.0, -20.0]")))


def test_nmtf_plus_replan_period_must_be_a_multiple_of_the_sample_period(tmp_path):
    path = tmp_path / "plus.toml"
    path.write_text('name = "p"\ndescription = "d"\n[move]\nq0_deg = [0, 0, 0]\nq_target_deg = [1, 1, 1]\n'
                    '[controller]\nlaw = "nmtf+"\nreplan_period = 0.0205\n')
    with pytest.raises(scenario.ScenarioError, match=r"replan_period = 0\.0205 s must be a whole multiple"):
        scenario.load(path)
    path.write_text(path.read_text().replace("0.0205", "0.03"))
    assert scenario.load(path).controller.replan_period == 0.03


def test_name_at_lambda_and_sets_override_keys_with_the_files_checks(tmp_path):
    base = scenario.load("case-ii")
    s = scenario.load("case-ii@500", ["plant.payload_mass=2.25", "controller.variant=paper",
                                      "move.q_target_deg=[0, -60, 200]", "run.coupling=jacobi"])
    assert s.controller.lam == 500.0 and s.plant.payload_mass == 2.25 and s.controller.variant == "paper"
    assert s.move.q_target == pytest.approx((0.0, math.radians(-60.0), math.radians(200.0)))
    assert s.run.coupling == "jacobi" and s.move.q0 == base.move.q0 and s.name == base.name
    assert "controller.lam=500" in s.description and "plant.payload_mass=2.25" in s.description
    assert scenario.load("case-ii", []) == base  # nothing set: the file as it is
    for bad, words in (("plant.payload_mass=-1", "plant.payload_mass must be >= 0"),
                       ("controller.lam=fast", "controller.lam: expected a finite number"),
                       ("controller.nonsense=1", "unknown key controller.nonsense"),
                       ("lam=100", "expected TABLE.KEY=VALUE"), ("run.coupling", "expected TABLE.KEY=VALUE")):
        with pytest.raises(scenario.ScenarioError, match=re.escape(words)):
            scenario.load("case-ii", [bad])
    with pytest.raises(scenario.ScenarioError, match="lambda must be a finite number > 0"):
        scenario.load("case-ii@0")
    odd = tmp_path / "a@b.toml"  # an '@' that is not a lambda stays part of the path
    odd.write_text((scenario.shipped_dir() / "case-ii.toml").read_text())
    assert scenario.load(str(odd)).controller.lam == base.controller.lam


def test_the_help_lists_every_key_with_its_unit_and_range():
    text = scenario.keys_help()
    for table, keys in scenario.SCHEMA.items():
        for name in keys:
            assert f"{table}.{name} " in text
    assert "controller.lam" in text and "N m, > 0; default 100" in text and "plant.payload_mass" in text


CASE_II = (scenario.shipped_dir() / "case-ii.toml").read_text()


@pytest.mark.parametrize(("change", "words"), [
    ('name = "/abs/path"', "name = '/abs/path': a scenario's name names its output files"),
    ('name = "../../x"', "name = '../../x'"),
    ('name = ""', "name = ''"),
    ('name = ".."', "not '.' or '..'"),
    ('name = "a b"', "letters, digits"),
])
def test_a_name_that_could_leave_the_output_folder_is_refused(tmp_path, change, words):
    path = tmp_path / "s.toml"
    path.write_text(re.sub(r'^name = .*$', change, CASE_II, count=1, flags=re.M))
    with pytest.raises(ScenarioError, match=re.escape(words)):
        scenario.load(path)


@pytest.mark.parametrize(("sets", "words"), [
    (["move.q0_deg=[45, -250, 150]"], "move.q0_deg[2] = -250 deg is outside joint 2's range [-225, 45] deg"),
    (["move.q_target_deg=[170, -60, 210]"], "move.q_target_deg[1] = 170 deg is outside joint 1's range"),
    (["plant.payload_offset=5.0"], "plant.payload_offset = 5 m is outside [-0.5, 1] m"),
    (["controller.model_payload_mass=1000"], "controller.model_payload_mass = 1000 kg is more than the 25 kg"),
    (["plant.payload_mass=26"], "plant.payload_mass = 26 kg is more than"),
    (["run.end_time=1e6"], "1e+09 samples"),
    (["plant.max_step=1e-12"], "plant.max_step must be >= 1e-06, got 1e-12"),
    (["controller.sample_period=1e-9"], "controller.sample_period must be >= 1e-05"),
    (["plant.max_step=1e-6", "run.end_time=100"], "plant substeps; a run may have at most"),
    (["run.plant_steps_per_sample=100000000"], "plant substeps"),
])
def test_what_the_fmus_would_refuse_is_refused_at_load_in_the_files_terms(sets, words):
    with pytest.raises(ScenarioError, match=re.escape(words)):
        scenario.load("case-ii", sets)


@pytest.mark.parametrize("sets", [["run.end_time=1e4"], ["plant.max_step=1e-6", "run.end_time=100"]])
def test_force_lets_a_long_run_past_the_limits_and_nothing_else(sets):
    with pytest.raises(ScenarioError, match=re.escape("--force runs it anyway")):
        scenario.load("case-ii", sets)
    assert scenario.load("case-ii", sets, force=True).run.end_time == float(sets[-1].split("=")[1])
    with pytest.raises(ScenarioError, match="outside joint 2's range"):  # every other check still applies
        scenario.load("case-ii", [*sets, "move.q0_deg=[45, -250, 150]"], force=True)


def test_every_sweep_point_is_checked_at_load(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(CASE_II + '\n[sweep]\n"plant.payload_mass" = [0.0, 30.0]\n')
    with pytest.raises(ScenarioError, match=re.escape("sweep point plant.payload_mass=30: plant.payload_mass = 30")):
        scenario.load(path)


def test_loading_a_scenario_imports_no_fmi_code() -> None:
    """Issue 30: scenario.py imported both FMU classes for two constants, so loading a TOML imported pythonfmu."""
    import subprocess
    import sys

    code = ("import sys; from orchestrator import scenario; scenario.load('case-ii'); "
            "print(sorted(m for m in ('pythonfmu', 'fmpy', 'casadi', 'nmtf_fmi') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
