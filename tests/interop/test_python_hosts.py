"""The FMUs in another CPython than the one that built them, on a "machine" without the build Python: a fresh venv
of CPython 3.10 or 3.12 with only what a Python host needs (numpy for the FMUs, fmpy as the host; no scipy, no
pythonfmu), the build venv and CPython hidden (a private mount namespace, where this runs as root), and the fmpy
example of docs/fmus.md run there against `nmtf run`'s own numbers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hosts import can_hide, without_build_python

from orchestrator.cli import main
from orchestrator.results import read_timeseries

DOC = Path(__file__).resolve().parents[2] / "docs" / "fmus.md"  # the fmpy example
HOST_NEEDS = ("numpy>=1.22", "fmpy")  # docs/fmus.md, "What a host machine needs": Python hosts


@pytest.fixture(scope="session", params=["3.10", "3.12"])
def host_python(request, make_venv) -> Path:
    """A venv of another CPython with the host's requirements only (not this project)."""
    return make_venv(request.param, HOST_NEEDS)


def _example() -> str:
    text = DOC.read_text()
    start = text.index("```python\n", text.index("<!-- example: fmpy closed loop -->")) + len("```python\n")
    return text[start:text.index("```", start)]


def test_the_python_host_docs_install_what_this_test_installs() -> None:
    """docs/fmus.md's command for a Python host installs exactly HOST_NEEDS, the set these tests run the FMUs with."""
    text = DOC.read_text()
    block = text[text.index("```bash\n", text.index("*Python hosts*")):]
    install = next(line for line in block.splitlines() if "pip install" in line)
    assert install.split("pip install", 1)[1].split() == [f'"{n}"' if ">" in n else n for n in HOST_NEEDS]


def _host_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}


def test_both_fmus_run_in_another_python_and_give_nmtf_runs_numbers(host_python: Path, fmus, tmp_path) -> None:
    out = tmp_path / "run"
    assert main(["run", "case-ii", "--out", str(out), "--fmus", str(fmus["plant"].parent)]) == 0
    script = tmp_path / "example.py"
    script.write_text(_example())
    cmd = [str(host_python), str(script), str(fmus["plant"].parent), str(out / "case-ii_pi_design.json")]
    hidden = can_hide() is None  # on a user's machine without root the build Python stays visible
    done = subprocess.run(without_build_python(cmd) if hidden else cmd, capture_output=True, text=True, timeout=300,
                          check=False, cwd=tmp_path, env=_host_env())
    assert done.returncode == 0, done.stderr[-3000:]
    assert "3.1" in subprocess.run([str(host_python), "-c", "import sys; print(sys.version)"], capture_output=True,
                                   text=True, check=True).stdout and str(host_python) != sys.executable
    names, data = read_timeseries(out / "case-ii.csv")
    want = [float(data[-1, names.index(f"q[{j}]")]) for j in (1, 2, 3)]
    got = [float(v) for v in done.stdout.split()]
    assert got == pytest.approx(want, abs=1e-12, rel=0)  # bit for bit here; 1e-12 allowed across versions


def test_a_python_host_without_numpy_gets_one_line_naming_it(fmus, tmp_path) -> None:
    """A Python host in which numpy cannot be imported (fmpy itself needs numpy, so the host blocks the import
    after loading fmpy: to the check this Python has no numpy): fmi2Instantiate returns NULL and the one line
    logged says what is missing and the command that installs it."""
    code = ("import sys\nfrom fmpy import extract, read_model_description\nfrom fmpy.fmi2 import FMU2Slave\n"
            "unzipped = extract(sys.argv[1])\nmd = read_model_description(unzipped)\n"
            "fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier)\n"
            "sys.modules['numpy'] = None\ntry:\n    fmu.instantiate()\n"
            "except Exception as exc:\n    print('refused:', exc)\n")
    done = subprocess.run([sys.executable, "-c", code, str(fmus["controller"])], capture_output=True, text=True,
                          timeout=300, check=False, cwd=tmp_path, env=_host_env())
    assert "refused: Failed to instantiate model" in done.stdout, (done.stdout, done.stderr[-2000:])
    errors = [line for line in done.stdout.splitlines() if line.startswith("[ERROR]")]
    assert len(errors) == 1, done.stdout
    assert "NmtfController: the Python in this process cannot run it" in errors[0] and "lacks numpy>=1.22" in errors[0]
    assert f"install with: {sys.executable} -m pip install 'numpy>=1.22'" in errors[0]
