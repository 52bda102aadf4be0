"""Mutation check: plant small bugs (cosmic-ray's operators) in the modules where a silent bug costs most, run each
module's own tests on every mutant, and print the score per module and the mutants that survived.

Not part of CI: cosmic-ray makes 116 (random_moves) to 4,738 (dynamics) mutants per module and each costs a
test run of 2-8 s here, so a module takes minutes to hours. Needs the ``mutation`` extra (cosmic-ray). It works
on a scratch clone of this repository (``git clone``; commit first), so the checkout is never touched; the
clone's packages are put first on ``PYTHONPATH`` (ahead of the editable install) and its FMU cache is its own.

    python tools/mutation.py [MODULE ...] [--sample N [--seed S]] [--list] [--keep DIR]

``--sample N`` runs N of a module's mutants drawn at random (fixed seed) and gives the score with its 95 % Wilson
interval: the way to a score per module in an afternoon rather than a day.

A mutant that no longer compiles (cosmic-ray's operators can make invalid syntax) counts as incompetent, not
killed. The score is killed / (killed + survived); a survivor is a test to write or an equivalent mutant to
explain.
"""

from __future__ import annotations

import argparse
import math
import os
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# module -> (its file, the tests that are its oracle)
TARGETS = {
    "switching": ("fmus/nmtf_controller/switching.py",  # the fast tests first: -x stops at the first failure
                  ["tests/unit/test_nmtf.py", "tests/unit/test_switching_optimal.py"]),
    "nmtf": ("fmus/nmtf_controller/nmtf.py",
             ["tests/unit/test_nmtf.py", "tests/integration/test_closed_loop_inprocess.py"]),
    "dynamics": ("fmus/puma_plant/dynamics.py", ["tests/unit/test_dynamics.py"]),
    "slave": ("fmus/nmtf_fmi/slave.py",
              ["tests/unit/test_table_slave_paths.py", "tests/unit/test_hardening.py", "tests/fmu/test_compliance.py"]),
    "loop": ("orchestrator/study/loop.py", ["tests/unit/test_sweep_resume.py", "tests/integration/test_cli.py"]),
    "design": ("fmus/nmtf_controller/pi_loop.py", ["tests/unit/test_design.py"]),
    "master": ("orchestrator/cosim/master.py",
               ["tests/integration/test_cosim.py", "tests/integration/test_interrupt.py",
                "tests/integration/test_long_runs.py"]),
    "random_moves": ("orchestrator/random_moves.py", ["tests/unit/test_random_moves.py"]),
}


def config(clone: Path, module_path: str, tests: list[str]) -> str:
    env = f"PYTHONPATH={clone / 'fmus'}:{clone} PUMA_NMTF_CACHE={clone / '.cache'}"
    command = f"env {env} {sys.executable} -m pytest -x -q -p no:cacheprovider {' '.join(tests)}"
    return (f'[cosmic-ray]\nmodule-path = "{module_path}"\ntimeout = 600.0\nexcluded-modules = []\n'
            f'test-command = "{command}"\n\n[cosmic-ray.distributor]\nname = "local"\n')


def score(db: Path) -> tuple[dict[str, int], list[tuple[str, str]]]:
    """Counts (killed, survived, incompetent, timeout, pending) and the survivors (where, diff)."""
    counts = dict.fromkeys(("killed", "survived", "incompetent", "timeout", "pending", "not sampled"), 0)
    survivors = []
    with sqlite3.connect(db) as c:
        rows = c.execute("SELECT s.module_path, s.start_pos_row, s.operator_name, r.test_outcome, r.worker_outcome, "
                         "r.output, r.diff FROM mutation_specs s LEFT JOIN work_results r ON s.job_id = r.job_id")
        for path, row, operator, test, worker, output, diff in rows:
            if worker == "SKIPPED":
                counts["not sampled"] += 1
            elif test is None:
                counts["pending"] += 1
            elif worker == "TIMEOUT" or test == "TIMEOUT":
                counts["timeout"] += 1
            elif test == "KILLED" and output and ("SyntaxError" in output or "IndentationError" in output):
                counts["incompetent"] += 1
            elif test == "KILLED":
                counts["killed"] += 1
            elif test == "INCOMPETENT":
                counts["incompetent"] += 1
            else:
                counts["survived"] += 1
                survivors.append((f"{path}:{row} {operator}", diff or ""))
    return counts, survivors


