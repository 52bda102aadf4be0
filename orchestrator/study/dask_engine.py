"""Points on a Dask cluster (``--backend dask``; the ``dask`` extra).

``scheduler`` is the address of a running scheduler (``dask scheduler``, workers started with
``dask worker ADDRESS`` on any machine that has puma-nmtf installed at the same version); without one a
``LocalCluster`` of ``workers`` processes is started and stopped with the study. The FMUs travel to the workers
as bytes, once (scattered to every worker); a worker unpacks them into a folder of its own and keeps them and
their loaded libraries for every point it runs. A worker of another puma-nmtf version refuses the point with
one line naming both versions. Dask itself is imported when an engine is made (it is an optional extra).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import logging
import multiprocessing
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from ..cosim.fmu_cache import FmuCache
from .folder import StudyFolder
from .point import quiet_points, run_batch, warm_up

MAX_RESCUES = 20  # times a study re-sends the FMUs' bytes after the cluster lost them, before it gives up
VERSION = importlib.metadata.version("puma-nmtf")


class WorkerVersionError(RuntimeError):
    """A Dask worker runs another puma-nmtf than the study."""


_DASK_WORKER: dict[str, Any] = {}  # in a Dask worker: digest of the FMU bytes -> (fmus, FmuCache)


def _dask_points(blobs: dict[str, tuple[str, bytes]], digest: str, batch: list[tuple[Any, dict[str, Any], int]],
                 force: bool, version: str, optimum: bool = False, study: StudyFolder | None = None
                 ) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """A Dask task: a batch of points (point, assignment, index) (:func:`run_batch`), on the FMUs given as bytes,
    whose sha256 is ``digest`` (unpacked once per worker process)."""
    if version != VERSION:
        raise WorkerVersionError(f"this Dask worker has puma-nmtf {VERSION}, the study needs {version}: install "
                                 "the same version on every worker")
    quiet_points()
    fmus, cache = _worker_fmus(blobs, digest)
    return run_batch(batch, fmus, force, cache, optimum, study)


def _worker_fmus(blobs: dict[str, tuple[str, bytes]], digest: str) -> tuple[dict[str, Path], Any]:
    """This process's copy of the FMUs ``blobs`` (key -> path) and the cache it runs them with, made once."""
    if digest not in _DASK_WORKER:
        cache = FmuCache()
        folder = cache.scratch_folder()  # removed with the cache's copies when this process exits
        fmus = {}
        for key, (name, data) in blobs.items():
            (folder / name).write_bytes(data)
            fmus[key] = folder / name
        _DASK_WORKER[digest] = (fmus, cache)
    return _DASK_WORKER[digest]


@contextlib.contextmanager
def _quiet_logger(name: str) -> Iterator[None]:
    """Logger ``name`` at ERROR: its records are dropped before any handler sees them. A nanny forks its worker
    from one of its threads while the event loop thread runs: had that thread been writing a record through a
    handler (``silence_logs`` quiets only Dask's own handlers, not the root's of a host or of pytest), the
    child would inherit the stream's lock held, and hang at its own first record."""
    logger = logging.getLogger(name)
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def blobs_digest(blobs: dict[str, tuple[str, bytes]]) -> str:
    """sha256 of the FMUs' bytes: which unpacked copy a worker uses.

    Parameters
    ----------
    blobs : dict of str to (str, bytes)
        FMU key -> (file name, content).

    Returns
    -------
    str
        The hex digest.
    """
    return hashlib.sha256(b"".join(data for _, data in sorted(blobs.values()))).hexdigest()


def _distributed() -> Any:
    """``dask.distributed``, or RuntimeError saying how to install it."""
    try:
        import distributed  # here: the dask extra, loaded only when a Dask engine is made
    except ImportError as exc:
        raise RuntimeError("--backend dask needs Dask: pip install 'puma-nmtf[dask]' (dask.distributed)") from exc
    return distributed


