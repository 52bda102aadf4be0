"""The nmtf command line end to end (in-process main(), the FMUs built once)."""

from __future__ import annotations

import json
import os

import pytest

from orchestrator.cli import main
from orchestrator.results import read_timeseries


def _fmu_dir(fmus) -> str:
    return str(fmus["plant"].parent)


def test_run_writes_series_metrics_and_figures(fmus, tmp_path, capsys):
    out = tmp_path / "case-ii"
    assert main(["run", "case-ii", "--out", str(out), "--fmus", _fmu_dir(fmus)]) == 0
    printed = capsys.readouterr().out
    assert "settling 2 % band" in printed and "hand-off to PI" in printed
    names, data = read_timeseries(out / "case-ii.csv")
    assert names[:4] == ["time", "q[1]", "q[2]", "q[3]"] and "mode[3]" in names and "T_sync" in names
    assert data[1, 0] == pytest.approx(1e-3)
    metrics = json.loads((out / "case-ii_metrics.json").read_text())
    assert metrics["error"] is None and metrics["metrics"]["time_to_rest"] > 0
    assert (out / "case-ii.png").stat().st_size > 10_000 and (out / "case-ii_phase.png").stat().st_size > 10_000


def test_run_under_nmtf_plus_reports_its_plan_and_reaches_rest_near_the_optimum(fmus, tmp_path, capsys):
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    out = tmp_path / "plus"
    assert main(["run", "case-ii-plus", "--out", str(out), "--fmus", _fmu_dir(fmus)]) == 0
    printed = capsys.readouterr().out
    assert "NMTF+                 plan ends at" in printed and "re-plans" in printed
    metrics = json.loads((out / "case-ii-plus_metrics.json").read_text())
    assert metrics["law"] == "nmtf+" and metrics["nmtf_plus"]["replans"] >= 5
    assert metrics["metrics"]["cost_to_rest"] < 1.01 * 64.59  # the coupled optimum (docs/benchmarks.md)
    assert metrics["lambda_j"] == [None, None, None]  # the paper law's weights do not exist under NMTF+


