"""Both FMUs in a C host that has no Python of its own: a fresh process, no PYTHON*, no LD_PRELOAD, no venv.

The host (``c_host/host.c``, compiled against fmpy's FMI 2.0 headers) dlopens ``binaries/linux64/<id>.so``,
which is our native loader (``orchestrator.export.native_loader``): it starts the building Python and forwards to
pythonfmu's binary. The printed outputs (``%.17g``) must equal, bit for bit, an fmpy run of the same calls.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from orchestrator.export.native_loader import REAL_SUFFIX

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
               params: Mapping[str, float], outputs: Sequence[str], steps: int) -> subprocess.CompletedProcess:
    md = read_model_description(str(unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(host), str(unzipdir), md.coSimulation.modelIdentifier, md.guid, str(steps), repr(H),
            ",".join(str(vr[n]) for n in outputs), *(f"{vr[n]}={v!r}" for n, v in inputs.items()),
            *(f"p{vr[n]}={v!r}" for n, v in params.items())]
    return subprocess.run(args, env=dict(env), cwd=unzipdir.parent, capture_output=True, text=True, timeout=120,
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


def test_the_c_host_has_no_python_of_its_own(c_host: Path, bare_env: dict[str, str]) -> None:
    linked = subprocess.run(["ldd", str(c_host)], capture_output=True, text=True, check=True).stdout
    assert "python" not in linked.lower()
    assert not any(k.startswith(("PYTHON", "LD_", "VIRTUAL_ENV")) for k in bare_env)
    assert "venv" not in bare_env["PATH"]


def test_the_fmu_binary_is_the_native_loader_beside_pythonfmus(fmus: dict[str, Path], fresh_extract) -> None:
    for fmu in fmus.values():
        binaries = fresh_extract(fmu) / "binaries" / "linux64"
        assert sorted(p.name for p in binaries.iterdir()) == [f"{fmu.stem}{REAL_SUFFIX}", f"{fmu.stem}.so"]
        loader = (binaries / f"{fmu.stem}.so").read_bytes()
        assert b"libpython" in loader and b"finalizePythonInterpreter" in loader


def test_both_fmus_run_in_a_c_host_exactly_as_in_fmpy(fmus: dict[str, Path], fresh_extract, c_host: Path,
                                                     bare_env: dict[str, str]) -> None:
    for name, (inputs, params, outputs, steps) in CASES.items():
        done = run_c_host(c_host, fresh_extract(fmus[_key(name)]), bare_env, inputs,
                          params, outputs, steps)
        assert done.returncode == 0, (name, done.returncode, done.stderr[-3000:])
        rows = [line.split(",") for line in done.stdout.split()]
        assert [int(r[0]) for r in rows] == list(range(steps + 1))
        got = [[float(v) for v in r[1:]] for r in rows]
        expected = run_fmpy(fresh_extract(fmus[_key(name)]), inputs, params, outputs, steps)
        np.testing.assert_array_equal(np.array(got), np.array(expected), err_msg=name)  # NaN == NaN here
        assert got[0] != got[-1]
        assert "status 3" not in done.stderr and "status 4" not in done.stderr, done.stderr


def _key(model: str) -> str:
    return {"PumaPlant": "plant", "NmtfController": "controller"}[model]
