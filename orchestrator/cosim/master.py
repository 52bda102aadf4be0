"""The co-simulation master: PumaPlant and NmtfController FMUs on fmpy, closed at the sampling interval.

Ordering at every sample t_k = k h (h = the controller's sample period):

- ``gauss-seidel`` (default, the paper's sampled-data loop): read the plant's q, q' at t_k, give them to the
  controller, step the controller over [t_k, t_k + h] (it samples at t_k), read its u and hold it on the plant
  over the same interval (in ``plant_steps`` equal communication steps). No delay is added.
- ``jacobi``: both FMUs step in parallel over [t_k, t_k + h]; the plant holds the u the controller output at
  the end of the previous step, so the loop has one sample of delay (what a parallel master such as
  libcosim's fixed-step algorithm does).

The master can play two things of the real world: an external torque pulse (``disturbance``), fed into the plant's
``tau_ext`` over the communication steps that start inside its window, and a host that leaves the controller's
inputs at their start values until the first step (``initial_inputs = "start-values"``; the default,
``"propagate"``, sets them to the plant's initial outputs before ``exitInitializationMode``).

Nothing here prints; the FMUs' log messages go to the ``orchestrator.fmu`` logger.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Mapping
from ctypes import c_double, c_int
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException
from nmtf_controller.choices import COUPLINGS
from puma_plant import time_grid
from puma_plant.actuator import NO_PULSE, NO_TORQUE, TorquePulse

from ..metrics import rest_test
from . import INITIAL_INPUTS
from .fmu_cache import FmuCache, default_cache
from .instance import STATUS, FmuInstance, Port, initialise, stepper
from .recorder import CHECK_EVERY, Recorder

PLANT_OUT = [f"q[{j}]" for j in (1, 2, 3)] + [f"qd[{j}]" for j in (1, 2, 3)]
U = [f"u[{j}]" for j in (1, 2, 3)]
TAU_EXT = [f"tau_ext[{j}]" for j in (1, 2, 3)]
SYNC_OUT = [f"lambda_j[{j}]" for j in (1, 2, 3)] + ["T_sync"]
CTRL_OUT_REAL = [*U, *SYNC_OUT]  # one getReal per sample
CTRL_OUT_INT = [f"mode[{j}]" for j in (1, 2, 3)]
COLUMNS = [*PLANT_OUT, *U, *CTRL_OUT_INT, *SYNC_OUT]  # recorded after "time"
# with record_all, also every other output of both FMUs (plant's at t_k, the controller's held over the sample)
PLANT_MORE = ([f"qdd[{j}]" for j in (1, 2, 3)] + [f"u_applied[{j}]" for j in (1, 2, 3)]
              + ["energy.kinetic", "energy.potential"])
CTRL_MORE_BOOL = [f"sync_ok[{j}]" for j in (1, 2, 3)]
CTRL_MORE_INT = ["samples"]
MORE_COLUMNS = [*PLANT_MORE, *CTRL_MORE_BOOL, *CTRL_MORE_INT]
CTRL_FINAL_REAL = ["plan_T", "plan_J", "payload_estimate", "replan_wall_max"]  # read once, at the end of a run (NMTF+)
CTRL_FINAL_INT = ["replans", "replans_missed", "replans_surprised", "bridged_samples", "replans_late"]


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during a run, in the master or inside an FMU's call (which the FMU logged and refused):
    raised once both FMUs are freed, still a KeyboardInterrupt; ``t`` is the sample the run had reached."""

    def __init__(self, t: float):
        super().__init__(f"interrupted at t = {t:.6g} s")
        self.t = t


