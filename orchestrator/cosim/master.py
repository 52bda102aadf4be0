"""The co-simulation master: PumaPlant and NmtfController FMUs on fmpy, closed at the sampling interval.

Ordering at every sample t_k = k h (h = the controller's sample period):

- ``gauss-seidel`` (default, the paper's sampled-data loop): read the plant's q, q' at t_k, give them to the
  controller, step the controller over [t_k, t_k + h] (it samples at t_k), read its u and hold it on the plant
  over the same interval (in ``plant_steps`` equal communication steps). No delay is added.
- ``jacobi``: both FMUs step in parallel over [t_k, t_k + h]; the plant holds the u the controller output at
  the end of the previous step, so the loop has one sample of delay (what a parallel master such as
  libcosim's fixed-step algorithm does).

Nothing here prints; the FMUs' log messages go to the ``orchestrator.fmu`` logger.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import multiprocessing.util
import os
import shutil
import tempfile
from collections.abc import Mapping
from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

from ..export.native_loader import PLATFORM, REAL_SUFFIX
from ..metrics import REST_ANGLE, REST_SPEED

LOG = logging.getLogger("orchestrator.fmu")
_LEVELS = {0: logging.INFO, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR, 4: logging.CRITICAL}
STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}

PLANT_OUT = [f"q[{j}]" for j in (1, 2, 3)] + [f"qd[{j}]" for j in (1, 2, 3)]
CTRL_OUT_REAL = [f"u[{j}]" for j in (1, 2, 3)] + [f"lambda_j[{j}]" for j in (1, 2, 3)] + ["T_sync"]
CTRL_OUT_INT = [f"mode[{j}]" for j in (1, 2, 3)]
COLUMNS = [*PLANT_OUT, "u[1]", "u[2]", "u[3]", *CTRL_OUT_INT, *CTRL_OUT_REAL[3:]]  # recorded after "time"
# with record_all, also every other output of both FMUs (plant's at t_k, the controller's held over the sample)
PLANT_MORE = ([f"qdd[{j}]" for j in (1, 2, 3)] + [f"u_applied[{j}]" for j in (1, 2, 3)]
              + ["energy.kinetic", "energy.potential"])
CTRL_MORE_BOOL = [f"sync_ok[{j}]" for j in (1, 2, 3)]
CTRL_MORE_INT = ["samples"]
MORE_COLUMNS = [*PLANT_MORE, *CTRL_MORE_BOOL, *CTRL_MORE_INT]
CTRL_FINAL_REAL = ["plan_T", "plan_J", "payload_estimate"]  # read once, at the end of a run (NMTF+)
CTRL_FINAL_INT = ["replans", "replans_missed"]


class CoSimError(RuntimeError):
    """An FMU refused a call: names the FMU, the simulation time and the FMU's own logged reason."""


@dataclass(frozen=True)
class _Unpacked:
    """An FMU file unpacked once per process, with what the master needs from its model description."""

    unzipdir: str
    guid: str
    model_identifier: str
    vr: dict[str, int]
    types: dict[str, str]
    keeps_library: bool  # our native loader is in binaries/: its library may stay loaded until the process exits


_UNPACKED: dict[tuple, _Unpacked] = {}  # the FMU file's path and stat identity -> its unpacked copy
_CACHE_DIR: list[Path] = []  # this process's folder for unpacked FMUs, made on first use


def unpacked(path: Path) -> _Unpacked:
    """The FMU at ``path`` unpacked, and its model description read (and validated by fmpy), once per process.

    Keyed by the file's path, size, modification time (ns) and inode, so a rebuilt or replaced FMU is
    unpacked again. The copies live in a private temporary folder removed when the process that made it
    exits. Runs and sweep points after the first thus skip unzipping and parsing (about 10 ms a run for
    the two FMUs here)."""
    path = Path(path).resolve()
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    hit = _UNPACKED.get(key)
    if hit is not None and os.path.isdir(hit.unzipdir):
        return hit
    if not _CACHE_DIR or not _CACHE_DIR[0].is_dir():
        folder = Path(tempfile.mkdtemp(prefix="nmtf-fmus-"))
        atexit.register(_remove_cache, folder, os.getpid())
        # a multiprocessing worker leaves through os._exit, which skips atexit but runs these finalizers
        multiprocessing.util.Finalize(None, _remove_cache, args=(folder, os.getpid()), exitpriority=0)
        _CACHE_DIR[:] = [folder]
    unzipdir = extract(str(path), unzipdir=tempfile.mkdtemp(dir=_CACHE_DIR[0]))
    md = read_model_description(unzipdir)
    hit = _UNPACKED[key] = _Unpacked(
        unzipdir=unzipdir, guid=md.guid, model_identifier=md.coSimulation.modelIdentifier,
        vr={v.name: v.valueReference for v in md.modelVariables}, types={v.name: v.type for v in md.modelVariables},
        keeps_library=Path(unzipdir, "binaries", PLATFORM, md.coSimulation.modelIdentifier + REAL_SUFFIX).is_file())
    return hit


