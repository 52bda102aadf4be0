"""Soak: many runs of the FMUs in one process, and the resident memory (VmRSS) that stays behind.

Two ways a host runs an FMU many times, each measured in a process of its own:

- ``reused``: the instances are instantiated once and reset (``fmi2Reset``) between runs, as ``FmuCache`` does for
  a sweep worker;
- ``fresh``: every run instantiates and frees its instances (``fmi2FreeInstance``; fmpy then unloads the library),
  the unpacked FMU reused, as a host that instantiates and frees each run does.

and three loads: ``plant`` and ``controller`` alone (fmpy's FMU2Slave: instantiate or reset, setupExperiment, case
II's parameters, enter/exitInitializationMode, 10 doSteps of 1 ms, terminate, freeInstance or not) and ``both``
(case II's closed loop through ``master.run``, 10 samples, with a reusing or a non-reusing ``FmuCache``).
``--baselines`` adds two FMUs built on the spot and run the same way: a trivial C FMU (what fmpy, ctypes and a
library load cost per run) and a trivial pythonfmu FMU with pythonfmu's own binary (what pythonfmu costs).

Printed per load and way: RSS after ``--warm`` runs, after ``--runs`` more, the growth, per run, and the FMI calls
that failed. ``--trace N`` also prints the N largest tracemalloc differences (by traceback) between those two
points: what Python holds more; RSS growth that tracemalloc does not see is native. tracemalloc's own memory
inflates RSS, so take RSS figures from a run without ``--trace``.

    python benchmarks/soak.py [--runs 1200] [--warm 200] [--ways reused,fresh] [--loads plant,controller,both]
                              [--baselines] [--trace N]
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import subprocess
import sys
import tempfile
import tracemalloc
import zipfile
from collections.abc import Callable
from ctypes import byref
from dataclasses import replace
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache, Unpacked
from orchestrator.export import native_loader
from orchestrator.export.build import cached_fmus
from orchestrator.runner import setup_for

WAYS = ("reused", "fresh")
LOADS = ("plant", "controller", "both")
BASELINES = ("trivial-c", "trivial-pythonfmu")
STEPS = 10  # doSteps (closed-loop samples) per run
STEP = 1e-3  # s


def rss_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def case_ii() -> scenario.Scenario:
    s = scenario.load("case-ii")
    return replace(s, run=replace(s.run, end_time=(STEPS - 1) * STEP))


# ---- one run of one FMU through fmpy -----------------------------------------------------------------------------

class SingleFmu:
    """Runs of one FMU with fmpy's FMU2Slave: instantiated afresh and freed, or instantiated once and reset."""

    def __init__(self, path: Path, params: dict, way: str):
        self.cache = FmuCache()
        self.u: Unpacked = self.cache.unpacked(path)
        self.params, self.way = params, way
        self.callbacks = fmi2CallbackFunctions()  # outlives every instance
        self.callbacks.logger = fmi2CallbackLoggerTYPE(lambda *_: None)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(byref(self.callbacks))
        self.kept: FMU2Slave | None = None
        self.errors = 0

    def _instance(self) -> FMU2Slave:
        if self.kept is not None:
            self.kept.reset()
            return self.kept
        fmu = FMU2Slave(guid=self.u.guid, unzipDirectory=self.u.unzipdir, modelIdentifier=self.u.model_identifier,
                        instanceName="soak")
        fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        return fmu

    def run(self) -> None:
        fmu = self._instance()
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            by_type: dict[str, tuple[list[int], list]] = {}
            for name, value in self.params.items():
                refs, values = by_type.setdefault(self.u.types[name], ([], []))
                refs.append(self.u.vr[name])
                values.append(value)
            for kind, (refs, values) in by_type.items():
                {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[kind](refs, values)
            fmu.exitInitializationMode()
            for k in range(STEPS):
                fmu.doStep(k * STEP, STEP)
            fmu.terminate()
        except FMICallException:
            self.errors += 1
        if self.way == "reused":
            self.kept = fmu
        else:
            fmu.freeInstance()


class ClosedLoop:
    """Runs of case II's closed loop through ``master.run``, its instances reused by one FmuCache or not."""

    def __init__(self, fmus: dict[str, Path], way: str):
        self.setup = setup_for(case_ii(), fmus)
        self.cache = FmuCache(reuse_instances=way == "reused")
        self.errors = 0

    def run(self) -> None:
        if master.run(self.setup, self.cache).error:
            self.errors += 1


def measure(run: Callable[[], None], runs: int, warm: int, trace: int) -> dict:
    for _ in range(warm):
        run()
    gc.collect()
    warm_kb = rss_kb()
    if trace:
        tracemalloc.start(25)
        before = tracemalloc.take_snapshot()
    for _ in range(runs):
        run()
    gc.collect()
    end_kb = rss_kb()
    if trace:
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        diffs = after.compare_to(before, "traceback")
        total = sum(d.size_diff for d in diffs)
        print(f"  tracemalloc: {total / 1024:+.1f} kB held more after {runs} runs ({total / runs:+.0f} B per run); "
              f"the largest:")
        for d in diffs[:trace]:
            frames = [f"{Path(f.filename).name}:{f.lineno}" for f in d.traceback][-6:]
            print(f"    {d.size_diff / runs:+8.1f} B/run {d.count_diff / runs:+6.2f} blocks/run  {' < '.join(frames)}")
    return {"warm_kb": warm_kb, "end_kb": end_kb}


def child(load: str, way: str, paths: dict[str, str], runs: int, warm: int, trace: int) -> None:
    logging.disable(logging.WARNING)
    fmus = {k: Path(v) for k, v in paths.items()}
    if load == "both":
        runner = ClosedLoop(fmus, way)
    else:
        params = {}
        if load in ("plant", "controller"):
            setup = setup_for(case_ii(), fmus)
            params = dict(setup.plant_params if load == "plant" else setup.controller_params)
        runner = SingleFmu(fmus[load], params, way)
    figures = measure(runner.run, runs, warm, trace)
    print(json.dumps({**figures, "errors": runner.errors}))


# ---- baselines: FMUs that are not ours ---------------------------------------------------------------------------

_TRIVIAL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TrivialC" guid="{{8c4e810f-3df3-4a00-8276-176fa3c9f000}}"
    generationTool="benchmarks/soak.py" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="TrivialC" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""

_TRIVIAL_FUNCTIONS = {  # the FMI 2.0 co-simulation functions of a trivial C FMU: y = t, nothing else
    "fmi2Instantiate": "fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String r, "
                       "const fmi2CallbackFunctions *f, fmi2Boolean v, fmi2Boolean l) "
                       "{ return calloc(1, sizeof(double)); }",
    "fmi2FreeInstance": "void fmi2FreeInstance(fmi2Component c) { free(c); }",
    "fmi2GetReal": "fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) "
                   "{ for (size_t i = 0; i < n; i++) v[i] = *(double *)c; return fmi2OK; }",
    "fmi2DoStep": "fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean d) "
                  "{ *(double *)c = t + h; return fmi2OK; }",
}
_TRIVIAL_OK = ("SetDebugLogging(fmi2Component c, fmi2Boolean o, size_t n, const fmi2String x[])",
               "SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real s, fmi2Boolean d, fmi2Real e)",
               "EnterInitializationMode(fmi2Component c)", "ExitInitializationMode(fmi2Component c)",
               "Terminate(fmi2Component c)", "Reset(fmi2Component c)",
               "GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])",
               "GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])",
               "GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])",
               "SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])",
               "SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])",
               "SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])",
               "SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])")
_TRIVIAL_ERROR = ("GetFMUstate(fmi2Component c, fmi2FMUstate *s)", "SetFMUstate(fmi2Component c, fmi2FMUstate s)",
                  "FreeFMUstate(fmi2Component c, fmi2FMUstate *s)",
                  "SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)",
                  "SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)",
                  "DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)",
                  "GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, "
                  "const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])",
                  "SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, "
                  "const fmi2Integer o[], const fmi2Real v[])",
                  "GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, "
                  "const fmi2Integer o[], fmi2Real v[])",
                  "CancelStep(fmi2Component c)",
                  "GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)",
                  "GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)",
                  "GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)",
                  "GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)",
                  "GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)")


def trivial_c_fmu(folder: Path) -> Path:
    """A C FMU that does nothing but count time, compiled here (needs a C compiler and fmpy's headers)."""
    source = folder / "trivial.c"
    source.write_text("#include <stdlib.h>\n#include \"fmi2Functions.h\"\n"
                      "const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }\n"
                      "const char *fmi2GetVersion(void) { return fmi2Version; }\n"
                      + "\n".join(_TRIVIAL_FUNCTIONS.values()) + "\n"
                      + "".join(f"fmi2Status fmi2{f} {{ return fmi2OK; }}\n" for f in _TRIVIAL_OK)
                      + "".join(f"fmi2Status fmi2{f} {{ return fmi2Error; }}\n" for f in _TRIVIAL_ERROR))
    library = folder / "TrivialC.so"
    subprocess.run([native_loader.compiler() or "cc", "-shared", "-fPIC", "-O2", "-o", str(library), str(source),
                    f"-I{native_loader.fmi2_headers()}"], check=True)
    fmu = folder / "TrivialC.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _TRIVIAL_DESCRIPTION.format())
        zf.write(library, "binaries/linux64/TrivialC.so")
    return fmu


_TRIVIAL_SLAVE = '''from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class TrivialPy(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = current_time + step_size
        return True
'''


def trivial_pythonfmu_fmu(folder: Path) -> Path:
    """A pythonfmu FMU of one output, built by ``pythonfmu build``: pythonfmu's binary, no loader of ours."""
    script = folder / "trivial_py.py"
    script.write_text(_TRIVIAL_SLAVE, encoding="utf-8")
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(folder)], check=True,
                   capture_output=True, cwd=folder)
    return folder / "TrivialPy.fmu"


