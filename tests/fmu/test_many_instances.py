"""Many instances in one process: pythonfmu 0.7 runs the FMU script again at every fmi2Instantiate and
releases a reference to the script's namespace it never took; the generated script hands it back
(``orchestrator.build``). Run in a separate process, since getting this wrong is a segfault."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

INSTANCES = 120

_HOST = r"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
unzipdir = extract(sys.argv[1], unzipdir=sys.argv[2])
md = read_model_description(unzipdir)
script = open(f"{unzipdir}/resources/slavemodule.txt").read().strip()
refcounts, outputs = [], []
for i in range(int(sys.argv[3])):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"i{i}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    outputs.append(fmu.getReal([0])[0])
    fmu.terminate()
    fmu.freeInstance()
    refcounts.append(sys.getrefcount(sys.modules[script].__dict__))
print(json.dumps({"refcounts": refcounts, "outputs": outputs}))
"""


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_many_instances_in_one_process_neither_crash_nor_leak_the_script(key: str, built_fmus: dict[str, Path],
                                                                         tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-c", _HOST, str(built_fmus[key]), str(tmp_path / "unzip"),
                           str(INSTANCES)], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(set(result["refcounts"])) == 1, result["refcounts"][:5]  # every instance hands its reference back
    assert len(set(result["outputs"])) == 1  # and every instance computes the same first step


_DELETED = r"""
import json, shutil, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
outputs = []
for i in range(2):
    unzipdir = extract(sys.argv[1], unzipdir=tempfile.mkdtemp())
    md = read_model_description(unzipdir)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"i{i}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    outputs.append(fmu.getReal([0])[0])
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipdir)  # as libcosim does: the copy this process imported the packages from is gone
print(json.dumps(outputs))
"""


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_an_instance_after_the_first_unpacked_copy_was_deleted_still_runs(key: str,
                                                                           built_fmus: dict[str, Path]) -> None:
    done = subprocess.run([sys.executable, "-c", _DELETED, str(built_fmus[key])], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    first, second = json.loads(done.stdout.strip().splitlines()[-1])
    assert first == second
