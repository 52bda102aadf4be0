"""The FMUs in another CPython than the one that built them: a fresh venv with only what a Python host needs
(numpy, scipy, fmpy, pythonfmu), the README's fmpy example run there against `nmtf run`'s own numbers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cli import main
from orchestrator.results import read_timeseries

README = Path(__file__).resolve().parents[2] / "README.md"
PYENV = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
HOST_NEEDS = ("numpy", "scipy", "fmpy", "pythonfmu>=0.7,<0.8")  # README: "What a Python host needs"


def _interpreter(version: str) -> Path | None:
    found = sorted(PYENV.glob(f"{version}.*/bin/python"))
    return found[-1] if found else None


@pytest.fixture(scope="session", params=["3.10", "3.12"])
def host_python(request, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv of another CPython with the host's requirements only (not this project)."""
    base = _interpreter(request.param)
    if base is None:
        pytest.skip(f"no CPython {request.param} under {PYENV} (pyenv) on this machine")
    venv = tmp_path_factory.mktemp(f"py{request.param}") / "venv"
    subprocess.run([str(base), "-m", "venv", str(venv)], check=True, timeout=300)
    done = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", *HOST_NEEDS],
                          capture_output=True, text=True, timeout=900, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return venv / "bin" / "python"


def _example() -> str:
    text = README.read_text()
    start = text.index("```python\n", text.index("<!-- example: fmpy closed loop -->")) + len("```python\n")
    return text[start:text.index("```", start)]


def test_both_fmus_run_in_another_python_and_give_nmtf_runs_numbers(host_python: Path, fmus, tmp_path) -> None:
    out = tmp_path / "run"
    assert main(["run", "case-ii", "--out", str(out), "--fmus", str(fmus["plant"].parent)]) == 0
    script = tmp_path / "example.py"
    script.write_text(_example())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    done = subprocess.run([str(host_python), str(script), str(fmus["plant"].parent),
                           str(out / "case-ii_pi_design.json")], capture_output=True, text=True, timeout=300,
                          check=False, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "3.1" in subprocess.run([str(host_python), "-c", "import sys; print(sys.version)"], capture_output=True,
                                   text=True, check=True).stdout and str(host_python) != sys.executable
    names, data = read_timeseries(out / "case-ii.csv")
    want = [float(data[-1, names.index(f"q[{j}]")]) for j in (1, 2, 3)]
    got = [float(v) for v in done.stdout.split()]
    assert got == pytest.approx(want, abs=1e-12, rel=0)  # bit for bit here; 1e-12 allowed across versions