class DaskEngine:
    """Points on a Dask cluster, up to ``BATCH`` to a task (about a second's worth: ``orchestrator.batching``):
    ``submit`` returns a distributed future; ``wait_any`` waits for one."""

    BATCH = 32  # points per task at most: a task's result (32 x ~135 kB for random-200) stays a few MB

    def __init__(self, fmus: dict[str, Path], workers: int, scheduler: str | None = None,
                 optimum: bool = False, todo: Sequence[Any] = ()) -> None:
        """``todo``: the first points to run, for the warm-up of a local cluster (see ``_local_cluster``)."""
        self._optimum = optimum
        distributed = _distributed()
        self._bytes = {key: (Path(path).name, Path(path).read_bytes()) for key, path in fmus.items()}
        self._digest = blobs_digest(self._bytes)
        self._stack = contextlib.ExitStack()
        self._cluster = None
        if scheduler is None:
            self._cluster = self._local_cluster(workers, todo)
            self.client = distributed.Client(self._cluster)
            self.slots = workers  # tasks at once: the LocalCluster's processes, one thread each
        else:
            self.client = connect_scheduler(distributed.Client, scheduler)
            self.slots = cluster_threads(self.client)  # the cluster's, not this machine's cores
        self._scatter()
        self._args: dict[Any, tuple[list, bool, StudyFolder | None]] = {}  # future -> what it runs, to run it again
        self._rescues = 0

    def _local_cluster(self, workers: int, todo: Sequence[Any]) -> Any:
        """A LocalCluster of ``workers`` processes, forked where the platform can fork, as the processes engine's
        workers are: after this process has done once what every worker would (imports, the FMUs unpacked and
        loaded, the PI designs several of ``todo`` share; :func:`.point.warm_up`). That saves each worker
        about 1 s of starting here, where Dask's default (spawn) starts every worker afresh. The settings stay
        for the cluster's life, so a worker the nanny restarts is forked too."""
        import dask  # here: the dask extra (its configuration), loaded only when a Dask engine is made

        settings: dict[str, Any] = {
            # no statistical profiler in the workers: it samples every thread's stack each 10 ms, for a dashboard
            # this cluster does not have
            "distributed.worker.profile.enabled": False,
            # every server (scheduler, nannies, workers) wakes each 20 ms to time its own event loop, and each
            # 0.5 s to poll psutil for a dashboard: CPU taken from the points (docs/performance.md, "Dask")
            "distributed.admin.tick.interval": "1s",
            "distributed.admin.system-monitor.interval": "5s",
            # a worker's memory monitor woke its event loop 10 times a second, each time taking the GIL from the
            # point being run (docs/performance.md, "Dask"); spilling, pausing and the nanny's 95 % kill then act
            # within a second instead of 0.1 s
            "distributed.worker.memory.monitor-interval": "1s",
        }
        if "fork" in multiprocessing.get_all_start_methods():
            fmus, cache = _worker_fmus(self._bytes, self._digest)
            warm_up(fmus, todo, cache)
            settings["distributed.worker.multiprocessing-method"] = "fork"
            self._stack.enter_context(_quiet_logger("distributed"))
        self._stack.enter_context(dask.config.set(settings))
        return _distributed().LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=40)

    def _scatter(self) -> None:
        # hash=False: keys of this study's own (content-hashed keys are shared with an earlier study's client on
        # the same cluster, whose close would release them under this one)
        self._blobs = self.client.scatter(self._bytes, broadcast=True, hash=False)

    def submit(self, batch: list[tuple[Any, dict[str, Any], int]], force: bool,
               study: StudyFolder | None = None) -> Any:
        """A Dask task of the points of ``batch`` on the scattered FMUs (its arguments kept, to send it again).

        Parameters
        ----------
        batch : list of (Scenario, dict, int)
            (point, assignment, index in the study) per point.
        force : bool
            Run a point even if its PI design fails its check.
        study : StudyFolder, optional
            The study's folder, into which a worker that sees it writes the points' files.

        Returns
        -------
        distributed.Future
            Of the batch's (summary, files) per point.
        """
        fut = self.client.submit(_dask_points, self._blobs, self._digest, batch, force, VERSION, self._optimum,
                                 study, pure=False)
        self._args[fut] = (batch, force, study)
        return fut

    def wait_any(self, pending: dict[Any, Any]) -> set:
        """The futures of ``pending`` that are done. A batch whose FMU bytes were lost with the workers that held
        them ("lost dependencies") is submitted again, the bytes scattered afresh: its entry in ``pending`` is
        moved to the new future.

        Parameters
        ----------
        pending : dict
            Future -> what the run loop keeps for it; changed in place where a batch is sent again.

        Returns
        -------
        set
            The done futures.

        Raises
        ------
        RuntimeError
            The cluster lost the FMUs' bytes more than ``MAX_RESCUES`` times in the study.
        """
        distributed = _distributed()
        while True:
            try:
                done = set(distributed.wait(list(pending), return_when="FIRST_COMPLETED").done)
            except distributed.client.FuturesCancelledError:
                self._rescues += 1
                if self._rescues > MAX_RESCUES:
                    raise RuntimeError(f"the Dask cluster lost the FMUs' bytes {MAX_RESCUES} times: is it losing "
                                       "workers?") from None
                self._scatter()
                for fut in [f for f in pending if f.cancelled()]:
                    pending[self.submit(*self._args.pop(fut))] = pending.pop(fut)
                continue
            return done

    def result(self, fut: Any) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
        """A finished batch's (summary, files) per point. A result lost with its worker before it was gathered is
        computed again (up to twice); an error of a point itself, or of the worker's version, is raised.

        Parameters
        ----------
        fut : distributed.Future
            A done future of :meth:`submit`.

        Returns
        -------
        list of (dict, dict of str to bytes)
            Per point, in the batch's order.

        Raises
        ------
        WorkerVersionError
            The worker runs another puma-nmtf version than the study.
        Exception
            What a point raised, or the loss of the result a third time (the first time for a future whose batch
            this engine does not hold).
        """
        args = self._args.pop(fut, None)
        for attempt in range(3):
            try:
                return fut.result()
            except WorkerVersionError:
                raise
            except Exception:
                if args is None or attempt == 2 or fut.status == "error":  # "error": the point itself raised
                    raise
                fut = self.submit(*args)
                del self._args[fut]  # this call owns it
        raise AssertionError("unreachable")

    def cancel(self, pending: Any) -> None:
        """The futures of ``pending`` cancelled on the cluster (an error in doing so is ignored).

        Parameters
        ----------
        pending : Any
            The futures still pending.
        """
        with contextlib.suppress(Exception):
            self.client.cancel(list(pending))

    def close(self) -> None:
        """The client closed, then the LocalCluster this engine started (errors ignored); Dask's settings restored."""
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
        self._stack.close()


