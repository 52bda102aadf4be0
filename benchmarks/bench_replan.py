"""NMTF+ re-plan wall times, this checkout against another one, interleaved in the same run. No pass/fail.

Each round runs, in a fresh process per checkout (its own code on ``sys.path``, the compiled problem each finds or
compiles), NMTF+ in process on the paper's cases and seeded random moves, and records every re-plan's wall time:
a checkout that times its re-plans per event (all the solves of one re-plan: this one) is read that way, an older
one per solve (one solve per re-plan there). The checkouts alternate within a round (ABBA), so a slow stretch of a
shared machine falls on both. Printed: median, p99 and worst per checkout, pooled over the rounds, and the median
of the rounds' paired median ratios.

    python benchmarks/bench_replan.py --base /path/to/other/checkout [--rounds 4] [--moves 8]

Make the other checkout with ``git worktree add /tmp/base <commit>``. Run it while nothing else runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
CASES = ("case-i", "case-ii", "case-iii", "case-ii-full-load", "case-ii-unknown-load")

_CHILD = r"""
import json, sys
from orchestrator import scenario as sc
from orchestrator.bench.nmtf_plus import random_moves, run_plus
from orchestrator.mapping import believed_arm, controller_config, plant_arm
moves = [sc.load(n) for n in CASES] + random_moves(MOVES, 1)
walls = []
for s in moves:
    p = run_plus(s, plant_arm(s), believed_arm(s), controller_config(s), 2.0)
    walls += [1e3 * v for v in p.replan_s]
print(json.dumps(walls))
"""


def one(checkout: Path, moves: int) -> list[float]:
    """Every re-plan's wall time (ms) of one run of ``checkout``'s code."""
    code = _CHILD.replace("CASES", repr(CASES)).replace("MOVES", str(moves))
    env_path = f"{checkout / 'fmus'}:{checkout}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": env_path}, cwd=checkout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="the other checkout (e.g. a git worktree)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--moves", type=int, default=8, help="random moves per run besides the paper's cases")
    args = ap.parse_args()
    runs: dict[str, list[list[float]]] = {"this": [], "base": []}
    for r in range(args.rounds):
        order = ("this", "base") if r % 2 == 0 else ("base", "this")
        for name in order:
            runs[name].append(one(HERE if name == "this" else args.base.resolve(), args.moves))
        print(f"round {r + 1}: " + ", ".join(f"{n} median {statistics.median(runs[n][-1]):.2f} ms" for n in order),
              flush=True)
    for name, rounds in runs.items():
        w = np.array([v for rr in rounds for v in rr])
        print(f"{name:5s} {w.size} re-plans: median {np.median(w):.2f} ms, p99 {np.percentile(w, 99):.2f} ms, "
              f"worst {w.max():.1f} ms")
    ratios = [statistics.median(a) / statistics.median(b) for a, b in zip(runs["this"], runs["base"], strict=True)]
    print(f"this / base, median of the rounds' median ratios: {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
