"""Studies: every point of a scenario's sweep (at each of its random moves) on worker processes or a Dask
cluster (:mod:`.engines`), resumable, one table at the end (:mod:`.study`).

Points are made lazily. Each finished point is written at once to ``<out>/points/NNNN/point-NNNNNNN.json`` (with its
assignment and a fingerprint of the point's scenario and of the code that ran it) and its run's files beside it,
so an interrupted study keeps what it finished and a rerun into the same folder only runs what is missing; a point
run with other settings or other code, or that failed, is run again.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from . import results
from .batching import BatchSizer
from .cosim.fmu_cache import FmuCache
from .engines import StudyFolder, run_batch, write_files
from .scenario import RANDOM_KEYS, Scenario, point_label

ProgressFn = Callable[[int, int, str], None]  # (done, total, label)


def _label(assignment: dict[str, Any]) -> str:
    return point_label(assignment) or "base"


def move_of(point: Scenario) -> dict[str, Any]:
    """Which move a point is: start and target (deg), its size (the largest joint change, deg), and the payload
    the arm carries and the one its controller believes (kg)."""
    q0, qf = [math.degrees(v) for v in point.move.q0], [math.degrees(v) for v in point.move.q_target]
    return {"q0_deg": q0, "q_target_deg": qf, "size_deg": max(abs(a - b) for a, b in zip(q0, qf, strict=True)),
            "payload_carried_kg": point.plant.payload_mass, "payload_believed_kg": point.controller.model_payload_mass}


def summary_of(assignment: dict[str, Any], result) -> dict[str, Any]:
    """A point's summary: its assignment and label, its move, error, metrics, T_sync and PI check (and the
    optimum's figures where the study asked for them)."""
    m = result.metrics
    return {
        "assignment": assignment,
        "label": _label(assignment),
        "move": move_of(result.scenario),
        "error": result.recording.error,
        "metrics": m.as_dict() if m else None,
        "T_sync": float(result.recording.columns["T_sync"][0]) if result.recording.t.size else None,
        "pi_check": None if result.pi_design is None else ("passed" if result.pi_design.ok else "FAILED (forced)"),
        **({"optimum": result.verdict.get("optimum")} if result.verdict else {}),
    }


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
    import ctypes
    import ctypes.util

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


def quiet_points() -> None:
    """In a study's worker: the FMUs' warnings stay out of the terminal (hundreds of points each warn of joint
    limits and held torques); errors still show, and every point's summary carries its own. ``nmtf run`` on one
    point shows its warnings."""
    import logging

    logging.getLogger("orchestrator.fmu").setLevel(logging.ERROR)


def _run_points(batch: list[tuple[Scenario, dict[str, Any], int]], fmus: dict[str, Path], force: bool,
                optimum: bool, study: StudyFolder | None) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """A worker process's task: a batch of (point, assignment, index) (see :func:`orchestrator.engines.run_batch`)."""
    return run_batch(batch, fmus, force, _WORKER[0] if _WORKER else None, optimum, study)


