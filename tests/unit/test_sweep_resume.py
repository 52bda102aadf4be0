"""What a rerun of a sweep into the same folder may reuse: a finished point of the same scenario point, run by the
same code, without an error. Everything else runs again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orchestrator import disk_cache, scenario
from orchestrator.study import folder, loop, point


def _tiny_sweep(tmp_path: Path) -> scenario.Scenario:
    path = tmp_path / "tiny.toml"
    path.write_text('name = "tiny"\ndescription = "two short points"\n[move]\nq0_deg = [45.0, -30.0, 150.0]\n'
                    'q_target_deg = [0.0, -60.0, 210.0]\n[run]\nend_time = 0.03\n'
                    '[sweep]\n"controller.lam" = [50.0, 100.0]\n')
    return scenario.load(path)


def test_the_code_digest_follows_what_the_code_imports_and_nothing_else(tmp_path, monkeypatch) -> None:
    """Issue 30: one digest rule, over the import closure (no hand-listed modules to go stale): a module imported
    inside a function counts, as does a data file beside the code; a module nobody imports does not."""
    toy = tmp_path / "toy"
    toy.mkdir()
    (toy / "__init__.py").write_text("")
    (toy / "a.py").write_text("from . import b\n\ndef f():\n    from toy.sub import c  # lazily\n")
    (toy / "b.py").write_text("X = 1\n")
    (toy / "sub").mkdir()
    (toy / "sub" / "__init__.py").write_text("")
    (toy / "sub" / "c.py").write_text("Y = 2\n")
    (toy / "unused.py").write_text("Z = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(disk_cache, "OURS", ("toy",))
    assert disk_cache.import_closure(("toy.a",)) == ["toy", "toy.a", "toy.b", "toy.sub", "toy.sub.c"]

    def digest() -> str:
        disk_cache.code_digest.cache_clear()
        return disk_cache.code_digest(("toy.a",))

    first = digest()
    (toy / "unused.py").write_text("Z = 4\n")
    (toy / "notes.txt").write_text("not code\n")
    assert digest() == first
    (toy / "sub" / "c.py").write_text("Y = 3\n")
    second = digest()
    (toy / "data.toml").write_text("x = 1\n")
    third = digest()
    assert len({first, second, third}) == 3
    disk_cache.code_digest.cache_clear()


def test_the_fingerprint_is_of_the_point_and_the_code() -> None:
    a, b = scenario.load("case-ii"), scenario.load("case-ii", ["controller.lam=50"])
    assert folder.fingerprint(a, "code") == folder.fingerprint(scenario.load("case-ii"), "code")
    assert folder.fingerprint(a, "code") != folder.fingerprint(a, "other code")
    assert folder.fingerprint(a, "code") != folder.fingerprint(b, "code")


@pytest.mark.parametrize(("change", "reused"), [
    ({}, True),
    ({"fingerprint": "another"}, False),  # another code or point
    ({"assignment": {"controller.lam": 10.0}}, False),
    ({"error": "controller FMU refused fmi2DoStep"}, False),  # a point that failed runs again
])
def test_a_finished_point_is_reused_only_if_same_code_same_point_and_no_error(tmp_path, change, reused) -> None:
    summary = {"assignment": {"controller.lam": 100.0}, "fingerprint": "print", "error": None, "label": "x",
               "metrics": None}
    path = folder.point_file(tmp_path, 0)
    assert path == tmp_path / "points" / "0000" / "point-0000000.json"
    assert folder.point_file(tmp_path, 1_234_567) == tmp_path / "points" / "1234" / "point-1234567.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({**summary, **change}))
    done = folder.load_done(tmp_path, 0, {"controller.lam": 100.0}, "print")
    assert (done is not None) == reused
    path.write_text('{"assignment": ')  # cut short by a crash: runs again
    assert folder.load_done(tmp_path, 0, {"controller.lam": 100.0}, "print") is None


@pytest.mark.parametrize(("text", "why"), [
    ("[]", "it holds a JSON list, not a point's summary"), ("null", "it holds a JSON NoneType"),
    ('{"assignment": {}, "fingerprint": "print", "error": null}', "it lacks metrics"),
    ("\udcff", "it cannot be read"),
])
def test_a_point_file_that_is_not_one_is_named_and_its_point_runs_again(tmp_path, capsys, text, why) -> None:
    """Issue 32 P5: such a file gave "'list' object has no attribute 'get'" or "error: 'metrics'", and the study
    could not resume until the user found it."""
    path = folder.point_file(tmp_path, 0)
    path.parent.mkdir(parents=True)
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    assert folder.load_done(tmp_path, 0, {"controller.lam": 100.0}, "print") is None
    err = capsys.readouterr().err
    assert f"{path}: not a point file ({why}" in err and "the point runs again" in err


def test_a_rerun_after_a_code_change_runs_every_point_again(fmus, tmp_path, monkeypatch) -> None:
    s, out = _tiny_sweep(tmp_path), tmp_path / "out"
    starts: list[tuple[int, str]] = []

    def progress(done: int, total: int, label: str) -> None:
        if label in ("start", "resumed"):
            starts.append((done, label))

    loop.run_sweep(s, out, fmus, 1, progress)
    loop.run_sweep(s, out, fmus, 1, progress)
    monkeypatch.setattr(loop, "code_digest", lambda: "the code changed")
    loop.run_sweep(s, out, fmus, 1, progress)
    assert starts == [(0, "start"), (2, "resumed"), (0, "start")]


class _CountingEngine:
    """Runs nothing: records how many tasks are queued at each submit and each batch's size, and finishes them
    in order."""

    BATCH = 1

    def __init__(self, slots: int | None = None) -> None:
        self.slots = slots  # tasks at once; None: the workers the study asks for (as the processes engine's)
        self.queued: list[int] = []
        self.sizes: list[int] = []
        self._pending: set = set()
        self._batches: dict = {}

    def submit(self, batch, force, study=None):
        fut = object()
        self._pending.add(fut)
        self.queued.append(len(self._pending))
        self.sizes.append(len(batch))
        self._batches[fut] = batch
        return fut

    def wait_any(self, pending):
        first = next(iter(pending))
        self._pending.discard(first)
        return {first}

    def result(self, fut):
        return [({"assignment": a, "label": "x", "error": None, "metrics": None}, {})
                for _, a, _ in self._batches.pop(fut)]

    def cancel(self, pending) -> None:
        pass


def _run_on(engine: _CountingEngine, monkeypatch) -> list[tuple[int, int]]:
    """Studies in this test run on ``engine``; returns the (workers, warm-up points) each study asked for."""
    import contextlib

    asked: list[tuple[int, int]] = []

    @contextlib.contextmanager
    def fake_engine(backend, fmus, n_workers, scheduler, todo, optimum):
        asked.append((n_workers, len(todo)))  # todo: the points the warm-up looks at, up to WARM_SAMPLE
        if engine.slots is None:
            engine.slots = n_workers
        yield engine

    monkeypatch.setattr(loop, "open_engine", fake_engine)
    return asked


@pytest.mark.parametrize("workers", [1, 2])
def test_a_study_keeps_in_flight_workers_times_in_flight_points_and_no_more(tmp_path, monkeypatch, workers) -> None:
    """Points are made as the study goes: never more than IN_FLIGHT per worker are queued (the memory bound),
    and the queue is kept that full; the engine is asked for exactly the workers requested."""
    engine = _CountingEngine()
    asked = _run_on(engine, monkeypatch)
    s = scenario.load("random-200", ["random.moves=40"])
    got = loop.run_sweep(s, tmp_path, {}, workers)
    assert asked == [(workers, 40)] and len(got) == 40
    assert max(engine.queued) == loop.IN_FLIGHT * workers
    assert engine.queued.count(loop.IN_FLIGHT * workers) >= 40 - loop.IN_FLIGHT * workers
    assert [json.loads(folder.point_file(tmp_path, i).read_text())["assignment"] for i in range(40)] == \
        [a for a, _ in s.iter_points()]
    assert [x["assignment"] for x in folder.iter_summaries(tmp_path, s)] == [a for a, _ in s.iter_points()]


def test_the_queue_is_sized_by_the_engines_slots_not_the_local_cores(tmp_path, monkeypatch) -> None:
    """With --scheduler the workers are the cluster's: a study on 10 threads kept IN_FLIGHT tasks per core of this
    machine queued (os.cpu_count, 2 here), not per thread of the cluster."""
    engine = _CountingEngine(slots=10)
    asked = _run_on(engine, monkeypatch)
    monkeypatch.setattr(loop.os, "cpu_count", lambda: 2)
    s = scenario.load("random-200", ["random.moves=60"])
    assert len(loop.run_sweep(s, tmp_path, {}, None, backend="dask", scheduler="tcp://cluster:8786")) == 60
    assert asked == [(2, 60)]  # what the engine is asked for: a scheduler's cluster ignores it
    assert max(engine.queued) == loop.IN_FLIGHT * 10


def test_a_study_larger_than_keep_holds_no_summaries_in_memory(tmp_path, monkeypatch) -> None:
    """Past KEEP points the summaries stay on disk only (run_sweep returns []), so memory does not grow."""
    _run_on(_CountingEngine(), monkeypatch)
    monkeypatch.setattr(loop, "KEEP", 10)
    s = scenario.load("random-200", ["random.moves=10"])
    assert len(loop.run_sweep(s, tmp_path / "at", {}, 1)) == 10
    s = scenario.load("random-200", ["random.moves=11"])
    assert loop.run_sweep(s, tmp_path / "past", {}, 1) == []
    assert len(list(folder.iter_summaries(tmp_path / "past", s))) == 11


def test_the_warm_up_designs_only_what_several_points_share(monkeypatch) -> None:
    from orchestrator import design, mapping
    from orchestrator.cosim import master

    designed = []
    monkeypatch.setattr(master, "preload", lambda fmus, cache: None)
    monkeypatch.setattr(design, "design_pi", lambda *inputs: designed.append(inputs))
    shared = scenario.load("lambda-sweep")  # its points differ in lambda only: one design for all
    alone = scenario.load("case-i")
    points = [p for _, p in shared.iter_points()] + [alone]
    point.warm_up({}, points, None)
    assert designed == [mapping.design_inputs(shared)]


@pytest.mark.parametrize("moves", [12, 64])
def test_batches_grow_to_the_engines_size_and_shrink_to_single_points_at_the_studys_end(tmp_path, monkeypatch,
                                                                                       moves) -> None:
    """Single points until the first come back (no rate yet), then up to the engine's size (this engine returns
    at once: its points take no time), and single points again at the end, so that no worker waits idle on
    another's last batch: with 2 workers, the last 4 points are one to a task."""
    engine = _CountingEngine()
    engine.BATCH = 4
    _run_on(engine, monkeypatch)
    s = scenario.load("random-200", [f"random.moves={moves}"])
    assert len(loop.run_sweep(s, tmp_path, {}, 2)) == moves
    assert sum(engine.sizes) == moves
    first = loop.IN_FLIGHT * 2
    assert engine.sizes[:first] == [1] * first and engine.sizes[-4:] == [1] * 4
    assert max(engine.sizes) == (4 if moves == 64 else 1)


