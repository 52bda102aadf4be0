"""FMI Cross-Check artifacts for our FMUs: ``<Model>_in.csv``, ``<Model>_ref.csv`` and ``<Model>_ref.opt``.

``nmtf build-fmus --cross-check DIR`` writes, per FMU, the folder ``DIR/<Model>/`` with a copy of
``<Model>.fmu`` and the three files, following the FMI Cross-Check rules (XC 4.1, appendix B): comma
separated, the first line the variable names in double quotes, time first and increasing, no units line,
numbers as C floating point literals, Booleans as 0/1, at most 10 reference variables, files under 1 MB;
``_ref.opt`` has ``StartTime``, ``StopTime``, ``StepSize`` and ``RelTol``. The FMUs run with their default
parameters (the cross-check sets none).

- PumaPlant: the input ``u`` is the holding torque g(q0) of the default start pose plus a sine per joint
  (sampled at every communication point; continuous, so linear interpolation between rows is exact at the
  points); the reference is ``q`` and ``qd``.
- NmtfController: the inputs ``q``, ``qd`` are the paper's case II closed loop at the default settings
  (``orchestrator.cosim.inprocess.run_inprocess``, sampled at every point); the reference is ``u``, ``mode`` and
  ``samples``. At row t_k the outputs are those after ``doStep(t_{k-1}, h)``: the torque of the sample at
  t_{k-1} (at t = 0: the holding torque g(q(0)), before the first sample).

The reference is computed here through fmpy's ``FMU2Slave`` on the communication grid
``t_n = StartTime + n StepSize`` with the inputs at t_n set before ``doStep(t_n, t_{n+1} - t_n)`` and the
inputs at StartTime set in initialization mode, which is how a cross-check importer such as
``fmpy.simulate_fmu`` runs it.
"""

from __future__ import annotations

import importlib.metadata
import math
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from nmtf_controller import nmtf
from puma_plant import dynamics
from puma_plant.params import load_puma600

from ..cosim.inprocess import run_inprocess
from .native_loader import PLATFORM

START_TIME, STOP_TIME, STEP_SIZE, REL_TOL = 0.0, 0.5, 1e-3, 1e-6
MODELS = {"plant": "PumaPlant", "controller": "NmtfController"}
_AMPLITUDE = (40.0, 60.0, 25.0)  # N m
_FREQUENCY = (2.0, 3.0, 5.0)  # Hz

Signals = tuple[list[str], list[list[float]]]  # (names without time, rows of values without time)


def grid(start: float = START_TIME, stop: float = STOP_TIME, step: float = STEP_SIZE) -> list[float]:
    """The communication points t_n = start + n step, n = 0 .. N."""
    n = round((stop - start) / step)
    return [start + k * step for k in range(n + 1)]


def plant_inputs(times: Sequence[float]) -> Signals:
    """u[j](t) = g_j(q0) + A_j sin(2 pi f_j t) at ``times``, and no external torque (every input is listed)."""
    arm = dynamics.ArmModel.from_params(load_puma600())
    hold = dynamics.gravity(arm, load_puma600().start)
    rows = [[*(hold[j] + _AMPLITUDE[j] * math.sin(2.0 * math.pi * _FREQUENCY[j] * t) for j in range(3)), 0.0, 0.0,
             0.0] for t in times]
    return ["u[1]", "u[2]", "u[3]", "tau_ext[1]", "tau_ext[2]", "tau_ext[3]"], rows


def controller_inputs(times: Sequence[float]) -> Signals:
    """The case II closed loop's q, qd at ``times`` (in-process loop at the controller's default settings)."""
    p = load_puma600()
    q0 = load_puma600().start
    qf = load_puma600().target
    cfg = nmtf.default_config(p, qf, STEP_SIZE)
    rec = run_inprocess(p, p, cfg, q0, (0.0, 0.0, 0.0), times[-1] - times[0], max_step=1e-3)
    if rec.t.size != len(times):
        raise RuntimeError(f"the in-process loop gave {rec.t.size} samples, expected {len(times)}")
    rows = [[*map(float, rec.q[k]), *map(float, rec.qd[k])] for k in range(len(times))]
    return ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"], rows


INPUTS: dict[str, Callable[[Sequence[float]], Signals]] = {"plant": plant_inputs, "controller": controller_inputs}
OUTPUTS = {
    "plant": ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"],
    "controller": ["u[1]", "u[2]", "u[3]", "mode[1]", "mode[2]", "mode[3]", "samples"],
}