class ProcessEngine:
    """Points on local worker processes (forked with the warmed-up FMU cache), one to a task."""

    BATCH = 1  # a task costs the pool well under a millisecond

    def __init__(self, fmus: dict[str, Path], workers: int, cache: FmuCache, optimum: bool = False) -> None:
        self._fmus, self._optimum = fmus, optimum
        self._pool = ProcessPoolExecutor(max_workers=workers, initializer=_start_worker, initargs=(cache,))

    def submit(self, batch: list[tuple[Scenario, dict[str, Any], int]], force: bool,
               study: StudyFolder | None = None) -> Any:
        return self._pool.submit(_run_points, batch, self._fmus, force, self._optimum, study)

    @staticmethod
    def wait_any(pending: dict[Any, Any]) -> set:
        return wait(pending, return_when=FIRST_COMPLETED)[0]

    @staticmethod
    def result(fut: Any) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
        return fut.result()

    def cancel(self, pending: Any) -> None:
        """Nothing queued starts, and no running point goes on writing."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        children = multiprocessing.active_children()
        for child in children:
            child.terminate()
        for child in children:
            child.join(2.0)
            if child.is_alive():
                child.kill()

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def warm_up(fmus: dict[str, Path], todo: list[Scenario], cache: FmuCache) -> None:
    """Do here, once, what several points would each do, before the workers start: forked workers (the
    default on Linux) inherit it. That is importing what a point needs (about 1 s per worker here when the
    caller had not imported the runner yet), unpacking the FMUs and importing their code, and every PI
    design that more than one point needs (about 90 ms each; a design only one point needs is left to it).
    The FMUs go into ``cache``, which the workers are given."""
    from . import design, runner  # noqa: F401  (runner: for the workers to inherit)
    from .cosim import master
    from .mapping import design_inputs

    with contextlib.suppress(Exception):  # only a head start: a point that fails reports it itself
        master.preload(fmus, cache)
    shared = Counter(design_inputs(p) for p in todo)
    for inputs, count in shared.items():
        if count > 1:
            with contextlib.suppress(Exception):
                design.design_pi(*inputs)


def code_digest() -> str:
    """sha256 over the sources of the packages that make up the FMUs and the loop."""
    import importlib.util

    h = hashlib.sha256()
    for package in ("puma_plant", "nmtf_controller", "nmtf_fmi", "orchestrator"):
        spec = importlib.util.find_spec(package)
        root = Path(next(iter(spec.submodule_search_locations)))  # type: ignore[union-attr]
        for path in sorted(root.rglob("*")):
            if path.suffix in (".py", ".toml") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def fingerprint(point: Scenario, code: str) -> str:
    return hashlib.sha256(f"{point.identity()!r}|{code}".encode()).hexdigest()


def point_file(out_dir: Path, index: int) -> Path:
    """Point ``index``'s summary: ``points/<index // 1000>/point-<index>.json``, zero-padded so that a million
    points sort and no folder holds more than a thousand."""
    return out_dir / "points" / f"{index // 1000:04d}" / f"point-{index:07d}.json"


def point_folder(out_dir: Path, index: int) -> Path:
    """The folder of point ``index``'s run files, beside its summary (:func:`point_file`)."""
    return point_file(out_dir, index).with_suffix("")


def load_done(out_dir: Path, index: int, assignment: dict[str, Any], print_: str) -> dict[str, Any] | None:
    """A finished point from an earlier run, if it is the same point, ran the same code and had no error."""
    path = point_file(out_dir, index)
    if not path.is_file():
        return None
    try:
        done = json.loads(path.read_text())
        problem = None if isinstance(done, dict) else f"it holds a JSON {type(done).__name__}, not a point's summary"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        done, problem = None, f"it cannot be read ({type(exc).__name__}: {exc})"
    if problem is None and not {"assignment", "fingerprint", "error", "metrics"} <= set(done):
        problem = f"it lacks {', '.join(sorted({'assignment', 'fingerprint', 'error', 'metrics'} - set(done)))}"
    if problem is not None:
        print(f"nmtf sweep: warning: {path}: not a point file ({problem}); the point runs again", file=sys.stderr)
        return None
    same = done.get("assignment") == json.loads(json.dumps(assignment)) and done.get("fingerprint") == print_
    return done if same and done.get("error") is None else None


