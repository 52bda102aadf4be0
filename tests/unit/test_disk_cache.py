"""The on-disk cache's lock: the processes (or threads) of a study that need the same entry at once compute it
once (issue 29: with --optimum the two laws of one move each solved its optimum, 20 s apiece)."""

from __future__ import annotations

import threading
import time

from orchestrator import disk_cache


def test_holders_of_one_entry_take_turns_and_the_second_finds_the_first_ones_result(tmp_path) -> None:
    entry = tmp_path / "optima" / "move.json"
    log: list[tuple[str, str, float]] = []

    def need(name: str, work: float) -> None:
        with disk_cache.exclusive(entry):
            log.append((name, "in", time.perf_counter()))
            if not entry.exists():  # what verdict.optimum_figures does: compute once, store, the rest read
                time.sleep(work)
                entry.write_text(name)
            log.append((name, "out", time.perf_counter()))

    first = threading.Thread(target=need, args=("first", 0.3))
    first.start()
    time.sleep(0.05)
    second = threading.Thread(target=need, args=("second", 0.3))
    second.start()
    first.join()
    second.join()
    assert [(n, what) for n, what, _ in log] == [("first", "in"), ("first", "out"), ("second", "in"),
                                                 ("second", "out")]
    assert entry.read_text() == "first" and log[3][2] - log[2][2] < 0.1  # the second read it, did not compute


def test_an_entry_that_cannot_be_locked_still_runs(tmp_path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    ran = []
    with disk_cache.exclusive(blocker / "entry.json"):  # its folder cannot be made
        ran.append(True)
    assert ran == [True]
