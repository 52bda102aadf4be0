"""From a scenario to results on disk: FMU parameters, the co-simulation, metrics, CSV/JSON and figures.

No printing here: the CLI formats what :func:`run_scenario` returns.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from nmtf_controller import nmtf, plan
from nmtf_controller.choices import NMTF_PLUS
from puma_plant import dynamics
from puma_plant.params import load_puma600

from . import mapping, plots, results, verdict
from .cosim import master
from .cosim.fmu_cache import FmuCache
from .design import Design, design_for_scenario
from .export.build import build_fmus, cached_fmus
from .metrics import MoveMetrics, move_metrics
from .scenario import Scenario

Vec3 = tuple[float, float, float]


def require_law(s: Scenario) -> None:
    """Refuse, before anything runs, a scenario whose law cannot run here (NMTF+ without casadi)."""
    if s.controller.law == NMTF_PLUS:
        try:
            plan.casadi_module()
        except plan.SolverUnavailable as exc:
            raise plan.SolverUnavailable(f"{s.name} uses controller.law = \"nmtf+\": {exc}") from None


def setup_for(s: Scenario, fmus: dict[str, Path], gains: nmtf.PIGains | None = None,
              box: mapping.Box | None = None) -> master.CoSimSetup:
    """The co-simulation of ``s`` with ``fmus``: parameters from :mod:`.mapping`, the loop's settings."""
    return master.CoSimSetup(
        plant_fmu=fmus["plant"],
        controller_fmu=fmus["controller"],
        plant_params=mapping.plant_parameters(s),
        controller_params=mapping.controller_parameters(s, gains, box),
        sample_period=s.controller.sample_period,
        end_time=s.run.end_time,
        coupling=s.run.coupling,
        plant_steps=s.run.plant_steps_per_sample,
        rest_hold=s.run.rest_hold,
        q_target=s.move.q_target,
        rest_counts=mapping.rest_counts(s),
        record_all=s.run.record == "all",
        disturbance=s.disturbance,
        initial_inputs=s.run.initial_inputs,
    )


@dataclass(frozen=True)
class RunResult:
    scenario: Scenario
    recording: master.Recording
    metrics: MoveMetrics | None
    files: tuple[Path, ...]
    pi_design: Design | None = None  # the PI design the run used (None: gains given, or the FMU ran the rule)
    verdict: dict | None = None  # {"paper": Table IV's figures or None, "optimum": J_opt, T_opt, ratios or None}
    kept_earlier: bool = False  # the run failed, and the earlier results in its folder were left as they were
    refused: bool = False  # its PI design failed the check and it was not forced: nothing was simulated


def build_fmus_into(folder: Path) -> dict[str, Path]:
    """Both FMUs built afresh into ``folder`` (``export.build.cached_fmus`` reuses earlier builds)."""

    plant, controller = build_fmus(folder, ("plant", "controller"))
    return {"plant": plant, "controller": controller}


def compute_metrics(s: Scenario, rec: master.Recording) -> MoveMetrics | None:
    if rec.t.size < 2:
        return None
    arm = load_puma600()
    return move_metrics(
        rec.t, rec.column_block("q"), rec.column_block("qd"), rec.column_block("u"),
        np.array(s.move.q_target), s.controller.lam, np.array(arm.u_max), rec.column_block("mode"),
        counts=mapping.rest_counts(s),
    )


def first_sample_problems(s: Scenario, lambdas: Vec3, gains: nmtf.PIGains | None = None,
                          box: mapping.Box | None = None) -> list:
    """Each joint's constant-parameter problem at the first sample, as the controller saw it."""
    cfg = mapping.controller_config(s, gains, box)
    model = dynamics.ArmModel.from_params(mapping.believed_arm(s))
    p = nmtf.sample_params(model, cfg, nmtf.final_params(model, cfg), nmtf.NmtfState(), s.move.q0, s.move.qd0)
    return [nmtf.joint_problem(cfg, p, j, lambdas[j]) for j in range(3)]


def _phase_figure(s: Scenario, rec: master.Recording, out_dir: Path, gains: nmtf.PIGains | None,
                  box: mapping.Box | None) -> list[plots.Job]:
    """The phase-plane figure's job, or none where the first sample's problems are not defined."""
    lambdas = tuple(float(rec.columns[f"lambda_j[{j}]"][0]) for j in (1, 2, 3))
    if not all(math.isfinite(v) and v > 0 for v in lambdas):
        return []
    try:
        problems = first_sample_problems(s, lambdas, gains, box)
    except ValueError:  # no PI design at this target and sample period: no controller config
        return []
    z_p = rec.column_block("q") - np.array(s.move.q_target)
    path = out_dir / f"{s.name}_phase.png"
    cfg = mapping.controller_config(s, gains, box)
    return [(path, functools.partial(plots.phase_plane_figure, path, problems, z_p, rec.column_block("qd"), s.name,
                                     rec.column_block("mode"), (cfg.b_p, cfg.b_v)))]


