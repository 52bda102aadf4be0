"""Time the closed loop: case II through fmpy against the same loop in-process, and a sweep on 1 and 2 workers.

Case II (both FMUs, 1 ms) runs to rest plus 0.2 s. Printed: the real-time factor (simulated seconds per wall
second) of the whole co-simulation and of its stepping loop alone (without unpacking, instantiating and
initialising the FMUs), the ratio co-simulation / in-process wall time, and the wall time on 1 and 2 workers
of the lambda sweep (4 points) and of lambda x plant payload (16 points).
Medians over repeated runs, interleaved; no pass/fail.

    python benchmarks/bench_cosim.py [--repeats 7] [--sweep-repeats 3]
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from nmtf_controller import nmtf
from puma_plant.params import load_puma600

from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.runner import build_fmus_into, setup_for
from orchestrator.study.loop import run_sweep


def _burn(n: int) -> float:
    """Pure-Python CPU work: the machine's own parallel speed-up, as a control for the sweep's."""
    total = 0.0
    for i in range(n):
        total += i * 0.5
    return total


def machine_speedup(n: int = 4_000_000) -> float:
    t0 = time.perf_counter()
    for _ in range(4):
        _burn(n)
    serial = time.perf_counter() - t0
    with ProcessPoolExecutor(2) as pool:
        list(pool.map(_burn, [10, 10]))  # start the workers outside the timing
        t0 = time.perf_counter()
        list(pool.map(_burn, [n] * 4))
        parallel = time.perf_counter() - t0
    return serial / parallel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--sweep-repeats", type=int, default=3)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        fmus = build_fmus_into(work / "fmus")
        s = scenario.load("case-ii")
        s = replace(s, run=replace(s.run, end_time=5.0, rest_hold=0.2))
        arm = load_puma600()
        cfg = nmtf.default_config(arm, s.move.q_target)
        cosim, loop, inproc = [], [], []
        cache = FmuCache()
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            rec = master.run(setup_for(s, fmus), cache)
            cosim.append(time.perf_counter() - t0)
            loop.append(cosim[-1] - rec.setup_time)
            simulated = float(rec.t[-1])
            t0 = time.perf_counter()
            run_inprocess(arm, arm, cfg, s.move.q0, s.move.qd0, simulated)
            inproc.append(time.perf_counter() - t0)
        med = statistics.median
        print(f"case II to rest + 0.2 s: {simulated:.3f} s simulated, {len(rec.t)} samples, {args.repeats} runs")
        for label, wall in (("co-simulation (fmpy, both FMUs)", cosim), ("... its stepping loop alone", loop),
                            ("in-process loop (no FMI)", inproc)):
            print(f"  {label:34s} {med(wall) * 1e3:8.1f} ms   real-time factor {simulated / med(wall):6.1f}")
        print(f"  {'first co-simulation in this process':34s} {cosim[0] * 1e3:8.1f} ms   (unpacks the FMUs, imports "
              "their code, derives the PI gains; the later runs reuse all three)")
        ratio, ratio_loop = med(cosim) / med(inproc), med(loop) / med(inproc)
        print(f"  co-simulation / in-process         {ratio:8.2f} x  (loop alone {ratio_loop:.2f} x)")
        lam = scenario.load("lambda-sweep")
        grid = replace(lam, name="lambda-x-payload", sweep={**lam.sweep, "plant.payload_mass": (0.0, 2.25, 5.0, 10.0)})
        for sweep in (lam, grid):
            walls: dict[int, list[float]] = {1: [], 2: []}
            for r in range(args.sweep_repeats):
                for workers in (1, 2):
                    t0 = time.perf_counter()
                    run_sweep(sweep, work / f"{sweep.name}{workers}-{r}", fmus, workers)
                    walls[workers].append(time.perf_counter() - t0)
            one, two = med(walls[1]), med(walls[2])
            print(f"{sweep.name} ({len(sweep.points())} points): 1 worker {one:.2f} s, 2 workers {two:.2f} s, "
                  f"speed-up {one / two:.2f} x (median of {args.sweep_repeats})")
        print(f"control: 4 pure-Python CPU jobs on 2 processes against 1: speed-up {machine_speedup():.2f} x "
              "(what this machine's two CPUs give to perfectly parallel work)")


if __name__ == "__main__":
    main()
