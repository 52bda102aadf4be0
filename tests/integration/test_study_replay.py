"""A study's points, replayed one at a time: ``nmtf run STUDY --point N`` runs exactly row N of ``nmtf sweep``'s
table (issue 29), and an override never writes into another run's folder."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from orchestrator.cli import default_out, main
from orchestrator.study.folder import point_file

STUDY = ('name = "laws-tiny"\ndescription = "NMTF against NMTF+ on two random moves"\n'
         '[random]\nmoves = 2\nseed = 5\npayload_mass = [0.0, 2.25]\n[run]\nend_time = 0.8\n'
         '[sweep]\n"controller.law" = ["nmtf", "nmtf+"]\n')


def test_a_replayed_point_equals_its_row_of_the_study_bit_for_bit(fmus, tmp_path, monkeypatch, capsys) -> None:
    pytest.importorskip("casadi", reason="NMTF+ needs the 'optimal' extra (CI installs it)")
    path = tmp_path / "laws-tiny.toml"
    path.write_text(STUDY)
    fmu_dir = str(fmus["plant"].parent)
    assert main(["sweep", str(path), "--out", str(tmp_path / "study"), "--workers", "2", "--fmus", fmu_dir]) == 0
    monkeypatch.chdir(tmp_path)
    for n in (1, 2):  # NMTF+ on move 0, NMTF on move 1
        assert main(["run", str(path), "--point", str(n), "--fmus", fmu_dir]) == 0
        row = json.loads(point_file(tmp_path / "study", n).read_text())
        run = json.loads((tmp_path / "results" / f"laws-tiny@point={n}" / "laws-tiny_metrics.json").read_text())
        assert run["metrics"] == row["metrics"] and run["T_sync"] == row["T_sync"]
        assert run["law"] == row["assignment"]["controller.law"]
        assert (tmp_path / "results" / f"laws-tiny@point={n}" / "laws-tiny.png").is_file()
    out = capsys.readouterr().out
    assert "point 1 of laws-tiny: controller.law=nmtf+, random.move=0" in out
    assert main(["run", str(path), "--point", "4", "--fmus", fmu_dir]) == 1
    assert "--point 4: laws-tiny has points 0 to 3" in capsys.readouterr().err
    assert main(["run", str(path), "--fmus", fmu_dir]) == 1
    assert "--point N" in capsys.readouterr().err


def _args(scenario: str, sets=(), point=None) -> argparse.Namespace:
    return argparse.Namespace(scenario=scenario, sets=list(sets), point=point)


def test_no_override_writes_into_another_runs_folder() -> None:
    """Issue 29: ``nmtf run case-ii --set ...`` and ``NAME@LAM`` silently overwrote ``results/case-ii/``."""
    plain = default_out("case-ii", _args("case-ii"))
    assert plain == Path("results") / "case-ii"
    assert default_out("case-ii", _args("case-ii@500", ["plant.payload_mass=2.25"])) == \
        Path("results") / "case-ii@500,plant.payload_mass=2.25"
    variants = [_args("case-ii@500"), _args("case-ii", ["controller.lam=500"]), _args("random-200", point=3),
                _args("case-ii", ["move.q_target_deg=[0, -60, 200]"]), _args("case-ii", ["x=" + "9" * 300]),
                _args("case-ii", ["x=" + "9" * 299 + "8"])]
    folders = [default_out("case-ii", a) for a in variants]
    assert len(set(folders)) == len(folders) and plain not in folders
    assert all(len(f.name) <= len("case-ii@") + 120 and len(f.parts) == 2 for f in folders)
