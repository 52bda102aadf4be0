"""Time one 1 ms step of the PUMA plant: through the FMU with fmpy, and in-process with dynamics.integrate.

Each repetition is one communication step of a closed loop (gravity compensation plus PD towards a slowly
moving target, computed outside the timed region), so the arm keeps moving inside its range. The cases run
in interleaved rounds so that a change in machine load affects them alike. Prints the median and 99th
percentile in microseconds; no pass/fail.

    python benchmarks/bench_plant_step.py [--repeats 20000] [--rounds 10]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections.abc import Callable
from ctypes import c_double, c_uint
from dataclasses import dataclass, field
from pathlib import Path

from _common import open_fmu, summary
from fmpy.fmi2 import FMU2Slave, fmi2True
from puma_plant.dynamics import ArmModel, clamp_to_range, gravity, integrate
from puma_plant.params import load_puma600

from orchestrator.export.build import build_fmus

H = 1e-3
P = load_puma600()
MODEL = ArmModel.from_params(P)
Q0 = tuple(math.radians(a) for a in (45.0, -30.0, 150.0))
U_NAMES = ["u[1]", "u[2]", "u[3]"]
X_NAMES = ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"]
StepFn = Callable[[int, tuple[float, float, float]], tuple[float, ...]]


def torque(k: int, x: tuple[float, ...]) -> tuple[float, float, float]:
    """Gravity compensation + PD towards q0 + 0.2 rad sin(pi t), saturated."""
    target = 0.2 * math.sin(math.pi * k * H)
    g = gravity(MODEL, x[:3])
    u = [g[j] + 400.0 * (Q0[j] + target - x[j]) - 40.0 * x[3 + j] for j in range(3)]
    return tuple(min(max(v, -m), m) for v, m in zip(u, P.u_max, strict=True))  # type: ignore[return-value]


@dataclass
class Case:
    """One way of taking the step, with its own closed-loop state and timings (microseconds)."""

    label: str
    step: StepFn
    x: tuple[float, ...] = (*Q0, 0.0, 0.0, 0.0)
    k: int = 0
    us: list[float] = field(default_factory=list)

    def run(self, n: int, record: bool = True) -> None:
        """Take ``n`` steps, timing only :attr:`step`."""
        for _ in range(n):
            u = torque(self.k, self.x)
            t0 = time.perf_counter_ns()
            self.x = self.step(self.k, u)
            dt = time.perf_counter_ns() - t0
            self.k += 1
            if record:
                self.us.append(dt / 1000.0)


def fmpy_api_step(fmu: FMU2Slave, vr: dict[str, int]) -> StepFn:
    """setReal(u) + doStep + getReal(q, qd) with FMU2Slave's list API (what a master written with fmpy does)."""
    vr_u, vr_x = [vr[n] for n in U_NAMES], [vr[n] for n in X_NAMES]

    def step(k: int, u: tuple[float, float, float]) -> tuple:
        fmu.setReal(vr_u, u)
        fmu.doStep(k * H, H)
        return tuple(fmu.getReal(vr_x))

    return step


def fmpy_raw_step(fmu: FMU2Slave, vr: dict[str, int]) -> StepFn:
    """The same three calls through fmpy's fmi2* wrappers with preallocated ctypes arrays."""
    vr_u = (c_uint * 3)(*[vr[n] for n in U_NAMES])
    vr_x = (c_uint * 6)(*[vr[n] for n in X_NAMES])
    u_buf, x_buf = (c_double * 3)(), (c_double * 6)()
    c = fmu.component

    def step(k: int, u: tuple[float, float, float]) -> tuple:
        u_buf[0], u_buf[1], u_buf[2] = u
        fmu.fmi2SetReal(c, vr_u, 3, u_buf)
        fmu.fmi2DoStep(c, k * H, H, fmi2True)
        fmu.fmi2GetReal(c, vr_x, 6, x_buf)
        return tuple(x_buf)

    return step


def in_process_step(clamp: bool) -> StepFn:
    """dynamics.integrate (and clamp_to_range, as the FMU does) on the same state."""
    state = [(*Q0, 0.0, 0.0, 0.0)]

    def step(_k: int, u: tuple[float, float, float]) -> tuple:
        x = integrate(MODEL, state[0], u, H, 1e-3)
        if clamp:
            x, _ = clamp_to_range(x, P.q_min, P.q_max)
        state[0] = x
        return x

    return step


def main(argv: list[str] | None = None) -> int:
    """Build the plant FMU in a temporary folder and print the timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20000, help="timed steps per case (default 20000)")
    parser.add_argument("--rounds", type=int, default=10, help="interleaved rounds (default 10)")
    args = parser.parse_args(argv)
    chunk = max(1, args.repeats // args.rounds)
    with tempfile.TemporaryDirectory() as tmp:
        (fmu_path,) = build_fmus(Path(tmp) / "fmus", which=("plant",))
        (a, vr), (b, _) = (open_fmu(fmu_path, Path(tmp) / name, name) for name in ("api", "raw"))
        for fmu in (a, b):
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        try:
            cases = [
                Case("FMU via fmpy: setReal(u) + doStep(1 ms) + getReal(q, qd)", fmpy_api_step(a, vr)),
                Case("FMU via fmpy fmi2* calls, preallocated ctypes arrays", fmpy_raw_step(b, vr)),
                Case("in-process: dynamics.integrate + clamp_to_range", in_process_step(clamp=True)),
                Case("in-process: dynamics.integrate only", in_process_step(clamp=False)),
            ]
            for case in cases:
                case.run(max(100, chunk // 4), record=False)  # warm-up
            for _ in range(args.rounds):
                for case in cases:
                    case.run(chunk)
        finally:
            for fmu in (a, b):
                fmu.terminate()
                fmu.freeInstance()
    print(f"one 1 ms plant step, {chunk * args.rounds} repetitions per case in {args.rounds} rounds (microseconds)")
    print(f"{'case':<64} {'median':>8} {'p99':>8} {'steps':>7}")
    for case in cases:
        print(summary(case.label, case.us))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
