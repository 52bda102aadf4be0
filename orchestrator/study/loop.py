"""The run loop of a study: every point of a scenario's sweep (at each of its random moves), made lazily, run on an
engine (:mod:`.engines`), each recorded as it finishes (:mod:`.folder`), resumable; SIGTERM and Ctrl-C keep what
finished."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..scenario import Scenario
from .batching import BatchSizer
from .engines import open_engine
from .folder import StudyFolder, code_digest, fingerprint, load_done, record

ProgressFn = Callable[[int, int, str], None]  # (done, total, label)

IN_FLIGHT = 4  # tasks (batches of points) queued per engine slot (a worker process, or a Dask worker thread): the
# study is made as it runs, never all at once
WARM_SAMPLE = 256  # points looked at before the workers start, for the designs several of them share
KEEP = 10_000  # studies up to this many points return their summaries; larger ones are read from the files


def run_sweep(
    s: Scenario, out_dir: Path, fmus: dict[str, Path], workers: int | None = None,
    progress: ProgressFn | None = None, force: bool = False, backend: str = "processes",
    scheduler: str | None = None, optimum: bool = False,
) -> list[dict[str, Any]]:
    """Run (or resume) every point of the study (its sweep, at each random move); return one summary per point in
    study order (for a study of more than ``KEEP`` points: [] — read them with :func:`iter_summaries`).

    Points are made lazily and at most ``IN_FLIGHT`` tasks (each of up to the engine's ``BATCH`` points, about a
    second of work: :mod:`.batching`) per worker are queued, so memory stays flat whatever the study's size (with a
    ``scheduler``, per thread of the cluster's workers when the study starts, not per core of this machine). A
    point whose PI check fails is refused (its summary carries the error) unless ``force``. Workers that see
    ``out_dir`` write their points' files into it themselves (:class:`.folder.StudyFolder`).
    ``backend``: ``processes`` (local worker processes) or ``dask`` (:mod:`.dask_engine`; ``scheduler``: a
    running scheduler's address, else a LocalCluster of ``workers`` processes). ``optimum``: each point also gets
    its move's coupled time-fuel optimum and the ratios J/J_opt, T/T_opt (extra ``optimal``; cached per move).

    Parameters
    ----------
    s : Scenario
        The study: a sweep, random moves, or both.
    out_dir : Path
        The study's folder (made if missing); the points go into ``points/``.
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    workers : int, optional
        Worker processes (default: all cores), never more than the points to run.
    progress : ProgressFn, optional
        Called with (done, total, label) as points are resumed or finish.
    force : bool
        Run a point whose PI check fails.
    backend : str
        ``"processes"`` or ``"dask"``.
    scheduler : str, optional
        A running Dask scheduler's address (``dask`` only).
    optimum : bool
        Each point also gets its move's optimum (needs casadi).

    Returns
    -------
    list of dict
        Per point, in study order, its summary (``point.summary_of``, with its ``fingerprint`` and ``index``);
        [] for a study of more than ``KEEP`` points.

    Raises
    ------
    ValueError
        An unknown ``backend``.
    RuntimeError
        ``optimum`` without casadi; with ``dask``, Dask not installed, no Dask scheduler answering at
        ``scheduler``, or the FMUs' bytes lost by the cluster too often.
    WorkerVersionError
        A Dask worker runs another puma-nmtf version.
    SolverUnavailable
        A point's law is NMTF+ and casadi (with fatrop) is missing.
    Terminated
        SIGTERM, in the main thread; the finished points are kept.
    KeyboardInterrupt
        Ctrl-C; the finished points are kept.
    """
    code = code_digest()
    total = s.n_points()
    tag = f"{code}|force={force}|optimum={optimum}"
    points = ((i, a, p, fingerprint(p, tag)) for i, (a, p) in enumerate(s.iter_points()))
    kept: dict[int, dict[str, Any]] | None = {} if total <= KEEP else None
    finished, todo = 0, []

    def finish(i: int, summary: dict[str, Any], label: str | None) -> None:
        nonlocal finished
        finished += 1
        if kept is not None:
            kept[i] = summary
        if progress and label is not None:
            progress(finished, total, label)

    for i, a, p, print_ in points:  # the resumed points up to the first WARM_SAMPLE to run
        done = load_done(out_dir, i, a, print_)
        if done is None:
            todo.append((i, a, p, print_))
            if len(todo) >= WARM_SAMPLE:
                break
        else:
            finish(i, done, None)
    if progress:
        progress(finished, total, "resumed" if finished else "start")
    if todo:
        n_workers = max(1, min(workers or os.cpu_count() or 1, total - finished))
        with StudyFolder.during(out_dir) as study, _terminate_as_interrupt(), \
                open_engine(backend, fmus, n_workers, scheduler, todo, optimum) as engine:
            pending: dict[Any, list[tuple[int, str]]] = {}  # a task -> its points' (index, fingerprint)
            try:
                queue = itertools.chain(((*t, False) for t in todo), ((*t, True) for t in points))
                batch: list[tuple[int, dict[str, Any], Scenario, str]] = []
                slots = engine.slots  # tasks it runs at once: n_workers, or a --scheduler's cluster's threads
                sizer = BatchSizer(engine.BATCH, total, slots)
                # with the optimum, a move's points (one per combination of the swept values) go in one task, so
                # that one worker solves the move's optimum and its other points find it cached, while the other
                # workers solve other moves (apart, two workers would each wait on, or solve, the same one)
                per_move = math.prod(len(v) for v in s.sweep.values()) if optimum and s.random else 1

                def send() -> None:  # the batch as one task
                    pending[engine.submit([(p, a, i) for i, a, p, _ in batch], force, study)] = \
                        [(i, print_) for i, _, _, print_ in batch]
                    batch.clear()

                while True:
                    for i, a, p, print_, unchecked in queue:  # the first todo are known not to be done
                        done = load_done(out_dir, i, a, print_) if unchecked else None
                        if done is not None:
                            finish(i, done, "resumed")
                            continue
                        batch.append((i, a, p, print_))
                        if len(batch) >= sizer.size(i) and (i + 1) % per_move == 0:
                            send()
                            if len(pending) >= IN_FLIGHT * slots:
                                break
                    if batch:  # the study's last points
                        send()
                    if not pending:
                        break
                    for fut in engine.wait_any(pending):
                        ran = engine.result(fut)
                        sizer.ran(len(ran))
                        for (i, print_), (summary, files) in zip(pending.pop(fut), ran, strict=True):
                            summary = {**summary, "fingerprint": print_, "index": i}
                            record(out_dir, i, summary, files)
                            finish(i, summary, summary["label"] + (" (error)" if summary["error"] else ""))
            except BaseException:  # Ctrl-C, SIGTERM or a failure: the finished points are recorded already
                engine.cancel(pending)
                raise
    return [kept[i] for i in sorted(kept)] if kept is not None else []


class Terminated(KeyboardInterrupt):
    """SIGTERM during a sweep, handled as Ctrl-C is."""

    def __init__(self) -> None:
        super().__init__("terminated (SIGTERM)")


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises :class:`Terminated` in this (main) thread while the sweep runs: its workers are stopped
    and the finished points kept, rather than the parent dying and leaving its workers to run on."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(_signum, _frame):
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
