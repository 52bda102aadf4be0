"""Studies: moves per second for ``random-200`` on 1 and 2 workers and on both engines, beside the machine's own
two-process speed-up, and the parent's peak memory for a 10^6-point study stopped after 1000 points.

Prints figures; passes or fails nothing. Each configuration runs into a fresh folder after one warm-up run (the
PI designs are then on disk for every configuration alike, and Dask is imported). ``--repeat`` rounds each run
every configuration once, every other round in reverse order (ABBA), so that a ratio compares two runs made a
few seconds apart on this noisy machine, neither always first: medians of the rounds. Each round also measures
the machine's own two-process speed-up (CPU-bound jobs with no I/O), the control for the engines'. Beside the
wall time, the CPU seconds of the parent and of its worker processes, which say where an engine's extra time
goes. Importing Dask, which a study on the dask engine pays once per process, is timed apart.

Where a run's time goes: every point's start, end and CPU are logged by the workers (forked from this process,
which wraps the runner of one point), so that a run's wall time splits into the points' own time and the time
its workers held no point (starting, between tasks, stopping). Bursts where this shared machine runs the same
point up to 1.7x slower than usual last seconds and hit either engine; the ratio of the best runs is printed beside
the median of the rounds' ratios.

    python benchmarks/bench_study.py [--repeat 3] [--moves 200] [--skip-memory] [--workers 1,2] [--verbose]
"""

from __future__ import annotations

import argparse
import logging
import math
import multiprocessing
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from orchestrator import scenario
from orchestrator.export.build import cached_fmus
from orchestrator.study import point
from orchestrator.study.loop import run_sweep


def _spin(n: int) -> int:
    """A CPU-bound unit of work with no I/O and no shared state: the machine's own scaling."""
    x = 0
    for i in range(n):
        x = (x * 1103515245 + i) % 2147483648
    return x


def machine_speedup(n: int = 1_000_000, jobs: int = 8) -> tuple[float, float]:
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


class Run(NamedTuple):
    """One study: wall s; the parent's and its workers' CPU s; per worker, the points' wall s and CPU s."""

    wall: float
    parent: float
    children: float
    points: float
    points_cpu: float


def log_points(folder: Path) -> None:
    """Wrap the runner of one point, here and so in every worker forked from this process (both engines' local
    workers on Linux), to append each point's start and end (``perf_counter``: one clock for every process) and
    thread CPU to ``folder/<pid>``."""
    inner = point.run_point_files

    def logged(*args: Any, **kwargs: Any) -> Any:
        started, cpu = time.perf_counter(), time.thread_time()
        out = inner(*args, **kwargs)
        with open(folder / str(os.getpid()), "a") as log:
            log.write(f"{started} {time.perf_counter()} {time.thread_time() - cpu}\n")
        return out

    point.run_point_files = logged


def study_seconds(s: scenario.Scenario, fmus: dict, workers: int, backend: str, log: Path) -> Run:
    """One study into a fresh folder (``log``: where its workers log their points, emptied first)."""
    for old in log.iterdir():
        old.unlink()
    with tempfile.TemporaryDirectory(prefix="nmtf-bench-study-") as tmp:
        parent, children = _cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        run_sweep(s, Path(tmp), fmus, workers=workers, backend=backend)
        wall = time.perf_counter() - started
    points = [tuple(map(float, line.split())) for path in log.iterdir() for line in path.read_text().splitlines()]
    n = len({path.name for path in log.iterdir()})  # processes that ran points (none logged: workers not forked)
    return Run(wall, _cpu(resource.RUSAGE_SELF) - parent, _cpu(resource.RUSAGE_CHILDREN) - children,
               sum(end - start for start, end, _ in points) / n if n else math.nan,
               sum(cpu for _, _, cpu in points) / n if n else math.nan)


def import_seconds(module: str, runs: int = 5) -> float:
    """Median wall time of a fresh interpreter that imports the study runner and ``module``, less one that imports
    the runner alone."""
    def timed(code: str) -> float:
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        return time.perf_counter() - started

    base = "import orchestrator.runner, orchestrator.study.loop"
    return statistics.median(timed(f"{base}; import {module}") - timed(base) for _ in range(runs))


