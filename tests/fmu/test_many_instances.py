"""Many instances in one process: pythonfmu 0.7 runs the FMU script again at every fmi2Instantiate and
releases a reference to the script's namespace it never took; the generated script hands it back
(``orchestrator.export.build``). Its fmi2Instantiate also leaks about 1 kB of Python objects every time, so the
native loader keeps a freed pythonfmu instance for the next fmi2Instantiate of the same folder and name
(``orchestrator/export/loader.c``, ``Core``), which must then behave as a new one. Run in separate processes,
since getting this wrong is a segfault."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

# argv: the .fmu, the number of instances, "keep" (one unpacked copy) or "delete" (a new copy per instance,
# the previous one deleted first, as libcosim does), "unique" (instance names i0, i1, ...) or "same" (one name);
# prints the script namespace's refcount and the first output after one step, per instance
_HOST = r"""
import json, shutil, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu_file, n, mode, naming = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
refcounts, outputs, unzipdir = [], [], None
for i in range(n):
    if unzipdir is None or mode == "delete":
        if unzipdir is not None:
            shutil.rmtree(unzipdir)  # the copy this process imported the packages from is gone
        unzipdir = extract(fmu_file, unzipdir=tempfile.mkdtemp())
        md = read_model_description(unzipdir)
        script = open(f"{unzipdir}/resources/slavemodule.txt").read().strip()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"i{i}" if naming == "unique" else "same")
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


