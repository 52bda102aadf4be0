"""docs/fmus.md's fmpy example, run as a user would copy it: the same closed loop as `nmtf run case-ii`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from orchestrator.cli import main
from orchestrator.results import read_timeseries

DOC = Path(__file__).resolve().parents[2] / "docs" / "fmus.md"  # the fmpy example


def _example() -> str:
    text = DOC.read_text()
    start = text.index("```python\n", text.index("<!-- example: fmpy closed loop -->")) + len("```python\n")
    return text[start:text.index("```", start)]


def test_the_readme_fmpy_example_is_nmtf_runs_loop(fmus: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "case-ii", "--out", str(out), "--fmus", str(fmus["plant"].parent)]) == 0
    script = tmp_path / "example.py"
    script.write_text(_example())
    assert len(_example().splitlines()) <= 40
    done = subprocess.run([sys.executable, str(script), str(fmus["plant"].parent), str(out / "case-ii_pi_design.json")],
                          capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    q = [float(v) for v in done.stdout.split()]
    names, data = read_timeseries(out / "case-ii.csv")
    assert data[-1, names.index("time")] == 1.0
    assert q == [float(data[-1, names.index(f"q[{j}]")]) for j in (1, 2, 3)]  # bit for bit: the run's last row
