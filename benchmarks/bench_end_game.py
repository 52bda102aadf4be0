"""The paper's law with and without our end game, on the moves that decided it (issue 15). No pass/fail.

Every move runs in process (``orchestrator.cosim.inprocess.run_inprocess``, equal to the co-simulation bit for
bit) with the box rule's box and the gain rule's gains, once with ``end_game`` on (the default: each joint stopped
within the sample its plan ends in, all joints handing off together) and once off (the paper's sampled law to
the end, hand-off joint by joint). Printed per set of moves: how many came to rest within the run, the median
time to rest, 2 % settling and J to rest, and in how many the PI saturated after the hand-off.

- ``case I +-0.5 deg``: case I from its start and from starts perturbed uniformly by up to 0.5 deg per joint
  (seeded): how sensitive the settling time is, and how often it is within the paper's 0.11 s +-35 %;
- ``Table VI``: case II at 1, 2, 5, 10 and 20 ms;
- ``random``: moves of the random-200 scenario at 1 ms and 5 ms (seed 1, 0 or 2.25 kg, known to the controller).

    python benchmarks/bench_end_game.py [--starts 20] [--moves 30] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from nmtf_controller import nmtf
from puma_plant.params import load_puma600

from orchestrator import random_moves, scenario
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.metrics import move_metrics

END_TIME = 2.0  # s
PAPER_CASE_I = 0.11  # s, Table IV


@dataclass(frozen=True)
class Move:
    q0: tuple[float, float, float]
    q_target: tuple[float, float, float]
    payload: float
    sample_period: float


def _case(name: str, dt: float = 1e-3, offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Move:
    s = scenario.load(name)
    q0 = tuple(q + math.radians(d) for q, d in zip(s.move.q0, offset_deg, strict=True))
    return Move(q0, s.move.q_target, s.plant.payload_mass, dt)  # type: ignore[arg-type]


def run(args: tuple[Move, bool]) -> dict:
    """One move: its metrics and whether the PI saturated after the hand-off (None: the design was refused)."""
    move, end_game = args
    arm = load_puma600().with_payload(move.payload)
    try:
        cfg = nmtf.default_config(arm, move.q_target, move.sample_period, end_game=end_game)
    except ValueError:
        return {"refused": True}
    rec = run_inprocess(arm, arm, cfg, move.q0, (0.0, 0.0, 0.0), END_TIME)
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(cfg.q_target), cfg.lam, np.array(arm.u_max), rec.mode)
    saturated = False
    for j in range(3):
        after = np.flatnonzero(rec.mode[:, j] == nmtf.PI)
        saturated |= bool(after.size) and bool(np.any(np.abs(rec.u[after[0]:, j]) >= arm.u_max[j] - 1e-9))
    return {"refused": False, "rest": m.time_to_rest, "settling": m.settling_time_2pct, "J": m.cost_to_rest,
            "saturated": saturated}


def _median(values: list[float]) -> str:
    finite = [v for v in values if not math.isnan(v)]
    return f"{statistics.median(finite):.3f}" if finite else "-"


def line(label: str, results: list[dict], paper_band: bool = False) -> str:
    ran = [r for r in results if not r["refused"]]
    at_rest = sum(not math.isnan(r["rest"]) for r in ran)
    out = (f"{label:<34} at rest {at_rest:>3}/{len(ran):<3} T rest {_median([r['rest'] for r in ran]):>6} s  "
           f"settling {_median([r['settling'] for r in ran]):>6} s  J {_median([r['J'] for r in ran]):>7}  "
           f"PI saturated {sum(r['saturated'] for r in ran):>3}")
    if paper_band:
        inside = sum(abs(r["settling"] / PAPER_CASE_I - 1.0) <= 0.35 for r in ran)
        out += f"  settling within 0.11 s +-35 %: {inside}/{len(ran)}"
    refused = len(results) - len(ran)
    return out + (f"  ({refused} refused)" if refused else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20, help="case I starts (the first unperturbed)")
    ap.add_argument("--moves", type=int, default=30, help="random moves per sample period")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    rng = random.Random(100)
    sets = {"case I +-0.5 deg": [_case("case-i")] + [
        _case("case-i", offset_deg=tuple(rng.uniform(-0.5, 0.5) for _ in range(3))) for _ in range(a.starts - 1)]}
    for dt in (1e-3, 2e-3, 5e-3, 1e-2, 2e-2):
        sets[f"Table VI, {dt * 1e3:g} ms"] = [_case("case-ii", dt)]
    arm = load_puma600()
    spec = scenario.load("random-200").random
    for dt in (1e-3, 5e-3):
        sets[f"random, {dt * 1e3:g} ms"] = [
            Move(m.q0, m.q_target, m.payload_mass, dt)
            for m in random_moves.moves(spec, arm.q_min, arm.q_max) if m.index < a.moves]
    jobs = [(move, end_game) for moves in sets.values() for end_game in (True, False) for move in moves]
    with ProcessPoolExecutor(a.workers) as pool:
        results = iter(pool.map(run, jobs, chunksize=4))
    for label, moves in sets.items():
        for end_game in (True, False):
            chunk = [next(results) for _ in moves]
            name = f"{label}, end game {'on' if end_game else 'off'}"
            print(line(name, chunk, paper_band=label.startswith("case I")))


if __name__ == "__main__":
    main()
