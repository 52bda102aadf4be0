"""The Dask engine (``nmtf sweep --backend dask``): the same files bit for bit as the processes engine, nothing lost
or counted twice when a worker dies mid-study, an interrupted study resumes, and a worker of another version
refuses with one line naming both."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from orchestrator import results, scenario
from orchestrator.study import dask_engine, folder, loop, point

distributed = pytest.importorskip("distributed", reason="the Dask engine needs the 'dask' extra (CI installs it)")


def _study(tmp_path: Path, moves: int = 20) -> scenario.Scenario:
    return scenario.load("random-200", [f"random.moves={moves}", "run.end_time=0.6"])


def _same(a: list, b: list) -> bool:
    """Summaries equal as written (NaN is null in JSON, and NaN != NaN in Python)."""
    return json.dumps(results.json_ready(a)) == json.dumps(results.json_ready(b))


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted((folder / "points").rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def cluster():
    """A running cluster for the studies (each study's engine is its own client of it)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c:
        yield c


@pytest.fixture(scope="module")
def processes_run(fmus, tmp_path_factory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("processes")
    return out, loop.run_sweep(_study(out), out, fmus, workers=2)


def test_a_local_cluster_gives_the_processes_engines_files_bit_for_bit(fmus, tmp_path, processes_run) -> None:
    reference, summaries = processes_run
    out = tmp_path / "dask"
    got = loop.run_sweep(_study(out), out, fmus, workers=2, backend="dask")
    assert _same(got, summaries) and len(got) == 20
    assert _files(out) == _files(reference)
    assert not (out / folder.StudyFolder.NAME).exists()  # the token lives as long as the study runs


def test_a_worker_that_cannot_see_the_studys_folder_sends_the_files_back(fmus, tmp_path) -> None:
    """On another machine the study's folder is not there, or is another folder of the same name (its token
    differs): the files travel back with the summary. Where the worker sees it, it writes them there itself."""
    assignment, p = next(iter(_study(tmp_path, moves=1).iter_points()))
    seen = folder.StudyFolder.create(tmp_path / "study")
    elsewhere = folder.StudyFolder(seen.path, "another folder of the same name")
    [(summary, files)] = point.run_batch([(p, assignment, 7)], fmus, False, None, False, elsewhere)
    dest = seen.point_folder(7)
    assert "random-200.csv" in files and not dest.exists()
    [(again, none)] = point.run_batch([(p, assignment, 7)], fmus, False, None, False, seen)
    assert none == {} and {f.name: f.read_bytes() for f in dest.iterdir()} == files
    assert _same([again], [summary])


def test_a_worker_that_dies_mid_study_loses_nothing_and_counts_nothing_twice(fmus, tmp_path, cluster,
                                                                            processes_run) -> None:
    c = cluster
    with distributed.Client(c) as client:
        pids = list(client.run(os.getpid).values())
    seen: list[int] = []

    def progress(done: int, total: int, label: str) -> None:
        seen.append(done)
        if done == 3:
            os.kill(pids[0], signal.SIGKILL)  # the nanny starts another; its points run again elsewhere

    out = tmp_path / "killed"
    got = loop.run_sweep(_study(out), out, fmus, workers=2, progress=progress, backend="dask",
                          scheduler=c.scheduler_address)
    assert seen == list(range(21))  # start, then each point once
    assert _same(got, processes_run[1]) and _files(out) == _files(processes_run[0])


def test_an_interrupted_dask_study_resumes(fmus, tmp_path, cluster, processes_run) -> None:
    c = cluster
    out = tmp_path / "interrupted"

    def stop(done: int, total: int, label: str) -> None:
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        loop.run_sweep(_study(out), out, fmus, workers=2, progress=stop, backend="dask",
                        scheduler=c.scheduler_address)
    kept = len(list((out / "points").glob("*/point-*.json")))
    assert 5 <= kept < 20
    starts: list[tuple[int, str]] = []
    got = loop.run_sweep(_study(out), out, fmus, workers=2, backend="dask", scheduler=c.scheduler_address,
                          progress=lambda d, t, label: starts.append((d, label)))
    assert starts[0] == (kept, "resumed") and _same(got, processes_run[1])


def test_a_worker_of_another_version_refuses_naming_both(fmus) -> None:
    blobs = {k: (Path(p).name, Path(p).read_bytes()) for k, p in fmus.items()}
    version = dask_engine.VERSION
    with pytest.raises(dask_engine.WorkerVersionError, match=f"has puma-nmtf {version}, the study needs 0.0.1"):
        dask_engine._dask_points(blobs, dask_engine.blobs_digest(blobs), [], False, "0.0.1")


def _warm() -> tuple[bool, bool]:
    import sys

    return "orchestrator.runner" in sys.modules, bool(dask_engine._DASK_WORKER)


def test_a_local_clusters_workers_start_warm_with_batches_of_points(fmus) -> None:
    """The study's own LocalCluster forks its workers after the parent has imported the loop and unpacked the
    FMUs (so a worker's first point does not pay ~1 s of starting), and sends points in batches."""
    with dask_engine.dask_engine(fmus, 1, None) as engine:
        assert list(engine.client.run(_warm).values()) == [(True, True)]
        s = _study(Path("."), moves=3)
        batch = [(p, a, i) for i, (a, p) in enumerate(s.iter_points())]
        fut = engine.submit(batch, False)
        got = engine.result(engine.wait_any({fut: None}).pop())
    assert [summary["assignment"] for summary, _ in got] == [a for _, a, _ in batch]
    assert all(files for _, files in got)  # no study folder given: the files come back


def test_on_a_scheduler_the_engine_runs_as_many_tasks_at_once_as_the_cluster_has_threads(fmus) -> None:
    """The study's queue is IN_FLIGHT tasks per slot: on a --scheduler, the cluster's worker threads (here 2 x 3),
    not this machine's cores nor --workers. (Before the tests of addresses that are not schedulers: the Dask client
    each of those leaves half-made, closed whenever the garbage collector gets to it, hung the start of a cluster
    made after them here, inside Dask's loop runner.)"""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=3, processes=False, dashboard_address=None,
                                  silence_logs=40) as c, \
            dask_engine.dask_engine(fmus, 1, c.scheduler_address) as engine:
        assert engine.slots == 6
    with dask_engine.dask_engine(fmus, 2, None) as engine:  # the study's own LocalCluster: one thread a worker
        assert engine.slots == 2


@pytest.mark.parametrize(("reply", "said"), [
    (None, "no Dask scheduler answered within 2 s (dask_engine.SCHEDULER_TIMEOUT) (no answer)"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" + b"\xff" * 64, "is not a Dask scheduler"),
])
def test_a_scheduler_address_that_is_not_a_scheduler_is_refused_in_bounded_time(monkeypatch, reply, said) -> None:
    """Issue 32 H3, P4: a server that accepts and never answers hung `nmtf sweep --scheduler` for good; an HTTP
    server gave "Unable to allocate 3.07 EiB"."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held = []

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if reply is not None:
                conn.recv(65536)
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    monkeypatch.setattr(dask_engine, "SCHEDULER_TIMEOUT", 2.0)
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    try:
        with pytest.raises(RuntimeError, match=f"--scheduler {address}: .*{said.split(' (')[0]}"):
            dask_engine.connect_scheduler(distributed.Client, address)
    finally:
        server.close()
        for conn in held:
            conn.close()