def _host(fmu: Path, n: int, mode: str, naming: str = "unique") -> dict:
    done = subprocess.run([sys.executable, "-c", _HOST, str(fmu), str(n), mode, naming], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("naming", ["unique", "same"])
@pytest.mark.parametrize("key", ["plant", "controller"])
def test_many_instances_in_one_process_neither_crash_nor_leak_the_script(key: str, naming: str,
                                                                         fmus: dict[str, Path]) -> None:
    result = _host(fmus[key], 120, "keep", naming)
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
    # 600 (2 notes per run) without the release; what stays is bounded, not per run: the attributes of the instances
    # the loader keeps (62 after 300 runs and 59 after 900, with the lag and encoder parameters)
    assert int(done.stdout.split()[-1]) < 100, done.stdout


# argv: the .fmu, the warm-up cycles, the cycles per window. Instantiates, runs 10 steps and frees (fmpy's
# FMU2Slave, which also unloads the library; one unpacked copy, one instance name), and prints the bytes that
# tracemalloc sees held more after each of two windows of cycles, per cycle. tracemalloc runs from the start, so
# what the warm-up made and later freed counts.
_CYCLES = r"""
import gc, json, sys, tracemalloc
tracemalloc.start(1)
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu_file, warm, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
unzipdir = extract(fmu_file)
md = read_model_description(unzipdir)
def cycle():
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="run")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(10):
        fmu.doStep(k * 1e-3, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
for _ in range(warm):
    cycle()
held = []
gc.collect()
before = tracemalloc.take_snapshot()
for window in range(2):
    for _ in range(n):
        cycle()
    gc.collect()
    after = tracemalloc.take_snapshot()
    held.append(sum(d.size_diff for d in after.compare_to(before, "filename")) / n)
    before = after
print(json.dumps(held))
"""


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_instantiating_and_freeing_every_run_holds_no_memory_per_run(key: str, fmus: dict[str, Path]) -> None:
    done = subprocess.run([sys.executable, "-c", _CYCLES, str(fmus[key]), "200", "150"], capture_output=True,
                          text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    held = json.loads(done.stdout.strip().splitlines()[-1])
    # the smaller of two windows: a leak shows in both, a one-off (the interned strings' table doubling) in one
    assert min(held) < 100, held  # about 1,000 (plant) and 1,800 (controller) B when pythonfmu instantiated each


# argv: the .fmu, a parameter's and an input's value reference and a value for each, then the outputs' value
# references (comma-separated). Runs, each with an FMU2Slave of its own (fmpy unloads the library after each):
# "same" tweaked (the parameter and input set, a refused step at the end), "same", and so on, then "other". Per
# run: the parameter and input read before initialization, the last successful time and terminated status before
# the first step, the outputs after each of 5 steps, the status after them, how many times pythonfmu ran its
# script (once per fmi2Instantiate it saw), in JSON.
_KEPT = r"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime, fmi2Terminated
fmu_file, p_vr, p_value, u_vr, u_value, outs = sys.argv[1:7]
p_vr, u_vr, p_value, u_value = int(p_vr), int(u_vr), float(p_value), float(u_value)
outs = [int(v) for v in outs.split(",")]
unzipdir = extract(fmu_file)
md = read_model_description(unzipdir)
script = open(f"{unzipdir}/resources/slavemodule.txt").read().strip()
def run(name, tweak):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    r = {"start": fmu.getReal([p_vr, u_vr]), "last": fmu.getRealStatus(fmi2LastSuccessfulTime),
         "terminated": fmu.getBooleanStatus(fmi2Terminated)}
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if tweak:
        fmu.setReal([p_vr], [p_value])
    fmu.exitInitializationMode()
    if tweak:
        fmu.setReal([u_vr], [u_value])
    r["outputs"] = []
    for k in range(5):
        fmu.doStep(k * 1e-3, 1e-3)
        r["outputs"].append(fmu.getReal(outs))
    r["last_after"] = fmu.getRealStatus(fmi2LastSuccessfulTime)
    r["refused"] = False
    if tweak:
        try:
            fmu.doStep(5e-3, -1.0)
        except FMICallException:
            r["refused"] = True
    r["terminated_after"] = fmu.getBooleanStatus(fmi2Terminated)
    fmu.terminate()
    fmu.freeInstance()
    r["script_runs"] = len(sys.modules[script].__dict__["_pythonfmu_instantiations"])
    return r
plan = [("same", i % 2 == 0) for i in range(6)] + [("other", False)]
print(json.dumps([run(name, tweak) for name, tweak in plan]))
"""

_KEPT_ARGS = {  # a parameter and an input, each with a value that changes the outputs, and the outputs
    "plant": ("26", "5.0", "6", "40.0", "0,1,2,3,4,5"),  # payload.mass, u[1]; q, qd
    "controller": ("38", "-250.0", "0", "0.0", "6,7,8"),  # u_min[1], q[1]; u
}


@pytest.mark.parametrize("key", ["plant", "controller"])
def test_an_instance_instantiated_again_under_its_name_behaves_as_a_new_one(key: str, fmus: dict[str, Path]) -> None:
    done = subprocess.run([sys.executable, "-c", _KEPT, str(fmus[key]), *_KEPT_ARGS[key]], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    runs = json.loads(done.stdout.strip().splitlines()[-1])
    fresh = runs[-1]  # under a name never used: pythonfmu instantiates it
    assert fresh["outputs"] != runs[0]["outputs"]  # what the tweaked runs set matters
    for i, r in enumerate(runs):
        assert r["start"] == fresh["start"], i  # nothing an earlier run set is left
        assert math.isnan(r["last"]) and r["terminated"] is False, i  # not the earlier run's (refused) last step
        assert r["last_after"] == pytest.approx(5e-3, abs=1e-12), i
        assert r["outputs"] == (runs[0]["outputs"] if i % 2 == 0 and i < 6 else fresh["outputs"]), i
        assert r["terminated_after"] is r["refused"] is (i % 2 == 0 and i < 6), i
    counts = [r["script_runs"] for r in runs]
    # pythonfmu instantiated for the first runs, until the loader kept its instance (a folder and name are kept
    # once freed before while the library stayed loaded), took that back for the last three runs of "same" (each
    # after a tweaked run, or tweaked), and instantiated for the new name
    assert counts[3:6] == [counts[2]] * 3 and counts[6] == counts[5] + 1, counts