IN_FLIGHT = 4  # tasks (batches of points) queued per worker: the study is made as it runs, never all at once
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
    second of work: :mod:`.batching`) per worker are queued, so memory stays flat whatever the study's size. A
    point whose PI check fails is refused (its summary carries the error) unless ``force``. Workers that see
    ``out_dir`` write their points' files into it themselves (:class:`.engines.StudyFolder`).
    ``backend``: ``processes`` (local worker processes) or ``dask`` (``orchestrator.engines``; ``scheduler``: a
    running scheduler's address, else a LocalCluster of ``workers`` processes). ``optimum``: each point also gets
    its move's coupled time-fuel optimum and the ratios J/J_opt, T/T_opt (extra ``optimal``; cached per move)."""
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
                _engine(backend, fmus, n_workers, scheduler, todo, optimum) as engine:
            pending: dict[Any, list[tuple[int, str]]] = {}  # a task -> its points' (index, fingerprint)
            try:
                queue = itertools.chain(((*t, False) for t in todo), ((*t, True) for t in points))
                batch: list[tuple[int, dict[str, Any], Scenario, str]] = []
                sizer = BatchSizer(engine.BATCH, total, n_workers)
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
                            if len(pending) >= IN_FLIGHT * n_workers:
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
                            _record(out_dir, i, summary, files)
                            finish(i, summary, summary["label"] + (" (error)" if summary["error"] else ""))
            except BaseException:  # Ctrl-C, SIGTERM or a failure: the finished points are recorded already
                engine.cancel(pending)
                raise
    return [kept[i] for i in sorted(kept)] if kept is not None else []


def _record(out_dir: Path, index: int, summary: dict[str, Any], files: dict[str, bytes]) -> None:
    """A finished point: the files its run wrote into its folder (those its worker did not write there itself),
    then its summary (which marks it done). A temporary left by an attempt killed mid-write goes."""
    folder = point_folder(out_dir, index)
    write_files(folder, files)
    for stray in folder.glob(".*"):
        stray.unlink(missing_ok=True)
    results.write_json(point_file(out_dir, index), summary)


@contextlib.contextmanager
def _engine(backend: str, fmus: dict[str, Path], workers: int, scheduler: str | None, todo: list,
            optimum: bool) -> Iterator[Any]:
    from .engines import BACKENDS, dask_engine

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if optimum:
        import importlib.util

        if importlib.util.find_spec("casadi") is None:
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


def iter_summaries(out_dir: Path, s: Scenario) -> Iterator[dict[str, Any]]:
    """The summaries of a finished study, in study order, read one at a time from its point files."""
    for i in range(s.n_points()):
        path = point_file(out_dir, i)
        if path.is_file():
            yield json.loads(path.read_text())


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


TABLE_COLUMNS = (
    ("overshoot j1 (%)", lambda m: m["overshoot_pct"][0]),
    ("overshoot j2 (%)", lambda m: m["overshoot_pct"][1]),
    ("overshoot j3 (%)", lambda m: m["overshoot_pct"][2]),
    ("settling 2% (s)", lambda m: m["settling_time_2pct"]),
    ("settling 0.5 deg (s)", lambda m: m["settling_time_half_deg"]),
    ("time to rest (s)", lambda m: m["time_to_rest"]),
    ("fuel to rest (N m s)", lambda m: m.get("fuel_to_rest")),
    ("J to rest (N m s)", lambda m: m["cost_to_rest"]),
    ("peak |u|/u_max", lambda m: max(m["peak_torque_ratio"])),
)


def fmt(v: Any) -> str:
    """A table cell: a float to 4 significant digits, "-" for none or not finite."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


MOVE_COLUMNS = (  # which move a point is (its summary's "move")
    *((f"q0 j{j + 1} (deg)", lambda mv, j=j: mv["q0_deg"][j]) for j in range(3)),
    *((f"q_target j{j + 1} (deg)", lambda mv, j=j: mv["q_target_deg"][j]) for j in range(3)),
    ("move size (deg)", lambda mv: mv["size_deg"]),
    ("payload carried (kg)", lambda mv: mv["payload_carried_kg"]),
    ("payload believed (kg)", lambda mv: mv["payload_believed_kg"]),
)
OPTIMUM_COLUMNS = (("J_opt (N m s)", "J_opt"), ("T_opt (s)", "T_opt"), ("J/J_opt", "J_ratio"), ("T/T_opt", "T_ratio"))
TABLE_HEADER = ["#", "point", *(name for name, _ in MOVE_COLUMNS), *(name for name, _ in TABLE_COLUMNS),
                "T_sync (s)", *(name for name, _ in OPTIMUM_COLUMNS), "error"]


def table_row(s: dict[str, Any], index: int) -> list[Any]:
    """Point ``index``'s row of the study's table (columns :data:`TABLE_HEADER`; the optimum's columns empty
    where the study did not solve it)."""
    m, mv, opt = s["metrics"], s.get("move"), s.get("optimum") or {}
    return [index, s["label"], *((f(mv) if mv else None) for _, f in MOVE_COLUMNS),
            *((f(m) if m else None) for _, f in TABLE_COLUMNS), s.get("T_sync"),
            *(opt.get(key) for _, key in OPTIMUM_COLUMNS), s["error"] or ""]


FIXED = ("controller.lam", "controller.sample_period", "controller.eta", "controller.variant", "controller.law",
         "controller.model_payload_mass", "plant.payload_mass", "run.coupling")  # shown above a sweep's table


def fixed_settings(s: Scenario) -> str:
    """The settings every point of ``s`` shares (of those in :data:`FIXED`), as one line: neither a swept key nor
    one the random moves set (their payloads are named instead)."""
    values: dict[str, Any] = {}
    for key in FIXED:
        if key not in s.sweep and not (s.random is not None and key in RANDOM_KEYS):
            table, _, name = key.partition(".")
            values[key] = getattr(getattr(s, table), name)
    line = point_label(values)
    if s.random is not None:
        payloads = ", ".join(f"{v:g}" for v in s.random.payload_mass)
        line += (f"; {s.random.moves} random moves (seed {s.random.seed}), each carrying one of [{payloads}] kg, "
                 "known to the controller")
    return line


def write_table(out_dir: Path, s: Scenario, summaries: Iterable[dict[str, Any]],
                markdown: bool = True) -> list[Path]:
    """The study's table as CSV, streamed from ``summaries``, (``markdown``) as Markdown, with the scenario's
    title and fixed settings above it, and as Parquet where pyarrow is installed (the ``parquet`` extra)."""
    rows = (table_row(x, x.get("index", i)) for i, x in enumerate(summaries))
    files = write_markdown_csv(out_dir, f"{s.name}_table", TABLE_HEADER, rows,
                               [f"## {s.name}: {s.description}", "", f"Fixed: {fixed_settings(s)}.", ""], markdown)
    parquet = write_parquet(files[0])
    return files if parquet is None else [*files, parquet]


TEXT_COLUMNS = ("point", "error")  # the table's other columns are numbers (empty: none; "#" an integer)


def write_parquet(csv_path: Path) -> Path | None:
    """The study table ``csv_path`` as ``.parquet`` beside it, converted in batches (memory stays flat for any
    study size), typed: the point and error as text, every other column float64 with nulls where the CSV is
    empty. None when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ImportError:
        return None
    types = {name: pa.string() if name in TEXT_COLUMNS else pa.int64() if name == "#" else pa.float64()
             for name in TABLE_HEADER}
    options = pacsv.ConvertOptions(column_types=types, strings_can_be_null=False)
    path = csv_path.with_suffix(".parquet")
    with results.atomic(path, binary=True) as f:
        reader = pacsv.open_csv(csv_path, convert_options=options)
        with pq.ParquetWriter(f, reader.schema) as writer:
            for batch in reader:
                writer.write_batch(batch)
    return path


def write_markdown_csv(out_dir: Path, stem: str, header: list[str], rows: Iterable[list[Any]],
                       preamble: Sequence[str] = (), markdown: bool = True) -> list[Path]:
    """``<stem>.csv`` (the rows written as they come) and, with ``markdown``, ``<stem>.md`` (``preamble`` above)."""
    import csv

    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out_dir / f"{stem}.csv", out_dir / f"{stem}.md"
    lines = [*preamble, "| " + " | ".join(h.replace("|", "\\|") for h in header) + " |", "|" + "---|" * len(header)]
    with results.atomic(csv_path, newline="") as f:  # a literal | in a header would split its Markdown column
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow(["" if v is None else v for v in r])
            if markdown:
                lines.append("| " + " | ".join(fmt(v) for v in r) + " |")
    if not markdown:
        return [csv_path]
    with results.atomic(md_path) as f:
        f.write("\n".join(lines) + "\n")
    return [csv_path, md_path]
