"""Soak: many closed loops of both FMUs in one process, the resident memory after each thousand.

Every run instantiates both FMUs from one FmuCache (as a sweep worker does), initialises them with case II's
designed PI stage and steps 10 samples. Printed: the runs' wall time and the RSS (VmRSS) every ``--every`` runs,
and the growth per 10 000 runs after the first ``--warm`` runs. Errors are counted; the last one is printed.

    python benchmarks/soak.py [--runs 10000] [--every 1000] [--warm 1000]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache
from orchestrator.design import design_for_scenario
from orchestrator.runner import build_fmus_into, setup_for


def rss_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--warm", type=int, default=1000)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_fmus_into(Path(tmp) / "fmus")
        s = scenario.load("case-ii")
        s = replace(s, run=replace(s.run, end_time=0.009))
        d = design_for_scenario(s)
        setup = setup_for(s, fmus, d.gains, (d.b_p, d.b_v))
        cache = FmuCache()
        errors, last_error, marks = 0, None, {}
        started = time.perf_counter()
        for k in range(1, args.runs + 1):
            rec = master.run(setup, cache)
            if rec.error:
                errors, last_error = errors + 1, rec.error
            if k % args.every == 0:
                marks[k] = rss_kb()
                print(f"{k:6d} runs  {time.perf_counter() - started:7.1f} s  RSS {marks[k] / 1024:7.1f} MB", flush=True)
        warm = min((n for n in marks if n >= args.warm), default=None)
        if warm is not None and max(marks) > warm:
            per = (marks[max(marks)] - marks[warm]) / (max(marks) - warm) * 10_000
            print(f"growth after {warm} runs: {per / 1024:.2f} MB per 10 000 runs ({per / 10_000:.2f} kB per run); "
                  f"errors {errors}" + (f" (last: {last_error})" if last_error else ""))


if __name__ == "__main__":
    main()
