"""One point of a study, as a worker runs it: the run in a scratch folder, its summary (assignment, move, metrics,
the optimum's figures), its files; and what is done once, before the workers start, that several points need."""

from __future__ import annotations

import contextlib
import logging
import math
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

from .. import design
from ..cosim import master
from ..cosim.fmu_cache import FmuCache
from ..mapping import design_inputs
from ..runner import run_scenario
from ..scenario import Scenario, point_label
from .folder import StudyFolder, write_files


def _label(assignment: dict[str, Any]) -> str:
    return point_label(assignment) or "base"


def move_of(point: Scenario) -> dict[str, Any]:
    """Which move a point is: start and target (deg), its size (the largest joint change, deg), and the payload
    the arm carries and the one its controller believes (kg).

    Parameters
    ----------
    point : Scenario
        One point of the study.

    Returns
    -------
    dict
        ``q0_deg`` and ``q_target_deg`` (3 floats each, deg), ``size_deg`` (deg), ``payload_carried_kg`` and
        ``payload_believed_kg`` (kg).
    """
    q0, qf = [math.degrees(v) for v in point.move.q0], [math.degrees(v) for v in point.move.q_target]
    return {"q0_deg": q0, "q_target_deg": qf, "size_deg": max(abs(a - b) for a, b in zip(q0, qf, strict=True)),
            "payload_carried_kg": point.plant.payload_mass, "payload_believed_kg": point.controller.model_payload_mass}


def _pi_check(result) -> str | None:
    """What became of the point's PI design: None without one, else passed, or failed and refused or forced."""
    if result.pi_design is None:
        return None
    if result.pi_design.ok:
        return "passed"
    return "FAILED (refused)" if result.refused else "FAILED (forced)"


def summary_of(assignment: dict[str, Any], result) -> dict[str, Any]:
    """A point's summary: its assignment and label, its move, error, metrics, T_sync and PI check (and the
    optimum's figures where the study asked for them).

    Parameters
    ----------
    assignment : dict
        The point's values of the swept keys (and its random move).
    result : RunResult
        The point's run (``runner.run_scenario``).

    Returns
    -------
    dict
        ``assignment``, ``label``, ``move`` (:func:`move_of`), ``error`` (None if it ran to the end), ``metrics``
        (``MoveMetrics.as_dict``: times in s, J and fuel in N m s; None without samples), ``T_sync`` (s; None
        without samples), ``pi_check`` (None without a design; ``"passed"``; ``"FAILED (refused)"``: not run;
        ``"FAILED (forced)"``: run anyway, ``--force``) and, with the optimum, ``optimum``.
    """
    m = result.metrics
    return {
        "assignment": assignment,
        "label": _label(assignment),
        "move": move_of(result.scenario),
        "error": result.recording.error,
        "metrics": m.as_dict() if m else None,
        "T_sync": float(result.recording.columns["T_sync"][0]) if result.recording.t.size else None,
        "pi_check": _pi_check(result),
        **({"optimum": result.verdict.get("optimum")} if result.verdict else {}),
    }


def run_point_files(point: Any, assignment: dict[str, Any], fmus: dict[str, Path], force: bool,
                    cache: Any, optimum: bool = False, dest: Path | None = None
                    ) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one point in a scratch folder: (its summary, {file name: bytes} of what the run wrote), the files
    written into ``dest`` instead where given (then {}). ``optimum``: also the coupled time-fuel optimum of its
    move (``verdict.optimum_figures``: solved once per move, cached).

    Parameters
    ----------
    point : Scenario
        One point of the study (no sweep).
    assignment : dict
        The point's values of the swept keys (and its random move).
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    force : bool
        Run the point even if its PI design fails its check.
    cache : FmuCache or None
        Unpacked FMUs and loaded libraries to reuse (None: the process's).
    optimum : bool
        Also solve the move's coupled time-fuel optimum.
    dest : Path, optional
        The point's folder, to write its files into.

    Returns
    -------
    tuple of (dict, dict of str to bytes)
        :func:`summary_of`, and file name -> content of the files not yet written.

    Raises
    ------
    SolverUnavailable
        The point's law is NMTF+ and casadi (with fatrop) is missing (``runner.run_scenario``).
    """
    with tempfile.TemporaryDirectory(prefix="nmtf-point-") as tmp:
        result = run_scenario(point, Path(tmp), fmus, figures=False, force=force, cache=cache, judge=optimum)
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
    if dest is not None:
        write_files(dest, files)
        files = {}
    return summary_of(assignment, result), files


def run_batch(batch: list[tuple[Any, dict[str, Any], int]], fmus: dict[str, Path], force: bool, cache: Any,
              optimum: bool, study: StudyFolder | None) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """A task of either engine: each (point, assignment, index) of ``batch``, its files into ``study``'s folder
    where this process sees it.

    Parameters
    ----------
    batch : list of (Scenario, dict, int)
        (point, assignment, index in the study) per point.
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    force : bool
        Run a point even if its PI design fails its check.
    cache : FmuCache or None
        Unpacked FMUs and loaded libraries to reuse (None: the process's).
    optimum : bool
        Also solve each move's coupled time-fuel optimum.
    study : StudyFolder or None
        The study's folder; None, or one this process does not see: the files come back with the summaries.

    Returns
    -------
    list of (dict, dict of str to bytes)
        Per point of ``batch``, in order: :func:`run_point_files`'s (summary, files).

    Raises
    ------
    SolverUnavailable
        A point's law is NMTF+ and casadi (with fatrop) is missing.
    """
    folder = study.point_folder if study is not None and study.visible() else None
    return [run_point_files(point, assignment, fmus, force, cache, optimum, folder(index) if folder else None)
            for point, assignment, index in batch]


def quiet_points() -> None:
    """In a study's worker: the FMUs' warnings stay out of the terminal (hundreds of points each warn of joint
    limits and held torques); errors still show, and every point's summary carries its own. ``nmtf run`` on one
    point shows its warnings."""
    logging.getLogger("orchestrator.fmu").setLevel(logging.ERROR)


def warm_up(fmus: dict[str, Path], todo: list[Scenario], cache: FmuCache) -> None:
    """Do here, once, what several points would each do, before the workers start: forked workers (the
    default on Linux) inherit it. That is importing what a point needs (about 1 s per worker here when the
    caller had not imported the runner yet), unpacking the FMUs and importing their code, and every PI
    design that more than one point needs (about 90 ms each; a design only one point needs is left to it).
    The FMUs go into ``cache``, which the workers are given.

    Parameters
    ----------
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    todo : list of Scenario
        The first points to run.
    cache : FmuCache
        Where the FMUs go.
    """
    with contextlib.suppress(Exception):  # only a head start: a point that fails reports it itself
        master.preload(fmus, cache)
    shared = Counter(design_inputs(p) for p in todo)
    for inputs, count in shared.items():
        if count > 1:
            with contextlib.suppress(Exception):
                design.design_pi(*inputs)
