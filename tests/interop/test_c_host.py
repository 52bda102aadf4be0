"""Both FMUs in a C host that has no Python of its own: a fresh process, no PYTHON*, no LD_PRELOAD, no venv.

The host (``c_host/host.c``, compiled against fmpy's FMI 2.0 headers) dlopens ``binaries/linux64/<id>.so``,
which is our native loader (``orchestrator.export.native_loader``): it finds a Python, starts it and forwards to
pythonfmu's binary. With the build Python there, the printed outputs (``%.17g``) must equal an fmpy run of the
same calls bit for bit; on a "machine" without it (the build venv and CPython hidden in a private mount
namespace) and another CPython named by ``NMTF_FMU_PYTHON``, to 1e-12. A Python without the requirements, or no
Python at all, gives one logged line that says what was tried and how to fix it.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from hosts import can_hide, without_build_python

from orchestrator.export.native_loader import REAL_SUFFIX

REQUIREMENTS = ("numpy>=1.22",)  # resources/requirements.txt of both FMUs

CASE_I_START = tuple(math.radians(a) for a in (60.0, -80.0, 80.0))
CASE_I_TARGET = tuple(math.radians(a) for a in (40.0, -90.0, 90.0))
CASES = {  # model: (inputs held every step, parameters, outputs, steps)
    "PumaPlant": ({"u[1]": 20.0, "u[2]": 100.0, "u[3]": -30.0}, {"payload.mass": 1.5}, ["q[1]", "q[2]", "q[3]",
                  "qd[1]", "qd[2]", "qd[3]", "energy.kinetic"], 40),
    "NmtfController": ({**{f"q[{j + 1}]": v for j, v in enumerate(CASE_I_START)}, "qd[1]": 0.0, "qd[2]": 0.0,
                        "qd[3]": 0.0}, {f"q_target[{j + 1}]": v for j, v in enumerate(CASE_I_TARGET)},
                       ["u[1]", "u[2]", "u[3]", "lambda_j[1]", "lambda_j[2]", "lambda_j[3]", "T_sync"], 25),
}
H = 1e-3


def run_c_host(host: Path, unzipdir: Path, env: Mapping[str, str], inputs: Mapping[str, float],
               params: Mapping[str, float], outputs: Sequence[str], steps: int, hidden: bool = False,
               guid: str | None = None) -> subprocess.CompletedProcess:
    """The C host on one FMU (``hidden``: with the build Python hidden, see conftest.without_build_python)."""
    md = read_model_description(str(unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(host), str(unzipdir), md.coSimulation.modelIdentifier, guid or md.guid, str(steps), repr(H),
            ",".join(str(vr[n]) for n in outputs), *(f"{vr[n]}={v!r}" for n, v in inputs.items()),
            *(f"p{vr[n]}={v!r}" for n, v in params.items())]
    return subprocess.run(without_build_python(args) if hidden else args, env=dict(env), cwd=unzipdir.parent,
                          capture_output=True, text=True, timeout=120,
                          check=False)


def run_fmpy(unzipdir: Path, inputs: Mapping[str, float], params: Mapping[str, float], outputs: Sequence[str],
             steps: int) -> list[list[float]]:
    md = read_model_description(str(unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="fmpy")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[n] for n in params], list(params.values()))
    fmu.setReal([vr[n] for n in inputs], list(inputs.values()))
    fmu.exitInitializationMode()
    out = [vr[n] for n in outputs]
    rows = [fmu.getReal(out)]
    for k in range(steps):
        fmu.setReal([vr[n] for n in inputs], list(inputs.values()))
        fmu.doStep(k * H, H)
        rows.append(fmu.getReal(out))
    fmu.terminate()
    fmu.freeInstance()
    return rows


def _env_seen(stderr: str) -> dict[str, str]:
    """The environment the host printed (``env KEY=VALUE`` lines): what the FMU could see."""
    return dict(line[4:].split("=", 1) for line in stderr.splitlines() if line.startswith("env ") and "=" in line)


def _logged(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("[c_host status")]


def _run_both(host: Path, fmus: dict[str, Path], fresh_extract, env: dict[str, str], hidden: bool = False
              ) -> dict[str, tuple[subprocess.CompletedProcess, list[list[float]], list[list[float]]]]:
    """Each FMU in the C host (with the build Python hidden, if asked) and in fmpy here: (run, got, expected)."""
    out = {}
    for name, (inputs, params, outputs, steps) in CASES.items():
        done = run_c_host(host, fresh_extract(fmus[_key(name)]), env, inputs, params, outputs, steps, hidden)
        assert done.returncode == 0, (name, done.returncode, done.stderr[-3000:])
        rows = [line.split(",") for line in done.stdout.split()]
        assert [int(r[0]) for r in rows] == list(range(steps + 1))
        got = [[float(v) for v in r[1:]] for r in rows]
        expected = run_fmpy(fresh_extract(fmus[_key(name)]), inputs, params, outputs, steps)
        assert got[0] != got[-1]
        assert not any(f"status {s}" in line for line in _logged(done.stderr) for s in (2, 3, 4)), done.stderr
        out[name] = (done, got, expected)
    return out


def test_the_c_host_has_no_python_of_its_own(c_host: Path, fmus: dict[str, Path], fresh_extract,
                                            bare_env: dict[str, str]) -> None:
    linked = subprocess.run(["ldd", str(c_host)], capture_output=True, text=True, check=True).stdout
    assert "python" not in linked.lower()
    inputs, params, outputs, _ = CASES["PumaPlant"]
    done = run_c_host(c_host, fresh_extract(fmus["plant"]), bare_env, inputs, params, outputs, 1)
    seen = _env_seen(done.stderr)
    assert seen and seen["PATH"] == bare_env["PATH"], done.stderr[-2000:]
    assert not any(k.startswith(("PYTHON", "LD_", "VIRTUAL_ENV", "CONDA")) for k in seen), seen
    assert not any(sys.prefix in v or "venv" in v for v in seen.values()), seen


def test_the_fmu_binary_is_the_native_loader_beside_pythonfmus(fmus: dict[str, Path], fresh_extract) -> None:
    for fmu in fmus.values():
        binaries = fresh_extract(fmu) / "binaries" / "linux64"
        assert sorted(p.name for p in binaries.iterdir()) == [f"{fmu.stem}{REAL_SUFFIX}", f"{fmu.stem}.so"]
        loader = (binaries / f"{fmu.stem}.so").read_bytes()
        assert b"NMTF_FMU_PYTHON" in loader and b"finalizePythonInterpreter" in loader
        assert b"def problem(path)" in loader  # the probe (python_probe.py) travels inside it


def test_both_fmus_run_in_a_c_host_exactly_as_in_fmpy(fmus: dict[str, Path], fresh_extract, c_host: Path,
                                                     bare_env: dict[str, str]) -> None:
    for name, (done, got, expected) in _run_both(c_host, fmus, fresh_extract, bare_env).items():
        np.testing.assert_array_equal(np.array(got), np.array(expected), err_msg=name)  # NaN == NaN here
        note = [m for m in _logged(done.stderr) if "running in Python" in m]
        assert len(note) == 1 and f"({sys.executable})" in note[0] and "the build Python" in note[0], done.stderr


def test_on_a_machine_without_the_build_python_nmtf_fmu_python_runs_both(
        fmus: dict[str, Path], fresh_extract, c_host: Path, bare_env: dict[str, str], make_venv) -> None:
    why = can_hide()
    if why:
        pytest.skip(why)
    python = make_venv("3.13", REQUIREMENTS)  # another CPython, with only what the FMUs declare
    gone = subprocess.run(without_build_python(["sh", "-c", 'test ! -e "$0"', sys.executable]), check=False)
    assert gone.returncode == 0  # inside the namespace the build Python is not there
    env = {**bare_env, "NMTF_FMU_PYTHON": str(python)}
    for name, (done, got, expected) in _run_both(c_host, fmus, fresh_extract, env, hidden=True).items():
        np.testing.assert_allclose(np.array(got), np.array(expected), rtol=1e-12, atol=1e-12, err_msg=name)
        note = [m for m in _logged(done.stderr) if "running in Python" in m]
        assert len(note) == 1 and "Python 3.13." in note[0] and "found as NMTF_FMU_PYTHON" in note[0], note


def test_a_python_without_the_requirements_is_refused_in_one_line(fmus: dict[str, Path], fresh_extract,
                                                                  c_host: Path, bare_env: dict[str, str],
                                                                  make_venv) -> None:
    python = make_venv("3.13", ())
    inputs, params, outputs, _ = CASES["NmtfController"]
    done = run_c_host(c_host, fresh_extract(fmus["controller"]), {**bare_env, "NMTF_FMU_PYTHON": str(python)},
                      inputs, params, outputs, 1)
    assert done.returncode == 4, done.stderr[-2000:]  # fmi2Instantiate returned NULL
    errors = [m for m in _logged(done.stderr) if "status 3" in m]
    assert len(errors) == 1, done.stderr[-2000:]
    assert f"NMTF_FMU_PYTHON {python}" in errors[0] and "lacks numpy>=1.22" in errors[0]
    assert f"install with: {python} -m pip install 'numpy>=1.22'" in errors[0]


@pytest.mark.parametrize(("script", "said"), [
    ("sleep 30", "it did not answer within 2 s (killed; NMTF_FMU_PROBE_TIMEOUT sets the bound)"),
    ("sleep 30 & exit 0", "it did not answer within 2 s (killed"),  # gone, its child holding the probe's stdout
    ("echo version=2.7.18; exit 1", "it is Python 2.7.18, too old: this FMU needs CPython 3.10-3.13"),
    ("exit 3", "it did not answer (is it a CPython?)"),
])
def test_a_candidate_python_that_hangs_or_is_too_old_is_refused_in_bounded_time(
        fmus: dict[str, Path], fresh_extract, c_host: Path, bare_env: dict[str, str], tmp_path: Path, script: str,
        said: str) -> None:
    """Issue 32 H4, P11: the probe of NMTF_FMU_PYTHON had no timeout (fmi2Instantiate never returned), and a
    Python 2.7 was "not answering"; the probe's first stage now says the version in any Python."""
    fake = tmp_path / "python"
    fake.write_text(f"#!/bin/sh\n{script}\n")
    fake.chmod(0o755)
    inputs, params, outputs, _ = CASES["PumaPlant"]
    env = {**bare_env, "NMTF_FMU_PYTHON": str(fake), "NMTF_FMU_PROBE_TIMEOUT": "2"}
    done = run_c_host(c_host, fresh_extract(fmus["plant"]), env, inputs, params, outputs, 1)
    assert done.returncode == 4, done.stderr[-2000:]  # fmi2Instantiate returned NULL
    errors = [m for m in _logged(done.stderr) if "status 3" in m]
    assert len(errors) == 1 and f"NMTF_FMU_PYTHON {fake}: {said}" in errors[0], errors