def test_recording_a_point_clears_what_an_attempt_killed_mid_write_left(tmp_path) -> None:
    """A worker killed while writing a point's file leaves its hidden temporary; the attempt that finishes the
    point leaves the folder holding its files and nothing else."""
    dest = folder.point_folder(tmp_path, 3)
    dest.mkdir(parents=True)
    (dest / ".random-200.csv.k1ll3d").write_bytes(b"half a CS")
    folder.record(tmp_path, 3, {"assignment": {}, "error": None}, {"random-200.csv": b"a,b\n"})
    assert sorted(p.name for p in dest.iterdir()) == ["random-200.csv"]
    assert json.loads(folder.point_file(tmp_path, 3).read_text())["error"] is None


def test_a_study_grown_by_more_moves_runs_only_the_new_points(tmp_path, monkeypatch) -> None:
    """Issue 29: growing a study from 20 moves to 22 ran all 22 again. The moves are the outer loop of the points
    and a point's fingerprint leaves out how it was reached (the description says "here with random.moves=22")."""
    path = tmp_path / "grow.toml"
    path.write_text('name = "grow"\ndescription = "x"\n[random]\nmoves = 20\nseed = 3\n'
                    '[sweep]\n"controller.law" = ["nmtf", "nmtf+"]\n')
    engine = _CountingEngine()
    _run_on(engine, monkeypatch)
    out = tmp_path / "out"
    loop.run_sweep(scenario.load(path), out, {}, 1)
    assert sum(engine.sizes) == 40
    engine.sizes.clear()
    summaries = loop.run_sweep(scenario.load(path, ["random.moves=22"]), out, {}, 1)
    assert sum(engine.sizes) == 4 and len(summaries) == 44  # 2 new moves x 2 laws


def test_with_the_optimum_a_moves_points_go_to_one_worker_together(tmp_path, monkeypatch) -> None:
    """So that one worker solves the move's optimum and its other points find it cached (apart, both laws' points
    of a move ran at once and the second waited for, or solved, the same optimum)."""
    path = tmp_path / "laws.toml"
    path.write_text('name = "laws"\ndescription = "x"\n[random]\nmoves = 5\nseed = 3\n'
                    '[sweep]\n"controller.law" = ["nmtf", "nmtf+"]\n')
    engine = _CountingEngine()
    _run_on(engine, monkeypatch)
    loop.run_sweep(scenario.load(path), tmp_path / "out", {}, 2, optimum=True)
    assert engine.sizes and all(n % 2 == 0 for n in engine.sizes) and sum(engine.sizes) == 10
    engine.sizes.clear()
    loop.run_sweep(scenario.load(path), tmp_path / "plain", {}, 2)
    assert engine.sizes == [1] * 10  # without it, one point a task (the processes engine's batch)