_IDLE: dict[tuple[str, str], list[FMU2Slave]] = {}  # (unzipdir, instance name) -> loaded, not instantiated


def _library(u: _Unpacked, label: str) -> FMU2Slave:
    """fmpy's FMU2Slave for ``u``, its library loaded: one left by an earlier run of this process, or new.

    Loading costs about 1 ms per FMU here (fmpy inspects every function it binds). Libraries are kept only
    where the FMU has our native loader, whose exit handler makes a pythonfmu library still loaded at
    process exit safe (see :mod:`.native_loader`); pythonfmu's own binary is unloaded after every run."""
    idle = _IDLE.get((u.unzipdir, label))
    if idle:
        return idle.pop()
    return FMU2Slave(guid=u.guid, unzipDirectory=u.unzipdir, modelIdentifier=u.model_identifier, instanceName=label)


def preload(fmus: Mapping[str, Path]) -> None:
    """Unpack each FMU and instantiate it once, so that this process has its code imported and its library
    loaded; a process forked afterwards (a sweep's workers) inherits both. ``fmus``: label -> .fmu path."""
    for label, path in fmus.items():
        f = _Fmu(label, Path(path))
        f.open()
        f.close()


def _remove_cache(folder: Path, owner: int) -> None:
    """Remove the unpacked copies, in the process that made them only (a forked child inherits the hooks)."""
    if os.getpid() == owner:
        shutil.rmtree(folder, ignore_errors=True)


@dataclass
class _Fmu:
    """One FMU instance with its value references and its log."""

    label: str
    path: Path
    messages: list[tuple[int, str]] = field(default_factory=list)

    def open(self) -> None:
        u = self.unpacked = unpacked(self.path)
        self._callbacks = fmi2CallbackFunctions()  # must outlive the instance
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(byref(self._callbacks))
        self.fmu = _library(u, self.label)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)

    def raw(self, name: str):
        """``name`` from the FMU's library without fmpy's argument types: the hot loop passes ctypes objects
        of the right types itself, which skips a conversion of every argument on every call."""
        function = self.fmu.dll._FuncPtr((name, self.fmu.dll))
        function.restype = c_int
        return function

    def _log(self, _env, _name, status: int, _category, message: bytes) -> None:
        text = message.decode("utf-8", "replace")
        self.messages.append((status, text))
        LOG.log(_LEVELS.get(status, logging.ERROR), "%s: %s", self.label, text)

    def refs(self, names: list[str]) -> list[int]:
        vr = self.unpacked.vr
        missing = [n for n in names if n not in vr]
        if missing:
            raise CoSimError(f"{self.label} ({self.path.name}) has no variable {', '.join(missing)}")
        return [vr[n] for n in names]

    def set_values(self, values: Mapping[str, float | int | bool]) -> None:
        """Set parameters by name, batched per type."""
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            kind = self.unpacked.types.get(name)
            if kind is None:
                raise CoSimError(f"{self.label} ({self.path.name}) has no variable {name}")
            refs, vals = by_type.setdefault(kind, ([], []))
            refs.append(self.unpacked.vr[name])
            vals.append(value)
        for kind, (refs, vals) in by_type.items():
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}[kind]
            setter(refs, vals)

    def reason(self) -> str:
        errors = [m for s, m in self.messages if s >= 2]
        return errors[-1] if errors else "no message logged"

    def close(self) -> None:
        with contextlib.suppress(FMICallException):
            self.fmu.terminate()
        if self.unpacked.keeps_library:
            self.fmu.fmi2FreeInstance(self.fmu.component)
            _IDLE.setdefault((self.unpacked.unzipdir, self.label), []).append(self.fmu)
        else:
            self.fmu.freeInstance()  # and unload the library


@dataclass(frozen=True)
class CoSimSetup:
    plant_fmu: Path
    controller_fmu: Path
    plant_params: Mapping[str, float | int | bool]
    controller_params: Mapping[str, float | int | bool]
    sample_period: float  # s: the loop's communication interval
    end_time: float  # s
    coupling: str = "gauss-seidel"
    plant_steps: int = 1
    rest_hold: float = 0.0  # s; > 0: stop once every joint is at rest at q_target for this long
    q_target: tuple[float, float, float] | None = None  # rad, for the rest test
    record_all: bool = False  # also record MORE_COLUMNS (two more FMI calls and the plant's qdd per sample)