def preload(fmus: Mapping[str, Path], cache: FmuCache) -> None:
    """Unpack each FMU and instantiate it once into ``cache``, so that this process has its code imported and its
    library loaded; a process forked afterwards (a sweep's workers) inherits both. ``fmus``: label -> .fmu path.

    Parameters
    ----------
    fmus : Mapping of str to Path
        Label -> .fmu file.
    cache : FmuCache
        Where they are unpacked and kept loaded.
    """
    for label, path in fmus.items():
        f = FmuInstance(label, Path(path), cache)
        f.open()
        f.close()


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
    rest_counts: tuple[float, float, float] | None = None  # rad: the encoder counts of a plant that differences its
    # velocities, by which the rest test judges speed (``metrics.rest_test``); None: by the velocities
    record_all: bool = False  # also record MORE_COLUMNS (two more FMI calls and the plant's qdd per sample)
    disturbance: TorquePulse = NO_PULSE  # fed into the plant's tau_ext
    initial_inputs: str = "propagate"  # or "start-values": the controller's inputs are not set before its first step

    def __post_init__(self) -> None:
        """Refuse a loop that disagrees with the controller it runs: its communication interval is the controller's
        ``sample_period`` and its coupling the one the controller's ``input_delay`` was designed for (where the
        parameters set them; else the controller's start values hold, 1 ms and Gauss-Seidel)."""
        period = self.controller_params.get("sample_period")
        if period is not None and not math.isclose(float(period), self.sample_period, rel_tol=1e-12):
            raise ValueError(f"sample_period = {self.sample_period!r} s, but the controller's parameters say "
                             f"sample_period = {period!r} s: the loop must step at the controller's sample period")
        delay = self.controller_params.get("input_delay")
        if delay is not None and (self.coupling not in COUPLINGS or COUPLINGS.index(self.coupling) != int(delay)):
            raise ValueError(f"coupling = {self.coupling!r}, but the controller's parameters say input_delay = "
                             f"{delay!r} ({' or '.join(f'{i} for {c}' for i, c in enumerate(COUPLINGS))}): "
                             "its PI stage was designed for the other coupling")


@dataclass
class Recording:
    """Samples at t_k: plant outputs at t_k, controller outputs held over [t_k, t_k+1]."""

    t: np.ndarray
    columns: dict[str, np.ndarray]
    error: str | None = None
    final: dict[str, float] = field(default_factory=dict)  # CTRL_FINAL_* outputs after the last sample
    setup_time: float = math.nan  # s of wall time before the first sample: unpacking, loading, initialising

    def column_block(self, base: str) -> np.ndarray:
        """The columns ``base[1]``, ``base[2]``, ``base[3]`` side by side.

        Parameters
        ----------
        base : str
            A vector variable's name, e.g. "q", "qd" or "u".

        Returns
        -------
        np.ndarray
            Shape (samples, 3), in the variable's unit (q: rad, qd: rad/s, u: N m).
        """
        return np.column_stack([self.columns[f"{base}[{j}]"] for j in (1, 2, 3)])