def reference(fmu: Path, times: Sequence[float], inputs: Signals, outputs: Sequence[str], workdir: Path
              ) -> list[list[float]]:
    """The FMU's outputs at ``times`` with ``inputs`` applied as a cross-check importer applies them."""
    unzipdir = extract(str(fmu), unzipdir=str(workdir / f"{fmu.stem}_ref"))
    md = read_model_description(unzipdir)
    var = {v.name: v for v in md.modelVariables}
    in_refs = [var[n].valueReference for n in inputs[0]]
    getters: list[tuple[str, list[int]]] = []
    for kind in ("Real", "Integer", "Boolean"):
        refs = [var[n].valueReference for n in outputs if var[n].type == kind]
        if refs:
            getters.append((kind, refs))
    order = {n: i for i, n in enumerate(
        [n for kind in ("Real", "Integer", "Boolean") for n in outputs if var[n].type == kind])}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=f"{fmu.stem}_ref")
    slave.instantiate()
    try:
        slave.setupExperiment(tolerance=REL_TOL, startTime=times[0])
        slave.enterInitializationMode()
        slave.setReal(in_refs, inputs[1][0])
        slave.exitInitializationMode()

        def sample() -> list[float]:
            values: list[float] = []
            for kind, refs in getters:
                got = {"Real": slave.getReal, "Integer": slave.getInteger, "Boolean": slave.getBoolean}[kind](refs)
                values.extend(float(v) for v in got)
            return [values[order[n]] for n in outputs]

        rows = [sample()]
        for n in range(len(times) - 1):
            slave.setReal(in_refs, inputs[1][n])
            slave.doStep(times[n], times[n + 1] - times[n])
            rows.append(sample())
        slave.terminate()
    finally:
        slave.freeInstance()
    return rows


def csv_text(times: Sequence[float], names: Sequence[str], rows: Sequence[Sequence[float]],
             integer: Sequence[bool] | None = None) -> str:
    """A cross-check CSV: quoted names, time first, C literals (integers without a decimal point)."""
    integer = integer or [False] * len(names)
    lines = [",".join(f'"{n}"' for n in ("time", *names))]
    for t, row in zip(times, rows, strict=True):
        cells = [repr(float(t))]
        for v, is_int in zip(row, integer, strict=True):
            if not math.isfinite(v):
                raise ValueError(f"a cross-check CSV cannot hold {v!r} (at t = {t!r} s)")
            cells.append(str(int(v)) if is_int else repr(float(v)))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def opt_text(start: float = START_TIME, stop: float = STOP_TIME, step: float = STEP_SIZE,
             rel_tol: float = REL_TOL) -> str:
    return f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {rel_tol!r}\n"


def model_dir(out_dir: Path, model: str) -> Path:
    """Where the FMI Cross-Check rules put an exported FMU's files in a vendor repository ``out_dir``:
    ``fmus/2.0/cs/linux64/<tool>/<version>/<Model>/``, the tool this project and its version."""
    return (Path(out_dir) / "fmus" / "2.0" / "cs" / PLATFORM / "puma-nmtf" / importlib.metadata.version("puma-nmtf")
            / model)


def write_cross_check(fmus: Mapping[str, Path], out_dir: Path) -> list[Path]:
    """Write ``<Model>.fmu``, ``_in.csv``, ``_ref.csv`` and ``_ref.opt`` for every FMU in ``fmus`` (keys ``plant``,
    ``controller``) into its :func:`model_dir` of the vendor repository ``out_dir``; return the files written."""
    times = grid()
    written: list[Path] = []
    with tempfile.TemporaryDirectory(prefix="nmtf_xc_") as tmp:
        for key, fmu in fmus.items():
            model = MODELS[key]
            folder = model_dir(out_dir, model)
            folder.mkdir(parents=True, exist_ok=True)
            inputs = INPUTS[key](times)
            outputs = OUTPUTS[key]
            md = read_model_description(str(fmu))
            kinds = {v.name: v.type for v in md.modelVariables}
            rows = reference(Path(fmu), times, inputs, outputs, Path(tmp))
            files = {
                f"{model}.fmu": None,
                f"{model}_in.csv": csv_text(times, inputs[0], inputs[1]),
                f"{model}_ref.csv": csv_text(times, outputs, rows, [kinds[n] != "Real" for n in outputs]),
                f"{model}_ref.opt": opt_text(),
            }
            for name, text in files.items():
                path = folder / name
                if text is None:
                    shutil.copy2(fmu, path)
                else:
                    path.write_text(text, encoding="utf-8")
                written.append(path)
    return written