def run_scenario(
    s: Scenario, out_dir: Path | None, fmus: dict[str, Path] | None = None, figures: bool = True,
    gains: nmtf.PIGains | None = None, pi_design: Design | None = None, design: bool = True, force: bool = False,
    cache: FmuCache | None = None, renderer: plots.Renderer | None = None, judge: bool = False,
) -> RunResult:
    """Co-simulate one scenario (no sweep) through both FMUs; write CSV, metrics JSON and figures if asked.

    Parameters
    ----------
    s : Scenario
        One scenario point (``s.sweep`` empty).
    out_dir : Path or None
        Where ``<name>.csv``, ``<name>_metrics.json`` and the figures go; None writes nothing.
    fmus : dict, optional
        ``{"plant": path, "controller": path}``; default: ``export.build.cached_fmus()``.
    figures : bool
        Draw ``<name>.png`` (angles and torques) and ``<name>_phase.png`` (switching curves).
    gains : PIGains, optional
        Set these on the controller FMU instead of a design.
    pi_design : Design, optional
        A design already made for ``s`` (default: ``design.design_for_scenario(s)``).
    design : bool
        False: set no gains, and the controller FMU runs the same gain rule itself (python-control does not
        check it then).
    force : bool
        Run even if the design fails its check.
    cache : FmuCache, optional
        Unpacked FMUs and loaded libraries to reuse (default: the process's).
    renderer : plots.Renderer, optional
        Draws the figures in a process of its own (default: drawn here).
    judge : bool
        Add the verdict (:mod:`.verdict`): the paper's figures for its cases, and the coupled optimum's J and T
        for this move where casadi is installed (solved once per move, then read from the cache).

    Returns
    -------
    RunResult
        The recording (``recording.error`` says why a run stopped early or was refused), the metrics (None if
        fewer than two samples), the files written and the design used. A refused run simulates nothing.

    Raises
    ------
    SolverUnavailable
        The scenario's law is NMTF+ and casadi (with fatrop) is missing.
    """
    require_law(s)
    box = None
    if gains is None and design:
        pi_design = pi_design or design_for_scenario(s)
        if not pi_design.ok and not force:
            return _refused(s, out_dir, pi_design)
        gains, box = pi_design.gains, (pi_design.b_p, pi_design.b_v)
    if fmus is None:
        fmus = cached_fmus()
    rec = master.run(setup_for(s, fmus, gains, box), cache)
    m = compute_metrics(s, rec)
    judged = None
    if judge and m is not None:
        judged = {"paper": verdict.paper_figures(s), "optimum": verdict.optimum_figures(s, rec, m)}
    files: tuple[Path, ...] = ()
    kept = out_dir is not None and rec.error is not None and has_results(out_dir, s.name)
    if out_dir is not None and not kept:
        summary = {"scenario": s.name, "description": s.description, "error": rec.error,
                   "metrics": m.as_dict() if m else None,
                   "lambda_j": [float(rec.columns[f"lambda_j[{j}]"][0]) for j in (1, 2, 3)] if rec.t.size else None,
                   "T_sync": float(rec.columns["T_sync"][0]) if rec.t.size else None,
                   "pi_design": _design_summary(pi_design) if box is not None else None,
                   "law": s.controller.law,
                   "nmtf_plus": rec.final if s.controller.law == NMTF_PLUS else None, "verdict": judged}
        with staged(out_dir, s.name) as stage:
            written = [results.write_timeseries(stage / f"{s.name}.csv", rec.t, rec.columns),
                       results.write_json(stage / f"{s.name}_metrics.json", summary)]
            if figures and m is not None:
                response = stage / f"{s.name}.png"
                jobs: list[plots.Job] = [(response, functools.partial(
                    plots.response_figure, response, rec.t, rec.column_block("q"), rec.column_block("u"),
                    s.move.q_target, m.handoff_time, s.name, mapping.plant_arm(s).u_max, m.time_to_rest,
                    m.torque_reversals))]
                jobs += _phase_figure(s, rec, stage, gains, box)
                written.extend(renderer.finish(jobs) if renderer is not None else plots.draw(jobs))
            files = tuple(out_dir / p.name for p in written)
    return RunResult(s, rec, m, files, pi_design if box is not None else None, judged, kept)


RESULT_FILES = ("{}.csv", "{}_metrics.json", "{}.png", "{}_phase.png")  # what a run of scenario {} writes


def has_results(out_dir: Path, name: str) -> bool:
    """``out_dir`` holds an earlier run's results of scenario ``name``."""
    return any((out_dir / f.format(name)).exists() for f in RESULT_FILES)


@contextlib.contextmanager
def staged(out_dir: Path, name: str):
    """A hidden folder in ``out_dir`` that a run writes into; when the block ends without an exception its files
    replace the earlier run's of ``name`` (each atomically, and the earlier files it did not write removed, so no
    figure of another run sits beside this run's data); on an exception the earlier results stay as they were."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=out_dir, prefix=f".{name}.staging-"))
    try:
        yield stage
        fresh = {p.name for p in stage.iterdir()}
        for pattern in RESULT_FILES:
            old = pattern.format(name)
            if old not in fresh:
                (out_dir / old).unlink(missing_ok=True)
        for new in sorted(fresh):
            os.replace(stage / new, out_dir / new)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _design_summary(d: Design) -> dict:
    return {"ok": d.ok, "verdict": d.verdict(), "omega_rad_s": list(d.omega), "parameters": d.parameter_lists()}


def _refused(s: Scenario, out_dir: Path | None, d: Design) -> RunResult:
    """The result of a run refused because its PI design failed the check: the error, no simulation (its summary
    written only where no earlier run's results are there to keep)."""
    error = f"PI check failed, run refused (--force runs it anyway): {d.verdict()}"
    rec = master.Recording(t=np.zeros(0), columns={}, error=error)
    kept = out_dir is not None and has_results(out_dir, s.name)
    files: tuple[Path, ...] = ()
    if out_dir is not None and not kept:
        summary = {"scenario": s.name, "description": s.description, "error": error, "metrics": None,
                   "lambda_j": None, "T_sync": None, "pi_design": _design_summary(d)}
        with staged(out_dir, s.name) as stage:
            files = (out_dir / results.write_json(stage / f"{s.name}_metrics.json", summary).name,)
    return RunResult(s, rec, None, files, d, None, kept, refused=True)
