"""Time one 1 ms controller sample: through the NmtfController FMU with fmpy, and in-process with nmtf.step.

The inputs are the case II closed loop of ``orchestrator.cosim.inprocess.run_inprocess`` ((45, -30, 150) deg to
(0, -60, 210) deg, 0.6 s), replayed sample by sample; the FMU's torques equal run_inprocess's bit for bit, so
every case walks through the same controller states. Each repetition of the run is one episode (the FMU is
reset and initialized outside the timed region). A step counts as an NMTF step while any joint is still under
the NMTF law after it, as a PI step once all three are in PI; the first sample (synchronisation of the final
times) is reported on its own. The cases run in interleaved episodes so that a change in machine load affects
them alike. Prints the median and 99th percentile in microseconds; no pass/fail.

    python benchmarks/bench_controller_step.py [--episodes 30] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import tempfile
import time
from collections.abc import Callable
from ctypes import c_double, c_int, c_uint
from dataclasses import dataclass, field
from pathlib import Path

from _common import open_fmu, summary
from fmpy.fmi2 import FMU2Slave, fmi2True
from nmtf_controller import nmtf
from puma_plant.dynamics import ArmModel
from puma_plant.params import load_puma600

from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.export.build import build_fmus

H = 1e-3
T_END = 0.6  # s: every joint is in PI after about 0.25 s
P = load_puma600()
MODEL = ArmModel.from_params(P)
Q0 = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
QF = tuple(math.radians(a) for a in (0.0, -60.0, 210.0))
IN = [f"q[{j}]" for j in (1, 2, 3)] + [f"qd[{j}]" for j in (1, 2, 3)]
U, MODE = [f"u[{j}]" for j in (1, 2, 3)], [f"mode[{j}]" for j in (1, 2, 3)]
Inputs = list[tuple[float, ...]]  # per sample: (q1, q2, q3, qd1, qd2, qd3)
StepFn = Callable[[int, tuple[float, ...]], tuple]  # (k, inputs) -> (u..., mode...)


@dataclass
class Case:
    """One way of taking the sample; ``begin`` starts an episode (untimed) and returns the step function."""

    label: str
    begin: Callable[[], StepFn]
    first: list[float] = field(default_factory=list)
    nmtf: list[float] = field(default_factory=list)
    pi: list[float] = field(default_factory=list)

    def episode(self, inputs: Inputs, expected: list[tuple]) -> None:
        """Run one episode, timing each step and checking it reproduces the reference torques and modes."""
        step = self.begin()
        for k, x in enumerate(inputs):
            t0 = time.perf_counter_ns()
            out = step(k, x)
            dt = (time.perf_counter_ns() - t0) / 1000.0
            if out != expected[k]:
                raise RuntimeError(f"{self.label}: sample {k} gave {out}, expected {expected[k]}")
            (self.first if k == 0 else self.pi if out[3:] == (1, 1, 1) else self.nmtf).append(dt)


def _restart(fmu: FMU2Slave, vr: dict[str, int], started: list[bool]) -> None:
    if started[0]:
        fmu.reset()
    started[0] = True
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[n] for n in IN], [*Q0, 0.0, 0.0, 0.0])
    fmu.exitInitializationMode()  # derives the PI gains (pi_design.design_pi): untimed


def fmpy_api(fmu: FMU2Slave, vr: dict[str, int]) -> Callable[[], StepFn]:
    """setReal(q, qd) + doStep + getReal(u) + getInteger(mode) with FMU2Slave's list API (what a master does)."""
    vr_in, vr_u, vr_mode = [vr[n] for n in IN], [vr[n] for n in U], [vr[n] for n in MODE]
    started = [False]

    def begin() -> StepFn:
        _restart(fmu, vr, started)

        def step(k: int, x: tuple[float, ...]) -> tuple:
            fmu.setReal(vr_in, x)
            fmu.doStep(k * H, H)
            return (*fmu.getReal(vr_u), *fmu.getInteger(vr_mode))

        return step

    return begin


