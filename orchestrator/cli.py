"""The ``nmtf`` command line: one ``add_<name>`` (parser) and one ``cmd_<name>`` (action) per subcommand.

To add a subcommand, write both functions and list the pair in :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import NoReturn

from nmtf_controller.choices import NMTF_PLUS

from . import verdict
from .bench import DEFAULT_CASES, DEFAULT_GRID
from .bench.report import run_bench
from .cosim.fmu_cache import FmuCache
from .design import design_for_scenario
from .design.report import report_lines
from .export.build import FMUS, build_fmus, cached_fmus, fmu_filename, fmu_problem
from .export.crosscheck import write_cross_check
from .export.ssp import export_ssp
from .mapping import parameter_problems, rest_counts
from .paper import BUILDERS, TABLES
from .plots import Renderer, tradeoff_figure
from .results import write_json
from .runner import require_law, run_scenario
from .scenario import RANDOM_KEYS, keys_help, load, point_label, shipped, split_lambda
from .study.loop import run_sweep
from .study.progress import StudyProgress
from .study.report import replay_command
from .study.summary import comparison_lines
from .study.write import write_study

PROG = "nmtf"
EXAMPLES = """\
examples:
  nmtf list                                   the scenarios shipped
  nmtf run case-ii                            paper case II -> results/case-ii/ (CSV, JSON, PNG)
  nmtf run my-move.toml --out results/mine    your own scenario file
  nmtf sweep lambda-sweep --workers 2         Table V's lambda sweep, resumable
  nmtf paper all                              Tables IV-VI beside the paper's numbers
  nmtf design-pi case-i --sample-period 0.005  PI gains, poles, margins and a verdict (JSON too)
  nmtf bench --doc docs/benchmarks.md         NMTF against the optimum, TOPP-RA, Ruckig, trapezoid
  nmtf build-fmus --out build/fmus            build both FMUs
  nmtf export-ssp case-ii --out loop.ssp      the closed loop as one SSP archive (libcosim runs it)
  nmtf --version

exit status: 0 success, 1 a run or input failed (one line on stderr), 2 usage error
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (``nmtf: error: ...``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version  # here: 30 ms that only --version needs

    try:
        return version("puma-nmtf")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


class _VersionAction(argparse.Action):
    """``--version``, its text looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{PROG} {_version()}")
        parser.exit()


# ---- build-fmus --------------------------------------------------------------------------------------------

def add_build_fmus(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Parser of ``nmtf build-fmus``."""

    p = sub.add_parser("build-fmus", help="build the FMI 2.0 co-simulation FMUs with pythonfmu",
                       description="Build the FMUs (one .fmu per model) into a folder.")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="folder for the .fmu files")
    p.add_argument("--fmu", action="append", choices=list(FMUS), metavar="NAME",
                   help=f"FMU to build, repeatable ({', '.join(FMUS)}); default: all of them")
    p.add_argument("--cross-check", type=Path, metavar="DIR", dest="cross_check",
                   help="also write FMI Cross-Check files per FMU, in the rules' layout: "
                        "DIR/fmus/2.0/cs/linux64/puma-nmtf/<version>/<Model>/<Model>{.fmu,_in.csv,_ref.csv,_ref.opt}")
    return p


def cmd_build_fmus(args: argparse.Namespace) -> int:
    """Build the FMUs and print one path per line (then the cross-check files, if asked for)."""

    which = args.fmu or tuple(FMUS)
    built = build_fmus(args.out, which)
    for path in built:
        print(path)
    if args.cross_check:
        for path in write_cross_check(dict(zip(which, built, strict=True)), args.cross_check):
            print(path)
    return 0


# ---- export-ssp --------------------------------------------------------------------------------------------

