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

from nmtf_controller import nmtf, plus
from puma_plant import dynamics
from puma_plant.params import Puma600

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
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from ..export.build import build_fmus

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