def run(setup: CoSimSetup, cache: FmuCache | None = None) -> Recording:
    """Run the closed loop of two FMUs.

    Parameters
    ----------
    setup : CoSimSetup
        The FMU files, their parameters, the sample period (s), the end time (s) and the coupling.
    cache : FmuCache, optional
        Where the FMUs are unpacked and their libraries kept between runs; give one to reuse it across runs
        (default: the process's ``default_cache()``).

    Returns
    -------
    Recording
        Columns (``COLUMNS``, and ``MORE_COLUMNS`` with ``record_all``) per sample t_k = k h. An FMU that refuses
        a call ends the run with the data recorded so far and ``error`` naming the FMU, the call, the time and
        the FMU's logged reason.

    Raises
    ------
    ValueError
        An unknown coupling or initial_inputs.
    CoSimError
        An FMU without a variable the loop reads or writes, or that the parameters name.
    Interrupted
        Ctrl-C during the run, once both FMUs are freed.
    """
    if setup.coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {', '.join(COUPLINGS)}, got {setup.coupling!r}")
    if setup.initial_inputs not in INITIAL_INPUTS:
        raise ValueError(f"initial_inputs must be one of {', '.join(INITIAL_INPUTS)}, got {setup.initial_inputs!r}")
    started = time.perf_counter()
    sigint = _SigintWatch()
    cache = cache or default_cache()
    h = setup.sample_period
    n = time_grid.samples(setup.end_time, h)
    peers: dict[str, FmuInstance] = {}
    plant = FmuInstance("plant", Path(setup.plant_fmu), cache, peers)
    ctrl = FmuInstance("controller", Path(setup.controller_fmu), cache, peers)
    recorder = Recorder()  # the recorded blocks, in the order of COLUMNS (and MORE_COLUMNS)
    rec_y, rec_u = recorder.block(PLANT_OUT, c_double), recorder.block(U, c_double)
    rec_mode, rec_tail = recorder.block(CTRL_OUT_INT, c_int), recorder.block(SYNC_OUT, c_double)
    if setup.record_all:
        rec_more = [recorder.block(PLANT_MORE, c_double), recorder.block(CTRL_MORE_BOOL, c_int),
                    recorder.block(CTRL_MORE_INT, c_int)]
    error, setup_time, interrupted = None, math.nan, False
    opened: list[FmuInstance] = []
    current, t = plant, 0.0  # the FMU being called and the time, for the error message
    try:
        for f in (plant, ctrl):
            current = f
            f.open()
            opened.append(f)
        y, u_in = Port(plant, PLANT_OUT), Port(plant, U)
        c_in, c_out = Port(ctrl, PLANT_OUT), Port(ctrl, CTRL_OUT_REAL)
        c_mode = Port(ctrl, CTRL_OUT_INT, "Integer")
        more = _more_ports(plant, ctrl) if setup.record_all else None
        pulse = setup.disturbance
        ext = Port(plant, TAU_EXT) if pulse.joint else None
        ext_now = NO_TORQUE
        plant_step, ctrl_step = stepper(plant), stepper(ctrl)
        # initialise the plant first, then the controller with the plant's initial outputs as its inputs
        current = plant
        initialise(plant, setup.plant_params)
        current = ctrl
        start_inputs = {} if setup.initial_inputs == "start-values" else dict(zip(PLANT_OUT, y.get(), strict=True))
        initialise(ctrl, {**start_inputs, **setup.controller_params})
        u_view, tail = c_out.view(U), c_out.view(SYNC_OUT)
        held = (c_double * 3)(*c_out.get()[:3])  # jacobi: what the plant holds over the first sample
        gauss_seidel, sub, m = setup.coupling == "gauss-seidel", h / setup.plant_steps, setup.plant_steps
        at_rest = (rest_test(setup.q_target, setup.rest_counts, h) if setup.rest_hold > 0 and setup.q_target is not None
                   else None)
        rest_since = None
        setup_time = time.perf_counter() - started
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
                rec_more[0] += plant_more  # all of a sample's parts are read before any is recorded
                rec_more[1] += sync_ok
                rec_more[2] += samples
            rec_y += measured
            rec_u += applied
            rec_mode += mode
            rec_tail += tail
            current = plant
            u_in.set(applied)
            for i in range(m):
                if ext is not None:
                    now = pulse.at(t + i * sub)
                    if now != ext_now:
                        ext.set((c_double * 3)(*now))
                        ext_now = now
                plant_step(t + i * sub, sub)
            if not gauss_seidel:
                held[:] = u_view
            if not k % CHECK_EVERY:
                recorder.maybe_spill()
            if at_rest is not None:
                rest_since = (t if rest_since is None else rest_since) if at_rest(*measured) else None
                if rest_since is not None and t - rest_since >= setup.rest_hold:
                    break
        final = _final_outputs(ctrl)
    except KeyboardInterrupt:
        interrupted = True
    except FMICallException as exc:
        # an interrupt the FMU caught inside its call, or one pythonfmu's wrapper turned into fmi2Fatal (it can land
        # on a callback's first instruction, before any code of the FMU can catch it)
        interrupted = sigint.seen or "KeyboardInterrupt" in current.reason()
        status = STATUS.get(getattr(exc, "status", 3), "Error")
        error = (f"{current.label} FMU ({current.path.name}) refused {exc.function} at t = {t:.6g} s "
                 f"(status {status}): {current.reason()}")
        final = {}
    finally:
        sigint.restore()
        for f in opened:
            f.close()
    if interrupted:
        raise Interrupted(t)
    columns = recorder.columns()
    rows = len(next(iter(columns.values()))) if columns else 0
    return Recording(t=np.arange(rows) * h, columns=columns, error=error, final=final, setup_time=setup_time)


class _SigintWatch:
    """While a run is in the main thread with Python's own SIGINT handler: the same KeyboardInterrupt, and a note
    that it came, so a call that failed because of it (whatever status the FMU's wrapper gave) reads as one."""

    def __init__(self) -> None:
        self.seen, self._previous = False, None
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame) -> None:
        self.seen = True
        signal.default_int_handler(signum, frame)

    def restore(self) -> None:
        """Put back the SIGINT handler it replaced, once."""
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def _final_outputs(ctrl: FmuInstance) -> dict[str, float]:
    """The controller's run summary outputs (plan_T, replans, ...), once after the loop; {} for a controller
    FMU that has none (built before NMTF+)."""
    if not all(name in ctrl.unpacked.vr for name in (*CTRL_FINAL_REAL, *CTRL_FINAL_INT)):
        return {}
    reals = dict(zip(CTRL_FINAL_REAL, ctrl.fmu.getReal(ctrl.refs(CTRL_FINAL_REAL)), strict=True))
    ints = dict(zip(CTRL_FINAL_INT, ctrl.fmu.getInteger(ctrl.refs(CTRL_FINAL_INT)), strict=True))
    return {**reals, **{k: float(v) for k, v in ints.items()}}


def _more_ports(plant: FmuInstance, ctrl: FmuInstance) -> tuple[Port, Port, Port]:
    return (Port(plant, PLANT_MORE), Port(ctrl, CTRL_MORE_BOOL, "Boolean"), Port(ctrl, CTRL_MORE_INT, "Integer"))