def test_nmtf_plus_without_casadi_is_refused_before_anything_runs_in_one_line(monkeypatch, tmp_path, capsys):
    from nmtf_controller import plan

    def missing():
        raise plan.SolverUnavailable("NMTF+ (law = 1) needs the Python package 'casadi' (pip install casadi)")

    monkeypatch.setattr(plan, "casadi_module", missing)
    assert main(["run", "case-ii-plus", "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err
    assert 'case-ii-plus uses controller.law = "nmtf+"' in err and "'casadi'" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, expected", [
    (["run", "nope"], "unknown scenario 'nope'"),
    (["run", "missing.toml"], "no such scenario file"),
    (["run", "lambda-sweep"], "is a study of 4 points: use 'nmtf sweep lambda-sweep', or 'nmtf run lambda-sweep "
     "--point N' for one of them"),
    # refused in the scenario's terms by what the FMUs declare, before anything is written (issue 32 D1, W1, W2)
    (["run", "case-ii@1e-300"], "controller.lam = 1e-300 N m is refused: the controller FMU's lambda"),
    (["run", "case-ii", "--set", "controller.sync_every=4294967297"], "controller.sync_every = 4294967297 is "
     "refused: the controller FMU's sync_every = 4294967297 must fit in an FMI Integer"),
    (["run", "case-ii-plus", "--set", "controller.plan_max_iter=4294967296"], "controller.plan_max_iter = "
     "4294967296 is refused"),
    (["run", "case-ii", "--set", "move.qd0_deg_s=[1e6, 0, 0]"], "move.qd0_deg_s = 1e+06 deg/s (joint 1) is "
     "refused: the plant FMU's qd0[1]"),
    (["run", "case-ii", "--set", "controller.model_payload_offset=5"], "controller.model_payload_offset = 5 m is "
     "outside [-0.5, 1] m"),
    (["export-ssp", "case-ii@1e-300", "--out", "never.ssp"], "controller.lam = 1e-300 N m is refused"),
    (["sweep", "lambda-sweep", "--set", "controller.sync_every=-1"], "controller.sync_every must be >= 0"),
    # every search bounded, and its bound named (issue 32 H1, P3): these ran for hours, or ended in "math range error"
    (["run", "case-ii", "--set", "controller.sample_period=2"], "the hand-off box is not certified: the corner "
     "check would take 20,000,000 RK4 substeps"),
    (["design-pi", "case-ii", "--sample-period", "1e6"], "sample_period = 1000000.0 s: the joints' sampled model "
     "overflows at this period"),
    (["sweep", "lambda-sweep", "--set", "controller.lam=5"], "lambda-sweep sets controller.lam at every point (its "
     "[sweep]), so this would change nothing"),
    (["sweep", "random-200", "--set", "plant.payload_mass=1"], "random-200 sets plant.payload_mass at every point "
     "(its [random] moves)"),
    (["sweep", "lambda-sweep", "--set", "controller.sync_every=4294967297"], "lambda-sweep at the point "
     "controller.lam=10.0: controller.sync_every = 4294967297 is refused"),
])
def test_bad_input_exits_nonzero_with_one_line(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a refused run writes nothing, here or in results/
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_bad_scenario_file_names_key_and_file(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\ndescription = "y"\n[move]\nq0_deg = [0.0, 0.0, 0.0]\nq_target_deg = [1.0, 1.0, 1.0]\n'
                    '[controller]\nlamda = 3.0\n')
    assert main(["run", str(path)]) == 1
    err = capsys.readouterr().err
    assert "unknown key controller.lamda" in err and str(path) in err


def test_usage_errors_exit_2(capsys):
    assert main(["frobnicate"]) == 2
    assert main([]) == 2
    assert main(["--version"]) == 0
    assert "nmtf" in capsys.readouterr().out


def test_list_names_every_shipped_scenario(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("case-i", "case-ii", "case-iii", "case-ii-full-load", "lambda-sweep", "dt-sweep"):
        assert name in out


def test_sweep_runs_in_parallel_and_resumes(fmus, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "lambda-sweep", "--out", str(out), "--workers", "2", "--fmus", _fmu_dir(fmus)]) == 0
    table = (out / "lambda-sweep_table.md").read_text()
    assert table.count("controller.lam=") == 4
    assert table.startswith("## lambda-sweep: Table V") and "\nFixed: controller.sample_period=0.001," in table
    assert "| T_sync (s) |" in table and "| fuel to rest (N m s) |" in table
    assert (out / "lambda-sweep_tradeoff.png").stat().st_size > 10_000  # the time-fuel trade-off, one point per λ
    points = sorted((out / "points").glob("*/point-*.json"))
    assert len(points) == 4
    kept = points[0].stat().st_mtime_ns
    os.remove(points[2])  # as if interrupted before that point finished
    assert main(["sweep", "lambda-sweep", "--out", str(out), "--workers", "1", "--fmus", _fmu_dir(fmus)]) == 0
    assert points[0].stat().st_mtime_ns == kept  # finished points are not run again
    assert points[2].is_file()
    assert "resumed" in capsys.readouterr().err


def test_paper_table_iv_puts_the_papers_numbers_beside_ours(fmus, tmp_path, capsys):
    assert main(["paper", "table-iv", "--out", str(tmp_path), "--fmus", _fmu_dir(fmus)]) == 0
    md = (tmp_path / "table-iv.md").read_text()
    for case, paper_ts in (("case-i", "0.11"), ("case-ii", "0.19"), ("case-iii", "0.31")):
        row = next(line for line in md.splitlines() if line.startswith(f"| {case} "))
        assert f"| {paper_ts} |" in row
    assert (tmp_path / "table-iv.csv").is_file()


def test_paper_table_vi_comes_to_rest_in_every_row(fmus, tmp_path, capsys):
    """Table VI through the FMUs (issue 15): settling, rest and J in every row from 1 to 20 ms; without the end
    game the overshoot grows with the sample period as in the paper (it is the last switch rounded to a sample)."""
    import csv

    assert main(["paper", "table-vi", "--out", str(tmp_path), "--fmus", _fmu_dir(fmus)]) == 0
    with open(tmp_path / "table-vi.csv", newline="") as f:
        rows = {float(r["sample period (s)"]): r for r in csv.DictReader(f)}
    assert sorted(rows) == [0.001, 0.002, 0.005, 0.01, 0.02]
    for r in rows.values():
        assert all(r[k] != "" for k in ("settling 2% (s)", "time to rest (s)", "J (N m s)")), r
        assert float(r["time to rest (s)"]) < 1.5
    plain = {dt: [float(r[f"no end game: overshoot % j{j}"]) for j in (1, 2, 3)] for dt, r in rows.items()}
    assert plain[0.02][0] > plain[0.01][0] > plain[0.005][0] > plain[0.001][0]
    assert max(plain[0.02]) > 4.0 * max(plain[0.001])
    ours = {dt: [float(r[f"overshoot % ours j{j}"]) for j in (1, 2, 3)] for dt, r in rows.items()}
    assert ours[0.02][0] > ours[0.01][0] > ours[0.005][0] > ours[0.001][0]  # joint 1 grows with the period too


def test_a_sweep_point_run_with_other_settings_is_run_again(fmus, tmp_path):
    from dataclasses import replace

    from orchestrator import scenario
    from orchestrator.study import loop

    s = scenario.load("lambda-sweep")
    first = loop.run_sweep(s, tmp_path, fmus, workers=1)
    changed = loop.run_sweep(replace(s, run=replace(s.run, end_time=0.5)), tmp_path, fmus, workers=1)
    assert [p["metrics"]["fuel"] for p in first] != [p["metrics"]["fuel"] for p in changed]


def test_a_sweep_point_failing_the_pi_check_is_refused_unless_forced(fmus, tmp_path, capsys):
    """Case I's near-upright target has no stable decentralised design at 20 ms."""
    path = tmp_path / "upright.toml"
    path.write_text('name = "upright"\ndescription = "case I at 20 ms"\n[move]\nq0_deg = [60.0, -80.0, 80.0]\n'
                    'q_target_deg = [40.0, -90.0, 90.0]\n[run]\nend_time = 0.2\n'
                    '[sweep]\n"controller.sample_period" = [0.02]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--fmus", _fmu_dir(fmus)]) == 1
    assert "PI check failed" in capsys.readouterr().err
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--fmus", _fmu_dir(fmus), "--force"]) == 0
    assert "WARNING: --force" in capsys.readouterr().err
    point = json.loads((out / "points" / "0000" / "point-0000000.json").read_text())
    assert point["pi_check"] == "FAILED (forced)" and point["error"] is None


def test_an_unusable_out_is_refused_before_anything_runs(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    for out in (blocker, blocker / "below"):
        assert main(["run", "case-ii", "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert f"--out {out}: cannot write results there" in err and err.count("\n") == 1
    assert blocker.read_text() == "not a folder"


def test_a_failed_rerun_leaves_the_earlier_results_as_they_were(fmus, tmp_path, monkeypatch):
    """Issue 32 D1: a rerun that fails (here refused by the plant FMU at t = 0) changes no file of the earlier run;
    a run into an empty folder that fails writes its error; files appear with the mode the process's umask gives."""
    from orchestrator import mapping, results, runner, scenario

    out = tmp_path / "out"
    s = scenario.load("case-ii")
    good = runner.run_scenario(s, out, fmus)
    assert good.recording.error is None and (out / "case-ii.png").is_file() and not good.kept_earlier
    before = {p.name: (p.read_bytes(), p.stat().st_mode) for p in out.iterdir()}
    assert all(mode & 0o777 == 0o666 & ~results.UMASK for _, mode in before.values()), before.keys()
    bad = mapping.plant_parameters(s) | {"payload.offset": 5.0}  # refused by the plant FMU at t = 0
    monkeypatch.setattr(mapping, "plant_parameters", lambda _s: bad)
    failed = runner.run_scenario(s, out, fmus)
    assert failed.recording.error and "payload.offset = 5.0 refused" in failed.recording.error
    assert failed.kept_earlier and failed.files == ()
    assert {p.name: (p.read_bytes(), p.stat().st_mode) for p in out.iterdir()} == before
    fresh = runner.run_scenario(s, tmp_path / "fresh", fmus)
    assert not fresh.kept_earlier
    assert json.loads((tmp_path / "fresh" / "case-ii_metrics.json").read_text())["error"] == failed.recording.error


def test_a_folder_named_like_a_shipped_scenario_does_not_hide_it(tmp_path, monkeypatch):
    """Issue 32 P1: `mkdir case-i; nmtf run case-i` said "no such scenario file", and a study's default results
    folder (named after it) broke its resume; a file of that name is still read as the file."""
    from orchestrator import scenario

    monkeypatch.chdir(tmp_path)
    (tmp_path / "case-i").mkdir()
    assert scenario.load("case-i").name == "case-i"
    (tmp_path / "lambda-sweep").mkdir()
    assert scenario.load("lambda-sweep").sweep
    (tmp_path / "mine").mkdir()
    with pytest.raises(scenario.ScenarioError, match=r"mine: no such scenario file \(a folder\)"):
        scenario.load("mine")


@pytest.mark.parametrize(("body", "said"), [
    ("[controller]\nlam = " + "[" * 5000 + "]" * 5000, "its TOML nests deeper than Python's parser can follow"),
    ("[move]\nq0_deg = [" + ", ".join(["0"] * 100_000) + "]", "expected a list of 3 numbers, got [0, 0, 0"),
])
def test_a_hostile_scenario_file_is_refused_in_one_short_line(tmp_path, capsys, body: str, said: str):
    """Issue 32 P2: 5000-deep nesting gave "maximum recursion depth exceeded" naming no file, and a long list was
    echoed whole (a 5 MB line)."""
    path = tmp_path / "hostile.toml"
    path.write_text('name = "x"\ndescription = "y"\n' + body + "\n")
    assert main(["run", str(path)]) == 1
    err = capsys.readouterr().err
    assert said in err and str(path) in err and len(err) < 600 and err.count("\n") == 1


def test_a_build_onto_a_full_disk_leaves_the_earlier_fmu_and_a_damaged_fmu_is_named(tmp_path, monkeypatch, capsys):
    """Issue 32 D2: `nmtf build-fmus` onto a full filesystem left a truncated PumaPlant.fmu, which a later
    `--fmus` run reported as "File is not a zip file" without naming it."""
    import errno
    import os

    from orchestrator.export import build

    out = tmp_path / "fmus"
    assert main(["build-fmus", "--out", str(out)]) == 0
    earlier = (out / "PumaPlant.fmu").read_bytes()
    real_fdopen = os.fdopen

    class Full:  # the disk fills up 100 kB into the new archive
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            self.f.write(data[:100_000])
            raise OSError(errno.ENOSPC, "No space left on device")

    def fdopen(fd, *args, **kwargs):
        f = real_fdopen(fd, *args, **kwargs)
        return Full(f) if ".PumaPlant.fmu." in os.readlink(f"/proc/self/fd/{fd}") else f

    monkeypatch.setattr(os, "fdopen", fdopen)
    with pytest.raises(OSError, match="No space left"):
        build.build_fmus(out, ("plant",))
    monkeypatch.undo()
    assert (out / "PumaPlant.fmu").read_bytes() == earlier and sorted(p.name for p in out.iterdir()) == [
        "NmtfController.fmu", "PumaPlant.fmu"]  # no temporary left either
    (out / "PumaPlant.fmu").write_bytes(earlier[:100_000])  # truncated by other means
    assert main(["run", "case-ii", "--fmus", str(out), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert f"{out / 'PumaPlant.fmu'} is not a whole FMU archive" in err and err.count("\n") == 1
