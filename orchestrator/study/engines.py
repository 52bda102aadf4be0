"""Where a study's points run: local worker processes (``processes``, the default) or a Dask cluster (``dask``,
:mod:`.dask_engine`), behind one :class:`Engine` protocol.

Both take a batch of points (scenario, assignment and index in the study) and give back each one's summary. The
files its run wrote (a ``random-200`` point's CSV is ~135 kB) go straight into the point's folder from the worker
that ran it when that worker sees the study's folder (:class:`.folder.StudyFolder`: always on this machine), else
they travel back with the summary. The run loop (:func:`.loop.run_sweep`) writes the summary, which marks the point
done, so a point is recorded once, by the parent, whichever worker ran it and however often (Dask runs a point
again elsewhere when its worker dies; each file is written whole or not at all). A point's run is a pure function
of the point and the code, so both engines give the same results bit for bit.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib.util
import os
import signal
import sys
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

from ..cosim.fmu_cache import FmuCache
from ..scenario import Scenario
from .dask_engine import dask_engine
from .folder import StudyFolder
from .point import quiet_points, run_batch, warm_up

BACKENDS = ("processes", "dask")

Batch = list[tuple[Scenario, dict[str, Any], int]]  # (point, assignment, index in the study)
Ran = list[tuple[dict[str, Any], dict[str, bytes]]]  # per point: (summary, {file name: bytes} not yet written)


class Engine(Protocol):
    """What the run loop needs of an engine: tasks of up to ``BATCH`` points, submitted, waited for, collected;
    ``slots`` tasks run at once (the loop keeps ``loop.IN_FLIGHT`` per slot queued)."""

    BATCH: int
    slots: int

    def submit(self, batch: Batch, force: bool, study: StudyFolder | None = None) -> Any:
        """A task of the points of ``batch``.

        Parameters
        ----------
        batch : Batch
            (point, assignment, index in the study) per point.
        force : bool
            Run a point even if its PI design fails its check.
        study : StudyFolder, optional
            The study's folder, into which a worker that sees it writes the points' files.

        Returns
        -------
        Any
            The task's future.
        """
        ...

    def wait_any(self, pending: dict[Any, Any]) -> set:
        """The tasks of ``pending`` that are done, after waiting for at least one.

        Parameters
        ----------
        pending : dict
            Future -> what the run loop keeps for it.

        Returns
        -------
        set
            The done futures.
        """
        ...

    def result(self, fut: Any) -> Ran:
        """A finished task's points.

        Parameters
        ----------
        fut : Any
            A done future of :meth:`submit`.

        Returns
        -------
        Ran
            (summary, files not yet written) per point, in the batch's order.

        Raises
        ------
        Exception
            What the task raised (a point's own failure is in its summary's ``error`` instead).
        """
        ...

    def cancel(self, pending: Any) -> None:
        """Stop the study's tasks: nothing queued starts, no running point goes on writing.

        Parameters
        ----------
        pending : Any
            The futures still pending.
        """
        ...

    def close(self) -> None:
        """Release the engine's workers at the study's end."""
        ...


_WORKER: list[FmuCache] = []  # in a worker process: the FMU cache it was started with (see _start_worker)


def _start_worker(cache: FmuCache) -> None:
    """A worker's initializer: it owns ``cache`` for every point it runs (forked: the warmed-up one). SIGTERM
    kills it (the parent's handler, inherited through fork, would make it an interrupt the FMUs catch). The
    FMUs' warnings are kept out of the terminal (:func:`quiet_points`)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()
    quiet_points()
    _WORKER[:] = [cache]


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies, however it dies (kill -9 included: the
    pool's own clean-up never runs then, and its workers stayed alive with parent 1, issue 32 H5). Linux only;
    elsewhere nothing is done. A parent already gone by now is caught at once."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request: nobody would ever collect this worker
        os._exit(1)


def _run_points(batch: list[tuple[Scenario, dict[str, Any], int]], fmus: dict[str, Path], force: bool,
                optimum: bool, study: StudyFolder | None) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """A worker process's task: a batch of (point, assignment, index) (see :func:`.point.run_batch`)."""
    return run_batch(batch, fmus, force, _WORKER[0] if _WORKER else None, optimum, study)


class ProcessEngine:
    """Points on local worker processes (forked with the warmed-up FMU cache), one to a task."""

    BATCH = 1  # a task costs the pool well under a millisecond

    def __init__(self, fmus: dict[str, Path], workers: int, cache: FmuCache, optimum: bool = False) -> None:
        self._fmus, self._optimum = fmus, optimum
        self.slots = workers  # tasks at once: one per worker process
        self._pool = ProcessPoolExecutor(max_workers=workers, initializer=_start_worker, initargs=(cache,))

    def submit(self, batch: list[tuple[Scenario, dict[str, Any], int]], force: bool,
               study: StudyFolder | None = None) -> Any:
        """A worker's task: the points of ``batch`` (:func:`.point.run_batch`).

        Parameters
        ----------
        batch : list of (Scenario, dict, int)
            (point, assignment, index in the study) per point.
        force : bool
            Run a point even if its PI design fails its check.
        study : StudyFolder, optional
            The study's folder, into which the worker writes the points' files where it sees it.

        Returns
        -------
        concurrent.futures.Future
            Of the batch's (summary, files) per point.

        Raises
        ------
        concurrent.futures.process.BrokenProcessPool
            A worker of the pool died earlier (the pool takes no more tasks).
        """
        return self._pool.submit(_run_points, batch, self._fmus, force, self._optimum, study)

    @staticmethod
    def wait_any(pending: dict[Any, Any]) -> set:
        """The futures of ``pending`` that are done, after waiting for the first.

        Parameters
        ----------
        pending : dict
            Future -> what the run loop keeps for it.

        Returns
        -------
        set
            The done futures.
        """
        return wait(pending, return_when=FIRST_COMPLETED)[0]

    @staticmethod
    def result(fut: Any) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
        """A finished batch's (summary, files) per point, as its worker returned them.

        Parameters
        ----------
        fut : concurrent.futures.Future
            A done future of :meth:`submit`.

        Returns
        -------
        list of (dict, dict of str to bytes)
            Per point, in the batch's order.

        Raises
        ------
        concurrent.futures.process.BrokenProcessPool
            Its worker died (killed, or out of memory).
        Exception
            What the task raised in the worker (``SolverUnavailable`` for NMTF+ without casadi, say).
        """
        return fut.result()

    def cancel(self, pending: Any) -> None:
        """Nothing queued starts, and no running point goes on writing.

        Parameters
        ----------
        pending : Any
            Unused: the whole pool is shut down, and its worker processes terminated (only those: another child
            process of this one, a Dask LocalCluster's worker, say, is left alone).
        """
        # the pool's own workers, taken before shutdown() drops its table of them (a private attribute, there since
        # Python 3.2; there is no public way to reach a pool's processes)
        children = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for child in children:
            child.terminate()
        for child in children:
            child.join(2.0)
            if child.is_alive():
                child.kill()

    def close(self) -> None:
        """Shut the pool down once the tasks already submitted are done."""
        self._pool.shutdown(wait=True)


@contextlib.contextmanager
def open_engine(backend: str, fmus: dict[str, Path], workers: int, scheduler: str | None, todo: list,
                optimum: bool) -> Iterator[Engine]:
    """The engine ``backend`` names (:data:`BACKENDS`), warmed up for the first points ``todo`` (index,
    assignment, point, fingerprint), closed when the study ends.

    Parameters
    ----------
    backend : str
        ``"processes"`` or ``"dask"``.
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    workers : int
        Worker processes (with ``dask``, of the LocalCluster; unused with a ``scheduler``).
    scheduler : str or None
        A running Dask scheduler's address (``dask`` only); None: a LocalCluster.
    todo : list of (int, dict, Scenario, str)
        The first points to run.
    optimum : bool
        Each point also solves its move's coupled time-fuel optimum (needs casadi).

    Yields
    ------
    Engine
        A ``ProcessEngine`` or a ``DaskEngine``.

    Raises
    ------
    ValueError
        An unknown ``backend``.
    RuntimeError
        ``optimum`` without casadi; with ``dask``, Dask not installed or no Dask scheduler answering at
        ``scheduler`` (:func:`.dask_engine.connect_scheduler`).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if optimum and importlib.util.find_spec("casadi") is None:
        raise RuntimeError("--optimum needs casadi: pip install -e '.[optimal]'")
    if backend == "dask":
        with dask_engine(fmus, workers, scheduler, optimum, [p for _, _, p, _ in todo]) as engine:
            yield engine
        return
    cache = FmuCache()
    warm_up(fmus, [p for _, _, p, _ in todo], cache)
    engine = ProcessEngine(fmus, workers, cache, optimum)
    try:
        yield engine
    finally:
        engine.close()
