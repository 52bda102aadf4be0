"""Both FMUs built once per test session, fresh from this checkout (never from the user's build cache), and the
synthetic summaries of a two-law study over random moves that the study, figure and report tests read."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest

from orchestrator.runner import build_fmus_into


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """PumaPlant.fmu and NmtfController.fmu, built as ``nmtf build-fmus`` builds them: key -> .fmu path."""
    return build_fmus_into(tmp_path_factory.mktemp("fmus"))


@pytest.fixture
def law_study(tmp_path: Path) -> Callable[..., tuple]:
    """``make(moves, payload_mass=(0.0,), never_at_rest=())`` -> (scenario, summaries): NMTF against NMTF+ over
    ``moves`` random moves, each point's summary as ``run_sweep`` gives it, made up (NMTF+ cheaper and sooner),
    the optimum's J_opt 65 N m s and T_opt 0.25 s; the points ``never_at_rest`` did not come to rest."""
    from orchestrator import scenario
    from orchestrator.study import point

    def make(moves: int, payload_mass: tuple[float, ...] = (0.0,), never_at_rest: tuple[int, ...] = ()) -> tuple:
        path = tmp_path / "laws.toml"
        path.write_text(f'name = "laws"\ndescription = "NMTF against NMTF+"\n[random]\nmoves = {moves}\nseed = 1\n'
                        f"payload_mass = {list(payload_mass)}\n"
                        '[sweep]\n"controller.law" = ["nmtf", "nmtf+"]\n')
        s = scenario.load(path)
        points = []
        for i, (a, p) in enumerate(s.iter_points()):
            plus = a["controller.law"] == "nmtf+"
            t, j = (0.3 + 0.01 * i, 70.0 + i) if plus else (0.5 + 0.01 * i, 200.0 + 3 * i)
            points.append({
                "index": i, "assignment": a, "label": scenario.point_label(a), "error": None, "move": point.move_of(p),
                "optimum": {"J_opt": 65.0, "T_opt": 0.25, "J_ratio": j / 65.0, "T_ratio": t / 0.25},
                "metrics": {"time_to_rest": math.nan if i in never_at_rest else t, "cost_to_rest": j,
                            "fuel_to_rest": j - 100 * t, "overshoot_pct": [1.0, 2.0, 3.0],
                            "settling_time_2pct": t - 0.05, "settling_time_half_deg": t - 0.02,
                            "peak_torque_ratio": [1.0, 0.8, 0.5]}})
        return s, points

    return make
