"""Many instances in one process: pythonfmu 0.7 runs the FMU script again at every fmi2Instantiate and
releases a reference to the script's namespace it never took; the generated script hands it back
(``orchestrator.export.build``). Run in a separate process, since getting this wrong is a segfault."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

# argv: the .fmu, the number of instances, "keep" (one unpacked copy) or "delete" (a new copy per instance,
# the previous one deleted first, as libcosim does); prints the script namespace's refcount and the first
# output after one step, per instance
_HOST = r"""
import json, shutil, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu_file, n, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
refcounts, outputs, unzipdir = [], [], None
for i in range(n):
    if unzipdir is None or mode == "delete":
        if unzipdir is not None:
            shutil.rmtree(unzipdir)  # the copy this process imported the packages from is gone
        unzipdir = extract(fmu_file, unzipdir=tempfile.mkdtemp())
        md = read_model_description(unzipdir)
        script = open(f"{unzipdir}/resources/slavemodule.txt").read().strip()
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


def _host(fmu: Path, n: int, mode: str) -> dict:
    done = subprocess.run([sys.executable, "-c", _HOST, str(fmu), str(n), mode], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_many_instances_in_one_process_neither_crash_nor_leak_the_script(key: str, fmus: dict[str, Path]) -> None:
    result = _host(fmus[key], 120, "keep")
    assert len(set(result["refcounts"])) == 1, result["refcounts"][:5]  # every instance hands its reference back
    assert len(set(result["outputs"])) == 1  # and every instance computes the same first step


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_an_instance_after_the_first_unpacked_copy_was_deleted_still_runs(key: str,
                                                                           fmus: dict[str, Path]) -> None:
    first, second = _host(fmus[key], 2, "delete")["outputs"]
    assert first == second


# argv: the FMUs' folder. Runs case II (10 samples; the controller logs its sync note for two joints each run) 40
# times to warm up, then 300 times under tracemalloc, and prints how many objects made on the controller's own
# lines are still held (pythonfmu 0.7 leaked a reference to every delivered message: 600 here)
_SOAK = r"""
import gc, logging, sys, tracemalloc
from dataclasses import replace
from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache
from orchestrator.runner import setup_for
logging.disable(logging.WARNING)
fmus = {"plant": f"{sys.argv[1]}/PumaPlant.fmu", "controller": f"{sys.argv[1]}/NmtfController.fmu"}
s = scenario.load("case-ii")
setup = setup_for(replace(s, run=replace(s.run, end_time=0.009)), fmus)
cache = FmuCache()
for _ in range(40):
    master.run(setup, cache)
gc.collect()
tracemalloc.start(1)
before = tracemalloc.take_snapshot()
for _ in range(300):
    master.run(setup, cache)
gc.collect()
after = tracemalloc.take_snapshot()
print(sum(max(st.count_diff, 0) for st in after.compare_to(before, "lineno")
          if st.traceback[-1].filename.endswith("nmtf_controller/fmu.py")))
"""


def test_logged_messages_are_not_leaked_by_the_wrapper(fmus: dict[str, Path]) -> None:
    done = subprocess.run([sys.executable, "-c", _SOAK, str(fmus["plant"].parent)], capture_output=True, text=True,
                          timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert int(done.stdout.split()[-1]) < 60, done.stdout  # 600 (2 notes per run) without the release