def test_with_no_python_at_all_the_refusal_says_what_was_tried(fmus: dict[str, Path], fresh_extract,
                                                               c_host: Path, tmp_path: Path) -> None:
    why = can_hide()
    if why:
        pytest.skip(why)
    empty = tmp_path / "bin"
    empty.mkdir()
    inputs, params, outputs, _ = CASES["PumaPlant"]
    done = run_c_host(c_host, fresh_extract(fmus["plant"]), {"PATH": str(empty), "LANG": "C"}, inputs, params,
                      outputs, 1, hidden=True)
    assert done.returncode == 4, done.stderr[-2000:]
    errors = [m for m in _logged(done.stderr) if "status 3" in m]
    assert len(errors) == 1, done.stderr[-2000:]
    for said in (f"the build Python {sys.executable}: No such file", "python3 on PATH python3: cannot run it",
                 "NMTF_FMU_PYTHON is not set", "Set NMTF_FMU_PYTHON to the python of a CPython 3.10-3.13"):
        assert said in errors[0], errors[0]


def test_a_wrong_guid_is_refused(fmus: dict[str, Path], fresh_extract, c_host: Path,
                                 bare_env: dict[str, str]) -> None:
    inputs, params, outputs, _ = CASES["PumaPlant"]
    done = run_c_host(c_host, fresh_extract(fmus["plant"]), bare_env, inputs, params, outputs, 1,
                      guid="{00000000-0000-0000-0000-000000000000}")
    assert done.returncode == 4
    errors = [m for m in _logged(done.stderr) if "status 3" in m]
    assert len(errors) == 1 and "GUID {00000000-0000-0000-0000-000000000000} is not this FMU's" in errors[0]


def _key(model: str) -> str:
    return {"PumaPlant": "plant", "NmtfController": "controller"}[model]