def cluster_threads(client: Any) -> int:
    """The threads of the workers connected to ``client``'s scheduler now: how many tasks the cluster runs at once
    (at least 1: a cluster whose workers have not joined yet counts as one).

    Parameters
    ----------
    client : distributed.Client
        Connected to the scheduler.

    Returns
    -------
    int
        The sum of the workers' ``nthreads``, at least 1.
    """
    return max(1, sum(client.nthreads().values()))


SCHEDULER_TIMEOUT = 15.0  # s: to connect to a --scheduler and hear it answer as one


def connect_scheduler(client_class: Any, address: str) -> Any:
    """A Dask client of the scheduler at ``address``, or RuntimeError naming the address and the bound: a server
    that accepts and never answers hung the sweep for good, and an HTTP server gave "Unable to allocate 3.07 EiB"
    (its reply read as a frame length) (issue 32 H3, P4).

    Parameters
    ----------
    client_class : type
        ``distributed.Client``, or a stand-in.
    address : str
        The scheduler's address (``tcp://host:8786``).

    Returns
    -------
    distributed.Client
        Connected to the scheduler.

    Raises
    ------
    RuntimeError
        No answer within ``SCHEDULER_TIMEOUT`` (15 s; an OSError or TimeoutError included), or a reply that is not
        a Dask scheduler's.
    Exception
        Any other error of ``client_class``, as it was raised.
    """
    got: dict[str, Any] = {}

    def attempt() -> None:  # Dask's own timeout covers the connect, not a handshake that never comes
        try:
            got["client"] = client_class(address, timeout=SCHEDULER_TIMEOUT)
        except BaseException as exc:  # reported below, in the caller's thread
            got["error"] = exc

    worker = threading.Thread(target=attempt, name="connect-scheduler", daemon=True)
    worker.start()
    worker.join(SCHEDULER_TIMEOUT + 1.0)
    exc = got.get("error")
    if worker.is_alive() or isinstance(exc, OSError | TimeoutError):
        detail = f": {type(exc).__name__}: {exc}" if exc is not None else " (no answer)"
        raise RuntimeError(f"--scheduler {address}: no Dask scheduler answered within {SCHEDULER_TIMEOUT:g} s "
                           f"(dask_engine.SCHEDULER_TIMEOUT){detail}")
    if isinstance(exc, MemoryError | ValueError | TypeError | EOFError):  # what a non-Dask reply decodes to
        raise RuntimeError(f"--scheduler {address}: the server there is not a Dask scheduler (its reply could not "
                           f"be read: {type(exc).__name__})")
    if exc is not None:
        raise exc
    return got["client"]


@contextlib.contextmanager
def dask_engine(fmus: dict[str, Path], workers: int, scheduler: str | None, optimum: bool = False,
                todo: Sequence[Any] = ()) -> Iterator[DaskEngine]:
    """A :class:`DaskEngine`, closed when the study ends however it ends.

    Parameters
    ----------
    fmus : dict of str to Path
        ``{"plant": path, "controller": path}``.
    workers : int
        Processes of the LocalCluster (unused with a ``scheduler``).
    scheduler : str or None
        A running Dask scheduler's address; None: a LocalCluster.
    optimum : bool
        Each point also solves its move's coupled time-fuel optimum.
    todo : sequence of Scenario
        The first points to run, for the LocalCluster's warm-up.

    Yields
    ------
    DaskEngine
        Connected, the FMUs scattered to every worker.

    Raises
    ------
    RuntimeError
        Dask is not installed, or no Dask scheduler answers at ``scheduler`` (:func:`connect_scheduler`).
    """
    engine = DaskEngine(fmus, workers, scheduler, optimum, todo)
    try:
        yield engine
    finally:
        engine.close()
