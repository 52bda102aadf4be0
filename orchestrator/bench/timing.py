"""Online cost per sample: the NMTF controller through its FMU (fmpy) and in process, against the baselines.

The NMTF FMU is fed the inputs of the in-process closed loop sample by sample (its outputs equal that loop's
bit for bit, as the integration tests prove), with setReal(q, q') + doStep + getReal(u) + getInteger(mode)
per sample, as a master does; reset and initialisation stay outside the timed region. The first sample
(synchronisation) is reported on its own. ``benchmarks/bench_controller_step.py`` is the fuller version of this
measurement (more episodes, raw ctypes calls, a profile).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from nmtf_controller import nmtf, plus
from puma_plant import dynamics
from puma_plant.params import Puma600, load_puma600

from .. import scenario as scenarios
from ..cosim.inprocess import run_inprocess
from ..export.build import build_fmus
from ..mapping import believed_arm, controller_config, plant_arm
from . import planners, tracking
from .cases import Log, have

IN = [f"q[{j}]" for j in (1, 2, 3)] + [f"qd[{j}]" for j in (1, 2, 3)]
U, MODE = [f"u[{j}]" for j in (1, 2, 3)], [f"mode[{j}]" for j in (1, 2, 3)]


@dataclass(frozen=True)
class Stat:
    median_us: float
    p99_us: float
    count: int

    @classmethod
    def of(cls, seconds: list[float]) -> Stat:
        us = [s * 1e6 for s in seconds]
        if not us:
            return cls(float("nan"), float("nan"), 0)
        p99 = statistics.quantiles(us, n=100)[98] if len(us) >= 2 else us[0]
        return cls(statistics.median(us), p99, len(us))


def _inputs(rec) -> tuple[list[tuple[float, ...]], list[tuple[int, ...]]]:
    x = [(*q, *qd) for q, qd in zip(rec.q.tolist(), rec.qd.tolist(), strict=True)]
    return x, [tuple(m) for m in rec.mode.tolist()]


def nmtf_inprocess(arm: Puma600, cfg: nmtf.ControllerConfig, rec, episodes: int = 5) -> dict[str, Stat]:
    """nmtf.step per sample on the recorded inputs: NMTF-law samples, PI samples, the first sample."""
    model = dynamics.ArmModel.from_params(arm)
    p_final = nmtf.final_params(model, cfg)
    inputs, modes = _inputs(rec)
    first, law, pi = [], [], []
    for _ in range(episodes + 1):
        state = nmtf.initial_state(model, inputs[0][:3])
        times = []
        for x in inputs:
            t0 = time.perf_counter()
            _, state = nmtf.step(model, cfg, p_final, state, x[:3], x[3:])
            times.append(time.perf_counter() - t0)
        if _ == 0:
            continue  # warm-up
        first.append(times[0])
        for k in range(1, len(times)):
            (pi if modes[k] == (1, 1, 1) else law).append(times[k])
    return {"first": Stat.of(first), "nmtf": Stat.of(law), "pi": Stat.of(pi)}


def plus_inprocess(ctx: plus.PlusContext, rec, episodes: int = 5) -> dict[str, Stat]:
    """plus.step per sample on the recorded inputs: samples between re-plans, samples that re-plan, PI samples."""
    inputs, modes = _inputs(rec)
    plain, replan, pi = [], [], []
    for episode in range(episodes + 1):
        state = plus.first_plan(ctx, inputs[0][:3], inputs[0][3:])
        for k, x in enumerate(inputs):
            before = state.replans + state.missed
            t0 = time.perf_counter()
            _, state = plus.step(ctx, state, x[:3], x[3:])
            seconds = time.perf_counter() - t0
            if episode:  # the first episode warms up
                kind = replan if state.replans + state.missed > before else pi if modes[k] == (1, 1, 1) else plain
                kind.append(seconds)
    return {"plan": Stat.of(plain), "replan": Stat.of(replan), "pi": Stat.of(pi)}


def nmtf_fmu(fmu_path: Path | None, rec, episodes: int = 5, params: dict | None = None) -> dict[str, Stat]:
    """The controller FMU through fmpy (built into a temporary folder when ``fmu_path`` is None).

    The FMU runs with its default parameters (case II, lambda 100, 1 ms) plus Integer ``params`` (``law``):
    ``rec`` must be that case's in-process loop; every torque it returns is checked against the loop's.
    """


    inputs, modes = _inputs(rec)
    expected = rec.u.tolist()
    h = float(rec.t[1] - rec.t[0])
    with tempfile.TemporaryDirectory(prefix="nmtf_bench_") as tmp:
        if fmu_path is None:
            (fmu_path,) = build_fmus(Path(tmp) / "fmus", which=("controller",))
        unzip = extract(str(fmu_path), unzipdir=str(Path(tmp) / "unzip"))
        md = read_model_description(unzip)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="bench")
        fmu.instantiate()
        vr_in, vr_u, vr_mode = [vr[n] for n in IN], [vr[n] for n in U], [vr[n] for n in MODE]
        first, law, pi = [], [], []
        try:
            for episode in range(episodes + 1):
                if episode:
                    fmu.reset()
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
                fmu.setReal(vr_in, list(inputs[0]))
                if params:
                    fmu.setInteger([vr[n] for n in params], list(params.values()))
                fmu.exitInitializationMode()
                times = []
                for k, x in enumerate(inputs):
                    t0 = time.perf_counter()
                    fmu.setReal(vr_in, list(x))
                    fmu.doStep(k * h, h)
                    u = fmu.getReal(vr_u)
                    fmu.getInteger(vr_mode)
                    times.append(time.perf_counter() - t0)
                    if u != expected[k]:
                        raise RuntimeError(f"the controller FMU gave u = {u} at sample {k}, the loop {expected[k]}")
                if episode == 0:
                    continue  # warm-up
                first.append(times[0])
                for k in range(1, len(times)):
                    (pi if modes[k] == (1, 1, 1) else law).append(times[k])
        finally:
            fmu.terminate()
            fmu.freeInstance()
    return {"first": Stat.of(first), "nmtf": Stat.of(law), "pi": Stat.of(pi)}


# ---- the report's online-cost rows ----------------------------------------------------------------------------

def online_costs(fmu_path: Path | None = None, episodes: int = 5, with_fmu: bool = True,
                 log: Log = lambda _m: None) -> list[dict[str, Any]]:
    """Per-sample cost of each controller on case II (lambda 100, 1 ms) and each planner's one-off cost."""
    if with_fmu and fmu_path is None:  # one build for every FMU timing, before any FMU is loaded here


        with tempfile.TemporaryDirectory(prefix="nmtf_bench_fmu_") as tmp:
            (built,) = build_fmus(Path(tmp), which=("controller",))
            return online_costs(built, episodes, with_fmu, log)
    s = scenarios.load("case-ii")
    plant, believed = plant_arm(s), believed_arm(s)
    q0, qf, dt = s.move.q0, s.move.q_target, s.controller.sample_period
    cfg = controller_config(s)
    rec = run_inprocess(plant, believed, cfg, q0, s.move.qd0, 0.6, s.plant.max_step)
    out: list[dict[str, Any]] = []

    def add(what: str, per_sample: Stat | None, once_s: float | None = None, note: str = "") -> None:
        out.append({"what": what, "median_us": per_sample.median_us if per_sample else None,
                    "p99_us": per_sample.p99_us if per_sample else None,
                    "count": per_sample.count if per_sample else None,
                    "once_ms": None if once_s is None else once_s * 1e3, "note": note})

    if with_fmu:
        log("online cost: NMTF controller FMU through fmpy")
        fmu = nmtf_fmu(fmu_path, rec, episodes)
        add("NMTF, controller FMU via fmpy: NMTF-law sample", fmu["nmtf"])
        add("NMTF, controller FMU via fmpy: PI sample", fmu["pi"])
        add("NMTF, controller FMU via fmpy: first sample (synchronisation)", fmu["first"])
    log("online cost: in process")
    inproc = nmtf_inprocess(believed, cfg, rec, episodes)
    add("NMTF, nmtf.step in process: NMTF-law sample", inproc["nmtf"])
    add("NMTF, nmtf.step in process: PI sample", inproc["pi"])
    if have("casadi"):
        log("online cost: NMTF+")
        ctx = plus.make_context(cfg, plus.PlusConfig(), believed)
        rec_plus = run_inprocess(plant, believed, cfg, q0, s.move.qd0, 0.6, s.plant.max_step, plus_ctx=ctx)
        if with_fmu:
            fmu_plus = nmtf_fmu(fmu_path, rec_plus, episodes, {"law": 1})
            add("NMTF+, controller FMU via fmpy: a sample between re-plans", fmu_plus["nmtf"],
                note="includes the samples that re-plan (one in 20)")
        inplus = plus_inprocess(ctx, rec_plus, episodes)
        add("NMTF+, plus.step in process: a sample between re-plans", inplus["plan"])
        add("NMTF+, plus.step in process: a sample that re-plans", inplus["replan"], note="every 20 ms")
        add("NMTF+, plus.step in process: PI sample", inplus["pi"])
    t0 = time.perf_counter()
    wc = planners.worst_case(load_puma600().with_payload(load_puma600().full_load_mass))
    bounds_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    limits = planners.best_global_limits(q0, qf, wc)
    rho_s = time.perf_counter() - t0
    refs = [planners.trapezoid(q0, qf, limits)]
    if have("toppra") and have("ruckig"):
        refs += [planners.toppra_reference(q0, qf, believed), planners.ruckig_reference(q0, qf, limits)]
    law: list[float] = []
    for ref in refs:
        tr = tracking.track(plant, believed, ref, q0, s.move.qd0, dt, 0.6)
        moving = tracking.TrackRecord(*(getattr(tr, f)[tr.t < ref.duration] for f in ("t", "q", "qd", "u",
                                                                                      "saturated")))
        t_ref, t_law = [], []
        for _ in range(episodes):
            a, b = tracking.step_seconds(believed, moving, ref, dt)
            t_ref += a
            t_law += b
        law += t_law
        note = {"trapezoid": "once: the profile, given the limits",
                "TOPP-RA": f"once: TOPP-RA, {ref.info.get('segments')} path segments",
                "Ruckig": "once: Ruckig.calculate, given the limits"}[ref.name]
        add(f"{ref.name}: reference evaluation per sample during the move", Stat.of(t_ref),
            ref.plan_seconds, note)
    add("global bounds (trapezoid, Ruckig): worst case over the joint ranges", None, bounds_s, "once per arm")
    add("global bounds (trapezoid, Ruckig): choice of rho", None, rho_s,
        f"once per move ({len(planners.RHOS)} splits tried)")
    add("computed-torque law per sample (Python, dynamics.mass_and_bias)", Stat.of(law))
    if have("ruckig"):
        planned, sampled, replan = [], [], []
        for _ in range(episodes):
            a, b = planners.ruckig_update_seconds(q0, qf, limits, dt)
            planned += a
            sampled += b
            replan += planners.ruckig_replan_seconds(q0, qf, limits, dt)
        add("Ruckig.update online: the call that plans (first sample)", Stat.of(planned))
        add("Ruckig.update online: later calls (sampling its trajectory)", Stat.of(sampled))
        add("Ruckig.calculate from the current state at every sample (planning again each sample)",
            Stat.of(replan))
    return out


# ---- environment ---------------------------------------------------------------------------------------------
