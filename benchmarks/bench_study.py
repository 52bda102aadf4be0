"""Studies: moves per second for ``random-200`` on 1 and 2 workers and on both engines, beside the machine's own
two-process speed-up, and the parent's peak memory for a 10^6-point study stopped after 1000 points.

Prints figures; passes or fails nothing. Each configuration runs into a fresh folder after one warm-up run (the
PI designs are then on disk for every configuration alike). ``--repeat`` rounds each run every configuration once,
so that a ratio compares two runs made a few seconds apart on this noisy machine: medians of the rounds.

    python benchmarks/bench_study.py [--repeat 3] [--moves 200] [--skip-memory]
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orchestrator import scenario
from orchestrator.export.build import cached_fmus
from orchestrator.sweep import run_sweep


def _spin(n: int) -> int:
    """A CPU-bound unit of work with no I/O and no shared state: the machine's own scaling."""
    x = 0
    for i in range(n):
        x = (x * 1103515245 + i) % 2147483648
    return x


def machine_speedup(n: int = 3_000_000, jobs: int = 8) -> tuple[float, float]:
    """(seconds for ``jobs`` units on 1 process, on 2 processes)."""
    out = []
    for workers in (1, 2):
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            started = time.perf_counter()
            pool.map(_spin, [n] * jobs)
            out.append(time.perf_counter() - started)
    return out[0], out[1]


def study_seconds(s: scenario.Scenario, fmus: dict, workers: int, backend: str) -> float:
    with tempfile.TemporaryDirectory(prefix="nmtf-bench-study-") as tmp:
        started = time.perf_counter()
        run_sweep(s, Path(tmp), fmus, workers=workers, backend=backend)
        return time.perf_counter() - started


_MEMORY = r"""
import resource, sys
from orchestrator import scenario, sweep
from orchestrator.export.build import cached_fmus
s = scenario.load("random-200", ["random.moves=1000000", "run.end_time=0.05"])
def stop(done, total, label):
    if done >= 1000:
        raise KeyboardInterrupt
try:
    sweep.run_sweep(s, __import__("pathlib").Path(sys.argv[1]), cached_fmus(), workers=2, progress=stop)
except KeyboardInterrupt:
    pass
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--moves", type=int, default=200)
    parser.add_argument("--skip-memory", action="store_true")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    fmus = cached_fmus()
    s = scenario.load("random-200", [f"random.moves={args.moves}"])
    study_seconds(s, fmus, 2, "processes")  # warm-up: the designs go to the disk cache
    one, two = machine_speedup()
    print(f"machine: 8 CPU-bound jobs take {one:.2f} s on 1 process, {two:.2f} s on 2: speed-up {one / two:.2f}")
    configs = (("processes", 1), ("processes", 2), ("dask", 1), ("dask", 2))
    runs: dict[tuple[str, int], list[float]] = {c: [] for c in configs}
    for _ in range(args.repeat):  # interleaved: each round runs every configuration once, in the same minute
        for backend, workers in configs:
            runs[backend, workers].append(study_seconds(s, fmus, workers, backend))
    for (backend, workers), times in runs.items():
        median = statistics.median(times)
        print(f"{backend:9s} {workers} worker(s): {median:6.2f} s median of {args.repeat}, "
              f"{args.moves / median:6.1f} moves/s")

    def paired(a: tuple[str, int], b: tuple[str, int]) -> float:
        """The median over rounds of a's time over b's, each round's pair run back to back."""
        return statistics.median(x / y for x, y in zip(runs[a], runs[b], strict=True))

    for backend in ("processes", "dask"):
        speedup = paired((backend, 1), (backend, 2))
        print(f"{backend}: 2 workers give {speedup:.2f}x (median of the rounds), {speedup / (one / two):.2f} of "
              "the machine's own")
    for workers in (1, 2):
        ratio = paired(("dask", workers), ("processes", workers))
        extra = (statistics.median(runs["dask", workers]) - statistics.median(runs["processes", workers]))
        print(f"dask costs {100 * (ratio - 1):+.1f} % against processes on {workers} worker(s) (median of the "
              f"rounds' ratios; {extra / args.moves * 1e3:+.2f} ms per point)")
    if not args.skip_memory:
        with tempfile.TemporaryDirectory(prefix="nmtf-bench-memory-") as tmp:
            done = subprocess.run([sys.executable, "-c", _MEMORY, tmp], capture_output=True, text=True, check=False)
        kb = int(done.stdout.split()[-1]) if done.stdout.split() else -1
        print(f"parent peak RSS for a 10^6-point study stopped after 1000 points: {kb / 1024:.0f} MB")
    print(f"(this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB peak)")


if __name__ == "__main__":
    main()