def sample(db: Path, n: int, seed: int) -> None:
    """Keep ``n`` of the session's mutants, drawn with ``seed``; the others are marked skipped (not run)."""
    import random

    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(db)) as work:
        def where(item) -> tuple:  # a mutant's identity across sessions (job ids are fresh uuids)
            return tuple((str(m.module_path), m.operator_name, m.occurrence) for m in item.mutations)

        items = sorted(work.pending_work_items, key=where)
        ids = [item.job_id for item in items]
        keep = set(random.Random(seed).sample(ids, min(n, len(ids))))
        work.set_multiple_results([i for i in ids if i not in keep], WorkResult(worker_outcome=WorkerOutcome.SKIPPED))


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n."""
    if n == 0:
        return float("nan"), float("nan")
    p, d = k / n, 1 + z * z / n
    mid, half = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return mid - half, mid + half


def run(name: str, clone: Path, n_sample: int | None = None,
        seed: int = 1) -> tuple[dict[str, int], list[tuple[str, str]]]:
    module_path, tests = TARGETS[name]
    cfg, db = clone / f"mutation-{name}.toml", clone / f"mutation-{name}.sqlite"
    cfg.write_text(config(clone, module_path, tests))
    cosmic = [sys.executable, "-m", "cosmic_ray.cli"]
    if not db.exists():  # an existing session (--keep) goes on where it stopped
        subprocess.run([*cosmic, "init", str(cfg), str(db)], cwd=clone, check=True)
        if n_sample is not None:
            sample(db, n_sample, seed)
    subprocess.run([*cosmic, "exec", str(cfg), str(db)], cwd=clone, check=True)
    return score(db)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"default: all of {', '.join(TARGETS)}")
    parser.add_argument("--list", action="store_true", help="the modules and their tests, and stop")
    parser.add_argument("--sample", type=int, metavar="N", help="run N mutants per module, drawn at random")
    parser.add_argument("--seed", type=int, default=1, help="the draw's seed (default 1)")
    parser.add_argument("--keep", type=Path, metavar="DIR", help="clone into DIR and keep it (default: a temp folder)")
    args = parser.parse_args()
    if args.list:
        for name, (path, tests) in TARGETS.items():
            print(f"{name:10s} {path}  <- {' '.join(tests)}")
        return 0
    unknown = [m for m in args.modules if m not in TARGETS]
    if unknown:
        print(f"mutation: unknown module {', '.join(unknown)} (known: {', '.join(TARGETS)})", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="nmtf-mutation-") as tmp:
        clone = args.keep or Path(tmp) / "repo"
        if not clone.exists():
            subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        env_note = os.environ.get("PYTHONPATH")
        if env_note:
            print(f"mutation: note: PYTHONPATH={env_note} is replaced for the tests", file=sys.stderr)
        for name in args.modules or list(TARGETS):
            counts, survivors = run(name, clone, args.sample, args.seed)
            judged = counts["killed"] + counts["survived"]
            pct = 100.0 * counts["killed"] / judged if judged else float("nan")
            low, high = wilson(counts["killed"], judged)
            interval = f", 95 % interval {100 * low:.0f}-{100 * high:.0f} %" if counts["not sampled"] else ""
            print(f"{name}: {pct:.1f} % killed ({counts['killed']} of {judged}{interval}; incompetent "
                  f"{counts['incompetent']}, timeouts {counts['timeout']}, pending {counts['pending']}, not "
                  f"sampled {counts['not sampled']})", flush=True)
            for where, diff in survivors:
                changed = [line for line in diff.splitlines() if line.startswith(("+", "-")) and
                           not line.startswith(("+++", "---"))]
                print(f"  survived {where}: {' / '.join(changed)[:160]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
