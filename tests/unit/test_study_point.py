"""A study point's summary (``study.point.summary_of``) says what happened to it."""

from __future__ import annotations

from pathlib import Path

from orchestrator import runner, scenario
from orchestrator.study import point


def _upright(tmp_path: Path) -> scenario.Scenario:
    """Case I's near-upright target at 20 ms: no stable decentralised PI design (as in test_cli)."""
    path = tmp_path / "upright.toml"
    path.write_text('name = "upright"\ndescription = "case I at 20 ms"\n[move]\nq0_deg = [60.0, -80.0, 80.0]\n'
                    'q_target_deg = [40.0, -90.0, 90.0]\n[run]\nend_time = 0.2\n'
                    '[controller]\nsample_period = 0.02\n')
    return scenario.load(path)


def test_a_point_refused_for_its_failed_pi_design_is_labelled_refused_not_forced(tmp_path) -> None:
    """A refused point was not run: its summary said "FAILED (forced)", as if --force had run it anyway."""
    result = runner.run_scenario(_upright(tmp_path), None, fmus={}, figures=False)  # refused: no FMU is opened
    summary = point.summary_of({}, result)
    assert summary["error"].startswith("PI check failed, run refused") and summary["metrics"] is None
    assert summary["pi_check"] == "FAILED (refused)"