@dataclass
class Recording:
    """Samples at t_k: plant outputs at t_k, controller outputs held over [t_k, t_k+1]."""

    t: np.ndarray
    columns: dict[str, np.ndarray]
    error: str | None = None
    final: dict[str, float] = field(default_factory=dict)  # CTRL_FINAL_* outputs after the last sample

    def column_block(self, base: str) -> np.ndarray:
        return np.column_stack([self.columns[f"{base}[{j}]"] for j in (1, 2, 3)])


class _Port:
    """Raw fmi2 calls on preallocated ctypes buffers: the hot loop's get/set/doStep, batched per FMU.

    fmpy's list API allocates ctypes arrays and logs on every call; here value references and buffers are
    made once, the library's functions are called without argument conversion, and the status is checked
    inline.
    """

    def __init__(self, f: _Fmu, refs: list[int], kind: str = "Real"):
        self.f, self.n, self.kind = f, c_size_t(len(refs)), kind
        self.vr = (c_uint * len(refs))(*refs)
        self.values = ((c_double if kind == "Real" else c_int) * len(refs))()  # fmi2Integer, fmi2Boolean: int
        self.c = c_void_p(f.fmu.component)
        self._get, self._set = f.raw(f"fmi2Get{kind}"), f.raw(f"fmi2Set{kind}")

    def get(self):
        status = self._get(self.c, self.vr, self.n, self.values)
        if status > 1:
            raise FMICallException(f"fmi2Get{self.kind}", status)
        return self.values

    def set(self, values) -> None:
        status = self._set(self.c, self.vr, self.n, values)
        if status > 1:
            raise FMICallException(f"fmi2Set{self.kind}", status)


def _stepper(f: _Fmu):
    do_step, c = f.fmu._functions["fmi2DoStep"], f.fmu.component

    def step(t: float, h: float) -> None:
        status = do_step(c, t, h, 1)
        if status > 1:
            raise FMICallException("fmi2DoStep", status)

    return step


def run(setup: CoSimSetup) -> Recording:
    """Run the closed loop; an FMU that refuses a call ends the run with the data recorded so far."""
    if setup.coupling not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"coupling must be gauss-seidel or jacobi, got {setup.coupling!r}")
    h = setup.sample_period
    n = math.floor(setup.end_time / h + 1e-9) + 1
    plant, ctrl = _Fmu("plant", Path(setup.plant_fmu)), _Fmu("controller", Path(setup.controller_fmu))
    reals, ints = bytearray(), bytearray()  # per sample: the Real columns (C doubles), then mode (C ints)
    extra = bytearray()  # record_all: per sample the plant's PLANT_MORE (doubles), then the controller's ints
    error = None
    opened: list[_Fmu] = []
    current, t = plant, 0.0  # the FMU being called and the time, for the error message
    try:
        for f in (plant, ctrl):
            current = f
            f.open()
            opened.append(f)
        y, u_in = _Port(plant, plant.refs(PLANT_OUT)), _Port(plant, plant.refs(["u[1]", "u[2]", "u[3]"]))
        c_in, c_out = _Port(ctrl, ctrl.refs(PLANT_OUT)), _Port(ctrl, ctrl.refs(CTRL_OUT_REAL))
        c_mode = _Port(ctrl, ctrl.refs(CTRL_OUT_INT), "Integer")
        more = _more_ports(plant, ctrl) if setup.record_all else None
        plant_step, ctrl_step = _stepper(plant), _stepper(ctrl)
        # initialise the plant first, then the controller with the plant's initial outputs as its inputs
        current = plant
        _initialise(plant, setup.plant_params)
        current = ctrl
        _initialise(ctrl, {**dict(zip(PLANT_OUT, y.get(), strict=True)), **setup.controller_params})
        u_view = (c_double * 3).from_buffer(c_out.values)  # u[1..3]: the first three controller outputs
        tail = (c_double * 4).from_buffer(c_out.values, 3 * 8)  # lambda_j[1..3], T_sync
        held = (c_double * 3)(*c_out.get()[:3])  # jacobi: what the plant holds over the first sample
        gauss_seidel, sub, m = setup.coupling == "gauss-seidel", h / setup.plant_steps, setup.plant_steps
        at_rest = _rest_test(setup.q_target) if setup.rest_hold > 0 and setup.q_target is not None else None
        rest_since = None
        for k in range(n):
            t = k * h
            current = plant
            measured = y.get()
            if more is not None:
                plant_more = more[0].get()
            current = ctrl
            c_in.set(measured)
            ctrl_step(t, h)
            c_out.get()
            mode = c_mode.get()
            applied = u_view if gauss_seidel else held
            if more is not None:
                sync_ok, samples = more[1].get(), more[2].get()
                extra += plant_more  # all of a sample's parts are read before any is recorded
                extra += sync_ok
                extra += samples
            reals += measured
            reals += applied
            reals += tail
            ints += mode
            current = plant
            u_in.set(applied)
            for i in range(m):
                plant_step(t + i * sub, sub)
            if not gauss_seidel:
                held[:] = u_view
            if at_rest is not None:
                rest_since = (t if rest_since is None else rest_since) if at_rest(*measured) else None
                if rest_since is not None and t - rest_since >= setup.rest_hold:
                    break
        final = _final_outputs(ctrl)
    except FMICallException as exc:
        status = STATUS.get(getattr(exc, "status", 3), "Error")
        error = (f"{current.label} FMU ({current.path.name}) refused {exc.function} at t = {t:.6g} s "
                 f"(status {status}): {current.reason()}")
        final = {}
    finally:
        for f in opened:
            f.close()
    rec = _recording(h, reals, ints, extra if setup.record_all else None, error)
    rec.final.update(final)
    return rec


