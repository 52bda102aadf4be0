"""Both laws with encoders and differenced velocities (issue 28): the figures of docs/controller.md, "Encoders".
No pass/fail.

Every move runs in process (``orchestrator.cosim.inprocess.run_inprocess``, the FMUs' loop) for 2 s at 1 ms, on
the paper's arm with only 1e-4 rad encoders and ``velocity_output = difference`` (``encoders``) and on
``plant.preset = puma560_like`` (``puma560_like``: its friction, motor inertia, 1 ms lag and encoders), each beside
the same plant with exact sensing. Law 0 runs told nothing and told the plant's counts
(``controller.model_encoder_resolution_deg``); NMTF+ (law 1, which does not use them) told nothing. The moves: the
paper's cases I-III and II with the full load, then random-200-real's first moves. Printed per case: at rest or not,
time to rest, J to rest, torque reversals per joint (``orchestrator.metrics``) and those once every joint is in PI,
and the peak-to-peak torque over the last 0.2 s (the ripple at rest); then a summary per set of moves.

    python benchmarks/bench_encoders.py [--moves 40] [--laws nmtf,nmtf+] [--plants encoders,puma560_like]
"""

from __future__ import annotations

import argparse
import math
import statistics
from dataclasses import replace

import numpy as np

from orchestrator import scenario
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.mapping import (
    believed_arm,
    controller_config,
    plant_arm,
    plant_drive,
    plus_config,
    rest_counts,
    world,
)
from orchestrator.metrics import move_metrics, torque_reversals

R_DEG = math.degrees(1e-4)
PLANTS = {
    "encoders": ["plant.preset=ideal", f"plant.encoder_resolution_deg=[{R_DEG}, {R_DEG}, {R_DEG}]",
                 "plant.velocity_output=difference"],
    "puma560_like": ["plant.preset=puma560_like"],
}
EXACT = ["plant.encoder_resolution_deg=[0, 0, 0]", "plant.velocity_output=exact"]
CASES = ("case-i", "case-ii", "case-iii", "case-ii-full-load")
TAIL = 0.2  # s: the ripple is measured over the record's last TAIL


def moves(sets: list[str], n_random: int) -> list[tuple[str, scenario.Scenario]]:
    out = [(name, scenario.load(name, sets=[*sets, "run.end_time=2.0"])) for name in CASES]
    study = scenario.load("random-200-real", sets=sets)
    out += [(f"random {i}", p) for i, (_, p) in zip(range(n_random), study.points(), strict=False)]
    return out


def run(s: scenario.Scenario, told: bool) -> dict:
    from nmtf_controller import plus

    if told:
        s = replace(s, controller=replace(s.controller, model_encoder_resolution=plant_drive(s).resolution))
    plant, believed, cfg = plant_arm(s), believed_arm(s), controller_config(s)
    ctx = plus.make_context(cfg, plus_config(s), believed) if s.controller.law == "nmtf+" else None
    rec = run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, s.run.end_time, s.plant.max_step, plus_ctx=ctx,
                        **world(s))
    counts = rest_counts(s)
    u_max = np.array(plant.u_max)
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(s.move.q_target), s.controller.lam, u_max, rec.mode,
                     counts=None if counts is None else np.array(counts))
    in_pi = np.flatnonzero(rec.mode.min(axis=1) > 0)
    after = torque_reversals(rec.u[in_pi[0]:], u_max) if in_pi.size else [0, 0, 0]
    tail = rec.u[rec.t >= rec.t[-1] - TAIL]
    return {"rest": math.isfinite(m.time_to_rest), "t": m.time_to_rest, "J": m.cost_to_rest,
            "rev": m.torque_reversals, "after": after, "ripple": np.ptp(tail, axis=0).tolist()}


def summary(rows: list[dict]) -> str:
    rested = [r for r in rows if r["rest"]]
    t = statistics.median(r["t"] for r in rested) if rested else math.nan
    J = statistics.median(r["J"] for r in rested) if rested else math.nan
    return (f"at rest {len(rested)}/{len(rows)}, time to rest median {t:.3f} s, J median {J:.0f} N m s, "
            f"reversals {sum(sum(r['rev']) for r in rows)} in all (at most 3 a joint in "
            f"{sum(max(r['rev']) <= 3 for r in rows)}), after the hand-off {sum(sum(r['after']) for r in rows)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=40, help="random-200-real's first moves (default 40)")
    ap.add_argument("--laws", default="nmtf,nmtf+")
    ap.add_argument("--plants", default=",".join(PLANTS))
    args = ap.parse_args()
    for plant in args.plants.split(","):
        for law in args.laws.split(","):
            runs = [("exact sensing", [*PLANTS[plant], *EXACT], False),
                    ("encoders, told nothing", PLANTS[plant], False)]
            if law == "nmtf":
                runs.append(("encoders, told", PLANTS[plant], True))
            for label, sets, told in runs:
                print(f"\n{plant}, {law}, {label}:")
                rows = []
                for name, s in moves([*sets, f"controller.law={law}"], args.moves):
                    r = run(s, told)
                    rows.append(r)
                    if name in CASES:
                        print(f"  {name:18s} {'rest' if r['rest'] else 'NOT AT REST':11s} {r['t']:.3f} s"
                              f"  J {r['J']:6.1f}  reversals {r['rev']} after {r['after']}"
                              f"  ripple {[round(v) for v in r['ripple']]}")
                print(f"  paper cases: {summary(rows[:len(CASES)])}")
                if args.moves:
                    print(f"  random moves: {summary(rows[len(CASES):])}")


if __name__ == "__main__":
    main()