def add_export_ssp(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Parser of ``nmtf export-ssp``."""
    p = sub.add_parser("export-ssp", help="write the closed loop of a scenario as an SSP 1.0 archive (.ssp)",
                       description="Write one scenario's closed loop as an SSP 1.0 archive: both FMUs, connectors "
                       "with units, connections, the scenario's parameters and the designed PI gains as parameter "
                       "bindings, a DefaultExperiment and the OSP fixed-step annotation (libcosim runs it as is).")
    _scenario_arg(p)
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="the .ssp file to write")
    p.add_argument("--no-design", action="store_true",
                   help="bind no PI gains: the controller FMU derives its default gains at initialization")
    _fmus_arg(p)
    return p


def cmd_export_ssp(args: argparse.Namespace) -> int:
    s = _checked(load(args.scenario, args.sets))
    print(export_ssp(s, args.out, _fmus(args), design=not args.no_design))
    return 0


# ---- list, run, sweep, paper ---------------------------------------------------------------------------------

def add_list(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    return sub.add_parser("list", help="list the scenarios shipped", description="List the shipped scenarios.")


def cmd_list(_args: argparse.Namespace) -> int:
    for name, description in shipped().items():
        print(f"{name:20s} {description}")
    return 0


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO",
                   help="a shipped scenario name (see 'nmtf list') or a .toml file; NAME@LAM overrides lambda (N m)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="override one scenario key, repeatable, with the file's keys and units "
                   "(plant.payload_mass=2.25, move.q_target_deg=[0,-60,200], controller.variant=paper)")


def _no_overridden_sets(s, sets) -> None:
    """ValueError where a --set names a key the study sets at every point (it would change nothing)."""

    swept = set(s.sweep) | (set(RANDOM_KEYS) if s.random is not None else set())
    for item in sets:
        key = item.partition("=")[0].strip()
        if key in swept:
            raise ValueError(f"--set {item}: {s.name} sets {key} at every point ("
                             f"{'its [random] moves' if key in RANDOM_KEYS and s.random is not None else 'its [sweep]'}"
                             "), so this would change nothing; edit the study's file instead")


def _checked(s, assignment: dict | None = None):
    """``s``, or ValueError naming what its FMUs would refuse (``mapping.parameter_problems``): before anything
    is written or run."""

    problems = parameter_problems(s)
    if problems:
        point = f" at the point {', '.join(f'{k}={v}' for k, v in assignment.items())}" if assignment else ""
        raise ValueError(f"{s.name}{point}: " + "; ".join(problems))
    return s


def study_point(s, index: int):
    """Point ``index`` of the study ``s`` as (assignment, scenario): exactly the point ``nmtf sweep`` runs as row
    ``index`` of its table."""

    if not s.is_study:
        raise ValueError(f"--point: {s.name} is one run, not a study")
    if not 0 <= index < s.n_points():
        raise ValueError(f"--point {index}: {s.name} has points 0 to {s.n_points() - 1}")
    return next(itertools.islice(s.iter_points(), index, None))


MAX_FOLDER_NAME = 120  # characters: a longer override list is cut and given a digest, so names stay unique


def default_out(name: str, args: argparse.Namespace) -> Path:
    """``results/<name>``, or for a run with overrides (``NAME@LAM``, ``--set``, ``--point``) a folder named after
    them, ``results/<name>@500,plant.payload_mass=2.25``, so that no override writes into another run's folder."""


    _, lam = split_lambda(str(args.scenario))
    parts = [*([f"{lam:g}"] if lam is not None else []), *(x.strip() for x in args.sets),
             *([f"point={args.point}"] if getattr(args, "point", None) is not None else [])]
    if not parts:
        return Path("results") / name
    tail = ",".join(parts).replace("/", "_").replace("\\", "_").replace(" ", "")
    if len(tail) > MAX_FOLDER_NAME:
        tail = f"{tail[:MAX_FOLDER_NAME - 13]}..{hashlib.sha256(tail.encode()).hexdigest()[:11]}"
    return Path("results") / f"{name}@{tail}"


def _writable(out: Path) -> Path:
    """``out`` as a folder this process can write into, made if missing; checked before anything runs."""

    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write results there ({exc.strerror or exc})") from None
    return out


def _fmus(args: argparse.Namespace) -> dict[str, Path]:
    """FMUs from --fmus DIR if given, else those built for this code and this machine (built once, cached)."""

    if args.fmus:
        found = {key: args.fmus / fmu_filename(key) for key in ("plant", "controller")}
        missing = [str(p) for p in found.values() if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"no FMU at {', '.join(missing)} (build them with 'nmtf build-fmus')")

        for path in found.values():
            problem = fmu_problem(path)
            if problem:
                raise ValueError(f"--fmus {args.fmus}: {problem}")
        return found
    return cached_fmus()


def _fmus_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmus", type=Path, metavar="DIR",
                   help="use the FMUs in DIR (default: those built for this code and Python, cached after the "
                   "first build in $PUMA_NMTF_CACHE or ~/.cache/puma-nmtf)")