def fmpy_raw(fmu: FMU2Slave, vr: dict[str, int]) -> Callable[[], StepFn]:
    """The same four calls through fmpy's fmi2* wrappers with preallocated ctypes arrays."""
    vr_in = (c_uint * 6)(*[vr[n] for n in IN])
    vr_u, vr_mode = (c_uint * 3)(*[vr[n] for n in U]), (c_uint * 3)(*[vr[n] for n in MODE])
    x_buf, u_buf, m_buf = (c_double * 6)(), (c_double * 3)(), (c_int * 3)()
    started = [False]

    def begin() -> StepFn:
        _restart(fmu, vr, started)
        c = fmu.component

        def step(k: int, x: tuple[float, ...]) -> tuple:
            x_buf[:] = x
            fmu.fmi2SetReal(c, vr_in, 6, x_buf)
            fmu.fmi2DoStep(c, k * H, H, fmi2True)
            fmu.fmi2GetReal(c, vr_u, 3, u_buf)
            fmu.fmi2GetInteger(c, vr_mode, 3, m_buf)
            return (*u_buf, *m_buf)

        return step

    return begin


def in_process(cfg: nmtf.ControllerConfig) -> Callable[[], StepFn]:
    """nmtf.step on the same inputs and states (what the FMU's doStep calls once per sample)."""
    p_final = nmtf.final_params(MODEL, cfg)

    def begin() -> StepFn:
        state = [nmtf.initial_state(MODEL, Q0)]

        def step(_k: int, x: tuple[float, ...]) -> tuple:
            u, state[0] = nmtf.step(MODEL, cfg, p_final, state[0], x[:3], x[3:])
            return (*u, *state[0].mode)

        return step

    return begin


def profile_nmtf_steps(cfg: nmtf.ControllerConfig, inputs: Inputs, expected: list[tuple], repeats: int) -> str:
    """cProfile of nmtf.step over the NMTF-law samples only (tottime order)."""
    p_final = nmtf.final_params(MODEL, cfg)
    state, samples = nmtf.initial_state(MODEL, Q0), []
    for k, x in enumerate(inputs):
        if k > 0 and expected[k][3:] != (1, 1, 1):
            samples.append((state, x[:3], x[3:]))
        _, state = nmtf.step(MODEL, cfg, p_final, state, x[:3], x[3:])
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeats):
        for s, q, qd in samples:
            nmtf.step(MODEL, cfg, p_final, s, q, qd)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    """Build the controller FMU in a temporary folder and print the timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30, help="timed episodes per case (default 30)")
    parser.add_argument("--profile", action="store_true", help="also print a cProfile of nmtf.step (NMTF samples)")
    args = parser.parse_args(argv)
    cfg = nmtf.default_config(P, QF, H)
    rec = run_inprocess(P, P, cfg, Q0, (0.0, 0.0, 0.0), T_END)
    inputs = [(*q, *qd) for q, qd in zip(rec.q.tolist(), rec.qd.tolist(), strict=True)]
    expected = [(*u, *m) for u, m in zip(rec.u.tolist(), rec.mode.tolist(), strict=True)]
    with tempfile.TemporaryDirectory() as tmp:
        (fmu_path,) = build_fmus(Path(tmp) / "fmus", which=("controller",))
        (a, vr), (b, _) = (open_fmu(fmu_path, Path(tmp) / name, name) for name in ("api", "raw"))
        try:
            cases = [
                Case("FMU via fmpy: setReal(q,qd) + doStep + getReal(u) + getInteger(mode)", fmpy_api(a, vr)),
                Case("FMU via fmpy fmi2* calls, preallocated ctypes arrays", fmpy_raw(b, vr)),
                Case("in-process: nmtf.step", in_process(cfg)),
            ]
            for case in cases:  # warm-up episode, not recorded
                case.episode(inputs, expected)
                case.first.clear(), case.nmtf.clear(), case.pi.clear()
            for _ in range(args.episodes):
                for case in cases:
                    case.episode(inputs, expected)
        finally:
            for fmu in (a, b):
                fmu.terminate()
                fmu.freeInstance()
    print(f"one 1 ms controller sample, case II closed loop ({len(inputs)} samples), {args.episodes} episodes per "
          "case (microseconds)")
    print(f"{'case':<64} {'median':>8} {'p99':>8} {'steps':>7}")
    for kind in ("nmtf", "pi", "first"):
        title = {"nmtf": "NMTF-law steps (a joint still under the NMTF law)", "pi": "PI steps (all joints in PI)",
                 "first": "first sample (synchronisation)"}[kind]
        print(f"-- {title}")
        for case in cases:
            print(summary(case.label, getattr(case, kind)))
    print("targets through fmpy: NMTF-law median <= 40 us, p99 <= 100 us")
    if args.profile:
        print(profile_nmtf_steps(cfg, inputs, expected, repeats=max(1, args.episodes // 3)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