def _final_outputs(ctrl: _Fmu) -> dict[str, float]:
    """The controller's run summary outputs (plan_T, replans, ...), once after the loop; {} for a controller
    FMU that has none (built before NMTF+)."""
    if not all(name in ctrl.unpacked.vr for name in (*CTRL_FINAL_REAL, *CTRL_FINAL_INT)):
        return {}
    reals = dict(zip(CTRL_FINAL_REAL, ctrl.fmu.getReal(ctrl.refs(CTRL_FINAL_REAL)), strict=True))
    ints = dict(zip(CTRL_FINAL_INT, ctrl.fmu.getInteger(ctrl.refs(CTRL_FINAL_INT)), strict=True))
    return {**reals, **{k: float(v) for k, v in ints.items()}}


def _more_ports(plant: _Fmu, ctrl: _Fmu) -> tuple[_Port, _Port, _Port]:
    return (_Port(plant, plant.refs(PLANT_MORE)), _Port(ctrl, ctrl.refs(CTRL_MORE_BOOL), "Boolean"),
            _Port(ctrl, ctrl.refs(CTRL_MORE_INT), "Integer"))


_N_REAL = len(PLANT_OUT) + 3 + len(CTRL_OUT_REAL) - 3  # Real columns per recorded sample
_EXTRA = np.dtype([("plant", np.float64, len(PLANT_MORE)), ("bool", np.intc, len(CTRL_MORE_BOOL)),
                   ("int", np.intc, len(CTRL_MORE_INT))])  # one sample of record_all's bytes


def _recording(h: float, reals: bytearray, ints: bytearray, extra: bytearray | None, error: str | None) -> Recording:
    """The recorded bytes as named columns (every sample's parts are appended together)."""
    real = np.frombuffer(bytes(reals), dtype=np.float64).reshape(-1, _N_REAL)
    mode = np.frombuffer(bytes(ints), dtype=np.intc).reshape(-1, len(CTRL_OUT_INT)).astype(np.float64)
    rows = len(real)
    blocks, names = [real[:, :9], mode, real[:, 9:]], list(COLUMNS)  # the order of COLUMNS
    if extra is not None:
        more = np.frombuffer(bytes(extra), dtype=_EXTRA)
        blocks += [more["plant"], more["bool"].astype(np.float64), more["int"].astype(np.float64)]
        names += MORE_COLUMNS
    data = np.column_stack(blocks)
    return Recording(t=np.arange(rows) * h, columns={name: data[:, i].copy() for i, name in enumerate(names)},
                     error=error)


def _initialise(f: _Fmu, params: Mapping[str, float | int | bool]) -> None:
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    if params:
        f.set_values(params)
    f.fmu.exitInitializationMode()


def _rest_test(q_target: tuple[float, float, float]):
    """A test of (q1, q2, q3, qd1, qd2, qd3): every |q - q_target| <= REST_ANGLE and |qd| <= REST_SPEED."""
    t1, t2, t3 = q_target

    def at_rest(q1: float, q2: float, q3: float, w1: float, w2: float, w3: float) -> bool:
        return (abs(q1 - t1) <= REST_ANGLE and abs(q2 - t2) <= REST_ANGLE and abs(q3 - t3) <= REST_ANGLE
                and abs(w1) <= REST_SPEED and abs(w2) <= REST_SPEED and abs(w3) <= REST_SPEED)

    return at_rest