def add_run(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("run", help="co-simulate one scenario and write its results",
                       description="Co-simulate one scenario: time series (CSV), metrics (JSON), figures (PNG).",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="scenario keys (TOML tables [move], [controller], [plant], [run]; --set TABLE.KEY=VALUE):"
                       "\n" + keys_help())
    _scenario_arg(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="results folder (default: results/<scenario>, or results/<scenario>@<overrides> for a run "
                   "with NAME@LAM, --set or --point)")
    p.add_argument("--point", type=int, metavar="N",
                   help="run point N of a study (a sweep or random moves) exactly as 'nmtf sweep' runs row N of its "
                   "table, with its figures")
    p.add_argument("--force", action="store_true",
                   help="run even if the PI design fails its stability check (loudly; see 'nmtf design-pi') or the "
                   "run is longer than the scenario limits allow (recorded to disk as it goes)")
    _fmus_arg(p)
    return p


def _metrics_lines(m, counts=None) -> list[str]:
    def f(v: float, unit: str = "") -> str:
        return "-" if v != v else f"{v:.4g}{unit}"

    speed = ("|q'| <= 0.01 rad/s" if counts is None else
             "moved <= 1 count over the window 0.01 rad/s takes per count: the velocities are differenced counts")

    return [
        "overshoot (%)         " + "  ".join(f(v) for v in m.overshoot_pct),
        f"settling 2 % band     {f(m.settling_time_2pct, ' s')}   0.5 deg band {f(m.settling_time_half_deg, ' s')}",
        f"time to rest          {f(m.time_to_rest, ' s')}   (every |q - q_f| <= 0.05 deg, {speed})",
        f"fuel to rest          {f(m.fuel_to_rest, ' N m s')}   (int sum |u| dt until at rest)",
        f"J to rest             {f(m.cost_to_rest, ' N m s')}   (int (lambda + sum |u|) dt until at rest)",
        "peak |u|/u_max        " + "  ".join(f(v) for v in m.peak_torque_ratio),
        "torque reversals      " + "  ".join(str(v) for v in m.torque_reversals)
        + "   (sign changes at >= u_max/2: 1 for a clean move, more is chatter)",
        "hand-off to PI (s)    " + "  ".join(f(v) for v in m.handoff_time),
    ]


def cmd_run(args: argparse.Namespace) -> int:
    with Renderer() as renderer:  # started first: it imports matplotlib while this process sets up and runs
        return _run(args, renderer)


def _run(args: argparse.Namespace, renderer) -> int:
    s = load(args.scenario, args.sets, force=args.force)
    assignment = None
    if args.point is not None:
        assignment, s = study_point(s, args.point)
    elif s.is_study:
        raise ValueError(f"{s.name} is a study of {s.n_points()} points: use 'nmtf sweep {args.scenario}', or "
                         f"'nmtf run {args.scenario} --point N' for one of them")
    require_law(s)
    _checked(s, assignment)
    pi = design_for_scenario(s)  # designed and checked before every run (docs/controller.md, "PI design")
    if not pi.ok and not args.force:
        raise ValueError(f"PI check failed, run refused (--force runs it anyway): {pi.verdict()}")
    out = _writable(args.out or default_out(s.name, args))  # a refused run writes nothing, not even its folder
    if assignment is not None:
        print(f"point {args.point} of {s.name}: {point_label(assignment)}")
    if not pi.ok:
        print(f"{PROG} run: WARNING: --force: running with PI gains that FAILED the stability check: "
              f"{pi.verdict()}", file=sys.stderr)
    result = run_scenario(s, out, _fmus(args), pi_design=pi, force=args.force, cache=FmuCache(), renderer=renderer,
                          judge=True)
    out.mkdir(parents=True, exist_ok=True)
    design_file = None if result.kept_earlier else _write_design(out / f"{s.name}_pi_design.json", pi)
    print(f"{s.name}: {s.description}")
    print(f"PI design: omega {', '.join(f'{w:.3g}' for w in pi.omega)} rad/s, box b_p "
          f"{', '.join(f'{b:.3g}' for b in pi.b_p)} rad; {'check passed' if pi.ok else 'CHECK FAILED (forced)'}")
    if result.metrics:
        print("\n".join(_metrics_lines(result.metrics, rest_counts(s))))
        print("\n".join(verdict.lines(result.metrics, result.verdict["paper"], result.verdict["optimum"])))
    if s.controller.law == NMTF_PLUS and result.recording.final:
        f = result.recording.final
        print(f"NMTF+                 plan ends at {f['plan_T']:.4g} s, predicted J {f['plan_J']:.4g} N m s; "
              f"{f['replans']:.0f} re-plans, {f['replans_missed']:.0f} missed their budget; payload estimate "
              f"{f['payload_estimate']:.3g} kg")
        if "replans_surprised" in f:
            print(f"NMTF+ robustness      {f['replans_surprised']:.0f} surprises (the arm left the plan: re-planned at "
                  f"once), {f['bridged_samples']:.0f} samples under the paper's law; longest re-plan "
                  f"{1e3 * f['replan_wall_max']:.3g} ms, {f['replans_late']:.0f} longer than replan_period")
    for path in (design_file, *result.files) if design_file else result.files:
        print(f"wrote {path}")
    if result.recording.error:
        kept = f" ({out}'s earlier results of {s.name} are left as they were)" if result.kept_earlier else ""
        print(f"{PROG} run: error: {result.recording.error}{kept}", file=sys.stderr)
        return 1
    return 0


# ---- design-pi -------------------------------------------------------------------------------------------------

def _write_design(path: Path, design) -> Path:
    return write_json(path, design.as_dict())


def add_design_pi(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Parser of ``nmtf design-pi``."""
    p = sub.add_parser("design-pi", help="design the hand-off PI gains and check the sampled coupled loop",
                       description="Design the decentralised PI gains (and hand-off box) for a scenario's target "
                       "and check them on the coupled linearised plant sampled at the sample period, with the "
                       "scenario's coupling; print gains, poles, margins and a verdict, and write them as JSON. "
                       "Exit status 1 when no design passes the check.")
    _scenario_arg(p)
    p.add_argument("--sample-period", type=float, metavar="S", dest="sample_period",
                   help="sample period in s (default: the scenario's; every point of a sweep otherwise)")
    p.add_argument("--out", type=Path, metavar="DIR", help="results folder (default: results/<scenario>)")
    return p


def cmd_design_pi(args: argparse.Namespace) -> int:

    s = load(args.scenario, args.sets)
    if args.sample_period is not None and not args.sample_period > 0:
        raise ValueError(f"--sample-period must be > 0 s, got {args.sample_period!r}")
    points = [({}, replace(s, sweep={}))] if args.sample_period is not None else s.points()
    out = args.out or Path("results") / s.name  # made by the first design written (none where the rule raises)
    refused = []
    for i, (assignment, point) in enumerate(points, start=1):
        label = point_label(assignment)
        d = design_for_scenario(point, args.sample_period)
        name = f"{s.name}_pi_design.json" if len(points) == 1 else f"{s.name}_pi_design_{i:02d}.json"
        print(f"{s.name}" + (f" ({label})" if label else "") + ":")
        print("\n".join("  " + line for line in report_lines(d)))
        print(f"wrote {_write_design(out / name, d)}")
        if not d.ok:
            refused.append((label or s.name, d.verdict()))
    for label, why in refused:
        print(f"{PROG} design-pi: error: {label}: {why}", file=sys.stderr)
    return 1 if refused else 0


def _workers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, metavar="N", help="parallel worker processes (default: all cores)")


OPTIMUM_COST = ("each point also solves its move's coupled optimum, about 20 s of CPU a move (12-31 s measured on "
                "random-200's first moves), once per move: later studies of the same moves find it cached")


def add_sweep(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("sweep", help="run every point of a sweep scenario in parallel; resumable",
                       description="Run every point of a scenario's [sweep] in parallel and write one table. "
                       "Rerunning into the same folder resumes: finished points are kept.")
    _scenario_arg(p)
    p.add_argument("--out", type=Path, metavar="DIR", help="results folder (default: results/<scenario>)")
    _workers_arg(p)
    _fmus_arg(p)
    p.add_argument("--force", action="store_true",
                   help="also run points whose PI check fails (loudly: the table says so), and points longer "
                   "than the scenario limits allow")
    p.add_argument("--backend", choices=("processes", "dask"), default="processes",
                   help="where the points run: local worker processes (default) or a Dask cluster (extra 'dask')")
    p.add_argument("--optimum", action="store_true",
                   help="also solve each move's coupled time-fuel optimum (extra 'optimal'; about 20 s of CPU a "
                   "move, cached per move): the summary gives J/J_opt and T/T_opt per group")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --backend dask: a running Dask scheduler (tcp://host:8786); without it a LocalCluster "
                   "of --workers processes is started")
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    s = load(args.scenario, args.sets, force=args.force)
    _no_overridden_sets(s, args.sets)
    for assignment, point in s.iter_points():  # every point, before anything runs
        _checked(point, assignment)
    out = _writable(args.out or default_out(s.name, args))
    if args.force:
        print(f"{PROG} sweep: WARNING: --force: points whose PI check fails run anyway", file=sys.stderr)
    progress = StudyProgress(working="running points and solving their moves' optima" if args.optimum else "")
    if args.optimum:
        print(f"{PROG} sweep: --optimum: {OPTIMUM_COST}", file=sys.stderr)
    if args.scheduler and args.backend != "dask":
        raise ValueError("--scheduler needs --backend dask")
    try:
        summaries = run_sweep(s, out, _fmus(args), args.workers, progress, force=args.force, backend=args.backend,
                              scheduler=args.scheduler, optimum=args.optimum)
    except KeyboardInterrupt as exc:  # the finished points are in their files: say so, and how to go on
        progress.close()
        why = str(exc) or "interrupted"
        raise KeyboardInterrupt(f"{why}; {progress.done} of {s.n_points()} points kept in {out}; rerun the same "
                                "command to resume") from None
    progress.close()
    extra = []
    if "controller.lam" in s.sweep and s.random is None:
        groups: dict[str, list[tuple[float, float, float]]] = {}
        for x in summaries:  # a curve per combination of the other swept keys (each law, say)
            others = {k: v for k, v in x["assignment"].items() if k != "controller.lam"}
            label = point_label(others) or ("NMTF+" if s.controller.law == NMTF_PLUS else "NMTF")
            groups.setdefault(label, []).append((x["assignment"]["controller.lam"], *(
                (x["metrics"] or {}).get(k, math.nan) for k in ("time_to_rest", "fuel_to_rest"))))
        optimum = sorted({(x["assignment"]["controller.lam"], x["optimum"]["T_opt"],
                           x["optimum"]["J_opt"] - x["assignment"]["controller.lam"] * x["optimum"]["T_opt"])
                          for x in summaries if x.get("optimum")})  # fuel = J - lambda T, once per lambda
        extra.append(tradeoff_figure(out / f"{s.name}_tradeoff.png", groups, s.name, optimum))
    files = write_study(out, s, summaries, replay_command(args.scenario, args.sets), extra)
    print(f"{s.name}: {s.n_points()} points in {out}")
    print("\n".join(comparison_lines(json.loads((out / "summary.json").read_text(encoding="utf-8")))))
    for path in files:
        print(f"wrote {path}")
    failed = [x for x in summaries if x["error"]]
    for x in failed[:20]:
        print(f"{PROG} sweep: error: {x['label']}: {x['error']}", file=sys.stderr)
    if len(failed) > 20:
        print(f"{PROG} sweep: ... and {len(failed) - 20} more failed points (see {s.name}_table.csv)", file=sys.stderr)
    return 1 if failed or progress.failed else 0


def add_paper(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("paper", help="reproduce the paper's Tables IV-VI beside its numbers",
                       description="Reproduce the paper's tables by co-simulation; Markdown and CSV with the "
                       "paper's numbers, ours and the differences.")
    p.add_argument("table", nargs="?", default="all", choices=[*TABLES, "all"], help="which table (default: all)")
    p.add_argument("--out", type=Path, default=Path("results") / "paper", metavar="DIR",
                   help="results folder (default: results/paper)")
    _workers_arg(p)
    _fmus_arg(p)
    return p


def cmd_paper(args: argparse.Namespace) -> int:
    which = TABLES if args.table == "all" else (args.table,)
    fmus = _fmus(args)
    progress = StudyProgress()
    for name in which:
        csv_path, md_path = BUILDERS[name](args.out, fmus, args.workers, progress)
        progress.close()
        print(md_path.read_text())
        print(f"wrote {md_path}\nwrote {csv_path}")
    return 0


# ---- bench ---------------------------------------------------------------------------------------------------

def add_bench(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Parser of ``nmtf bench``."""

    p = sub.add_parser("bench", help="NMTF against the true optimum and the planners users pick (a report, "
                       "no pass/fail)",
                       description="Benchmark NMTF against the coupled optimum (CasADi + IPOPT, extra 'optimal'), "
                       "the minimum time, and computed-torque tracking of a global-bound trapezoid, TOPP-RA and "
                       "Ruckig (extra 'peers'); writes bench.md and bench.json. Parts whose extra is missing are "
                       "left out with a note.")
    p.add_argument("cases", nargs="*", metavar="SCENARIO",
                   help="shipped name or .toml file, NAME@LAM overrides lambda, sweeps give one case per point "
                   f"(default: {' '.join(DEFAULT_CASES)})")
    p.add_argument("--out", type=Path, default=Path("results") / "bench", metavar="DIR",
                   help="results folder (default: results/bench)")
    p.add_argument("--doc", type=Path, metavar="FILE",
                   help="also replace the generated region of FILE (docs/benchmarks.md)")
    p.add_argument("--grid", type=int, default=DEFAULT_GRID, metavar="N",
                   help=f"intervals of the optimum's coarse grid; the fine grid is 2N (default {DEFAULT_GRID})")
    p.add_argument("--no-optimum", action="store_true", help="leave out the optimum and the minimum time")
    p.add_argument("--no-timing", action="store_true", help="leave out the online-cost measurements")
    p.add_argument("--episodes", type=int, default=5, metavar="N", help="timed episodes per measurement (default 5)")
    p.add_argument("--random", type=int, default=0, metavar="N",
                   help="also NMTF and NMTF+ on N seeded random moves (seed 1, every other one with the full load) "
                   "against each move's optimum; docs/benchmarks.md uses 30 (about 6 min)")
    p.add_argument("--robustness", action="store_true",
                   help="also the robustness table: 20 ms actuator dropouts of each joint of cases I-III and a host "
                   "that leaves the controller's inputs at their start values, NMTF and NMTF+ against each run's "
                   "hindsight bound (and, with --random, the random moves again with that host)")
    _fmus_arg(p)
    return p


def cmd_bench(args: argparse.Namespace) -> int:
    random_moves = args.random
    if args.grid < 4 or args.episodes < 1 or random_moves < 0:
        raise ValueError("--grid must be >= 4, --episodes >= 1 and --random >= 0")
    fmu = None
    if args.fmus and not args.no_timing:
        fmu = args.fmus / fmu_filename("controller")
        if not fmu.is_file():
            raise FileNotFoundError(f"no FMU at {fmu} (build it with 'nmtf build-fmus')")
    options = [*(["--doc", str(args.doc)] if args.doc else []), *(["--grid", str(args.grid)]
                                                                   if args.grid != DEFAULT_GRID else []),
               *(["--random", str(random_moves)] if random_moves else []),
               *(["--robustness"] if args.robustness else [])]
    command = " ".join(["nmtf bench", *args.cases, *options])
    text, files = run_bench(args.cases, args.out, args.doc, args.grid, not args.no_optimum, not args.no_timing,
                            fmu, args.episodes, command, log=lambda m: print(m, file=sys.stderr),
                            random_moves=random_moves, robust=args.robustness)
    print(text)
    for path in files:
        print(f"wrote {path}")
    return 0


SUBCOMMANDS: tuple[tuple[Callable[[argparse._SubParsersAction], argparse.ArgumentParser],
                         Callable[[argparse.Namespace], int]], ...] = (
    (add_list, cmd_list),
    (add_run, cmd_run),
    (add_sweep, cmd_sweep),
    (add_paper, cmd_paper),
    (add_bench, cmd_bench),
    (add_design_pi, cmd_design_pi),
    (add_build_fmus, cmd_build_fmus),
    (add_export_ssp, cmd_export_ssp),
)


def make_parser() -> argparse.ArgumentParser:
    """The ``nmtf`` parser with every subcommand."""
    parser = _Parser(prog=PROG, description="Co-simulate a PUMA 600 arm under Kim & Shin's near-minimum "
                     "time-fuel controller (FMI 2.0).", epilog=EXAMPLES,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_VersionAction, help="show the version and exit")
    parser.add_argument("--debug", action="store_true", help="show the traceback when a command fails")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add, cmd in SUBCOMMANDS:
        add(sub).set_defaults(func=cmd)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nmtf`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except KeyboardInterrupt as exc:  # Ctrl-C: one line, status 130; a run writes its results only once complete
        text = str(exc) or "interrupted"
        kept = "" if "points kept" in text else "; no results written for the interrupted run"
        print(f"{PROG} {args.command}: {text}{kept}", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug or os.environ.get("NMTF_TRACEBACK"):
            raise
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        print(f"{PROG} {args.command}: error: {first} (--debug shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
