"""Studies: moves per second for ``random-200`` on 1 and 2 workers and on both engines, beside the machine's own
two-process speed-up, and the parent's peak memory for a 10^6-point study stopped after 1000 points.

Prints figures; passes or fails nothing. Each configuration runs into a fresh folder after one warm-up run (the
PI designs are then on disk for every configuration alike, and Dask is imported). ``--repeat`` rounds each run
every configuration once, every other round in reverse order (ABBA), so that a ratio compares two runs made a
few seconds apart on this noisy machine, neither always first: medians of the rounds. Beside the wall time, the
CPU seconds of the parent and of its worker processes, which say where an engine's extra time goes. Importing
Dask, which a study on the dask engine pays once per process, is timed apart.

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


def _cpu(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def study_seconds(s: scenario.Scenario, fmus: dict, workers: int, backend: str) -> tuple[float, float, float]:
    """(wall s, the parent's CPU s, its workers' CPU s) of one study into a fresh folder."""
    with tempfile.TemporaryDirectory(prefix="nmtf-bench-study-") as tmp:
        parent, children = _cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        run_sweep(s, Path(tmp), fmus, workers=workers, backend=backend)
        wall = time.perf_counter() - started
        return wall, _cpu(resource.RUSAGE_SELF) - parent, _cpu(resource.RUSAGE_CHILDREN) - children


def import_seconds(module: str, runs: int = 5) -> float:
    """Median wall time of a fresh interpreter that imports the study runner and ``module``, less one that imports
    the runner alone."""
    def timed(code: str) -> float:
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        return time.perf_counter() - started

    base = "import orchestrator.runner, orchestrator.sweep"
    return statistics.median(timed(f"{base}; import {module}") - timed(base) for _ in range(runs))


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
    parser.add_argument("--workers", default="1,2", help="worker counts to compare, comma-separated")
    parser.add_argument("--verbose", action="store_true", help="print every run as it ends")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    fmus = cached_fmus()
    s = scenario.load("random-200", [f"random.moves={args.moves}"])
    study_seconds(s, fmus, 2, "processes")  # warm-up: the designs go to the disk cache
    print(f"importing dask.distributed costs a study on the dask engine {import_seconds('distributed'):.2f} s once "
          "per process (median of 5; not in the times below)")
    import distributed  # noqa: F401  (imported once, as a long-lived process would)
    one, two = machine_speedup()
    print(f"machine: 8 CPU-bound jobs take {one:.2f} s on 1 process, {two:.2f} s on 2: speed-up {one / two:.2f}")
    counts = [int(n) for n in args.workers.split(",")]
    configs = tuple((backend, n) for backend in ("processes", "dask") for n in counts)
    measured: dict[tuple[str, int], list[tuple[float, float, float]]] = {c: [] for c in configs}
    for round_ in range(args.repeat):  # interleaved: each round runs every configuration once, in the same minute
        for backend, workers in configs if round_ % 2 == 0 else configs[::-1]:
            measured[backend, workers].append(study_seconds(s, fmus, workers, backend))
            if args.verbose:
                wall, parent, children = measured[backend, workers][-1]
                print(f"  round {round_ + 1}: {backend:9s} {workers}: {wall:6.2f} s, CPU parent {parent:5.2f} s, "
                      f"workers {children:6.2f} s", flush=True)
    runs = {c: [wall for wall, _, _ in m] for c, m in measured.items()}
    for (backend, workers), times in runs.items():
        median = statistics.median(times)
        parent = statistics.median(p for _, p, _ in measured[backend, workers])
        children = statistics.median(c for _, _, c in measured[backend, workers])
        print(f"{backend:9s} {workers} worker(s): {median:6.2f} s median of {args.repeat}, "
              f"{args.moves / median:6.1f} moves/s; CPU: parent {parent:5.2f} s, workers {children:6.2f} s")

    def paired(a: tuple[str, int], b: tuple[str, int]) -> float:
        """The median over rounds of a's time over b's, each round's pair run back to back."""
        return statistics.median(x / y for x, y in zip(runs[a], runs[b], strict=True))

    for backend in ("processes", "dask") if {1, 2} <= set(counts) else ():
        speedup = paired((backend, 1), (backend, 2))
        print(f"{backend}: 2 workers give {speedup:.2f}x (median of the rounds), {speedup / (one / two):.2f} of "
              "the machine's own")
    for workers in counts:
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