# ---- the parent: one process per load and way, one table ----------------------------------------------------------

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1200, help="runs measured, after the warm-up")
    parser.add_argument("--warm", type=int, default=200, help="runs before the first RSS reading")
    parser.add_argument("--ways", default=",".join(WAYS))
    parser.add_argument("--loads", default=",".join(LOADS))
    parser.add_argument("--baselines", action="store_true", help="also a trivial C and a trivial pythonfmu FMU")
    parser.add_argument("--trace", type=int, default=0, metavar="N", help="print the N largest tracemalloc diffs")
    parser.add_argument("--child", nargs=3, metavar=("LOAD", "WAY", "PATHS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        load, way, paths = args.child
        child(load, way, json.loads(paths), args.runs, args.warm, args.trace)
        return
    with tempfile.TemporaryDirectory(prefix="nmtf-soak-") as tmp:
        paths = {k: str(v) for k, v in cached_fmus().items()}
        loads = [x for x in args.loads.split(",") if x]
        if args.baselines:
            paths["trivial-c"] = str(trivial_c_fmu(Path(tmp)))
            paths["trivial-pythonfmu"] = str(trivial_pythonfmu_fmu(Path(tmp)))
            loads += list(BASELINES)
        print(f"{args.warm} runs of warm-up, then {args.runs} runs measured; {STEPS} steps of {STEP * 1e3:g} ms a run")
        print(f"{'load':<18} {'way':<7} {'RSS warm MB':>11} {'RSS end MB':>10} {'growth kB':>9} {'B/run':>7} "
              f"{'errors':>6}")
        for load in loads:
            for way in [w for w in args.ways.split(",") if w]:
                cmd = [sys.executable, __file__, "--child", load, way, json.dumps(paths), "--runs", str(args.runs),
                       "--warm", str(args.warm), "--trace", str(args.trace)]
                done = subprocess.run(cmd, capture_output=True, text=True, check=False,
                                      env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
                lines = done.stdout.strip().splitlines()
                if done.returncode != 0 or not lines:
                    print(f"{load:<18} {way:<7} failed (exit {done.returncode}): {done.stderr.strip()[-400:]}")
                    continue
                r = json.loads(lines[-1])
                growth = r["end_kb"] - r["warm_kb"]
                print(f"{load:<18} {way:<7} {r['warm_kb'] / 1024:11.1f} {r['end_kb'] / 1024:10.1f} {growth:9d} "
                      f"{growth * 1024 / args.runs:7.0f} {r['errors']:6d}", flush=True)
                for line in lines[:-1]:
                    print(line)


if __name__ == "__main__":
    main()