_MEMORY = r"""
import resource, sys
from orchestrator import scenario
from orchestrator.study import loop, point
from orchestrator.export.build import cached_fmus
s = scenario.load("random-200", ["random.moves=1000000", "run.end_time=0.05"])
def stop(done, total, label):
    if done >= 1000:
        raise KeyboardInterrupt
try:
    loop.run_sweep(s, __import__("pathlib").Path(sys.argv[1]), cached_fmus(), workers=2, progress=stop)
except KeyboardInterrupt:
    pass
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def rounds(args: argparse.Namespace, s: scenario.Scenario, fmus: dict, configs: tuple[tuple[str, int], ...],
           measured: dict[tuple[str, int], list[Run]], machine: list[float], log: Path) -> None:
    """``args.repeat`` rounds into ``measured``, each running every configuration once, in the same minute, every
    other round in reverse order, and the machine's own two-process speed-up into ``machine``."""
    for round_ in range(args.repeat):
        one, two = machine_speedup()
        machine.append(one / two)
        if args.verbose:
            print(f"  round {round_ + 1}: machine: 8 CPU-bound jobs take {one:.2f} s on 1 process, {two:.2f} s on 2",
                  flush=True)
        for backend, workers in configs if round_ % 2 == 0 else configs[::-1]:
            run = study_seconds(s, fmus, workers, backend, log)
            measured[backend, workers].append(run)
            if args.verbose:
                print(f"  round {round_ + 1}: {backend:9s} {workers}: {run.wall:6.2f} s, CPU parent {run.parent:5.2f} "
                      f"s, workers {run.children:6.2f} s; per worker: points {run.points:6.2f} s "
                      f"(CPU {run.points_cpu:6.2f} s), no point {run.wall - run.points:5.2f} s", flush=True)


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
    counts = [int(n) for n in args.workers.split(",")]
    configs = tuple((backend, n) for backend in ("processes", "dask") for n in counts)
    measured: dict[tuple[str, int], list[Run]] = {c: [] for c in configs}
    with tempfile.TemporaryDirectory(prefix="nmtf-bench-points-") as tmp:
        log = Path(tmp)
        log_points(log)
        study_seconds(s, fmus, 2, "processes", log)  # warm-up: the designs go to the disk cache
        print(f"importing dask.distributed costs a study on the dask engine {import_seconds('distributed'):.2f} s "
              "once per process (median of 5; not in the times below)")
        import distributed  # noqa: F401  (imported once, as a long-lived process would)
        machine: list[float] = []  # the machine's own two-process speed-up, per round
        rounds(args, s, fmus, configs, measured, machine, log)

    def median(config: tuple[str, int], field: Callable[[Run], float]) -> float:
        return statistics.median(field(r) for r in measured[config])

    for config in configs:
        wall = median(config, lambda r: r.wall)
        print(f"{config[0]:9s} {config[1]} worker(s): {wall:6.2f} s median of {args.repeat}, "
              f"{args.moves / wall:6.1f} moves/s; per worker: points {median(config, lambda r: r.points):6.2f} s "
              f"(CPU {median(config, lambda r: r.points_cpu):6.2f} s), no point "
              f"{median(config, lambda r: r.wall - r.points):5.2f} s; CPU: parent "
              f"{median(config, lambda r: r.parent):5.2f} s, workers {median(config, lambda r: r.children):6.2f} s")

    def paired(a: tuple[str, int], b: tuple[str, int], field: Callable[[Run], float] = lambda r: r.wall) -> float:
        """The median over rounds of a's time over b's, each round's pair run back to back."""
        return statistics.median(field(x) / field(y) for x, y in zip(measured[a], measured[b], strict=True))

    print(f"machine: 8 CPU-bound jobs on 2 processes give {statistics.median(machine):.2f}x their time on 1 "
          "(median of the rounds)")
    for backend in ("processes", "dask") if {1, 2} <= set(counts) else ():
        speedups = [x.wall / y.wall for x, y in zip(measured[backend, 1], measured[backend, 2], strict=True)]
        print(f"{backend}: 2 workers give {statistics.median(speedups):.2f}x (median of the rounds), "
              f"{statistics.median(a / b for a, b in zip(speedups, machine, strict=True)):.2f} of the machine's own "
              "(median of the rounds' ratios)")

    def per_point(workers: int, field: Callable[[Run], float]) -> float:
        """ms of a worker's time per point, the dask engine's median run less the processes engine's."""
        return (median(("dask", workers), field) - median(("processes", workers), field)) / args.moves * 1e3 * workers

    for workers in counts:
        dask, processes = ("dask", workers), ("processes", workers)
        best = min(r.wall for r in measured[dask]) / min(r.wall for r in measured[processes])
        print(f"dask costs {100 * (paired(dask, processes) - 1):+.1f} % against processes on {workers} worker(s) "
              f"(median of the rounds' ratios; best run against best run {100 * (best - 1):+.1f} %); per point "
              f"{per_point(workers, lambda r: r.wall):+.2f} ms, of which the workers' time with no point "
              f"{per_point(workers, lambda r: r.wall - r.points):+.2f} ms and the points' own "
              f"{per_point(workers, lambda r: r.points):+.2f} ms (their CPU "
              f"{per_point(workers, lambda r: r.points_cpu):+.2f} ms; the same points' CPU, median of the rounds' "
              f"ratios: {paired(dask, processes, lambda r: r.points_cpu):.3f}x)")
    if not args.skip_memory:
        with tempfile.TemporaryDirectory(prefix="nmtf-bench-memory-") as tmp:
            done = subprocess.run([sys.executable, "-c", _MEMORY, tmp], capture_output=True, text=True, check=False)
        kb = int(done.stdout.split()[-1]) if done.stdout.split() else -1
        print(f"parent peak RSS for a 10^6-point study stopped after 1000 points: {kb / 1024:.0f} MB")
    print(f"(this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB peak)")


if __name__ == "__main__":
    main()
