"""A study's progress on stderr: a bar with rate and ETA on a terminal (tqdm), plain lines otherwise, and the
count of failed points either way. A heartbeat keeps it moving while points take long (each point of a study
with ``--optimum`` also solves its move's optimum, about 20 s): the bar's clock every second, a plain line every
``PLAIN_EVERY`` s saying what is being worked on."""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

try:
    from tqdm import tqdm
except ImportError:  # a dependency, but a study without it shows plain lines
    tqdm = None

PLAIN_EVERY = 10.0  # s between two plain lines
HEARTBEAT = 1.0  # s between two refreshes while no point finishes


class StudyProgress:
    """A ``ProgressFn`` (done, total, label) for :func:`.loop.run_sweep`, for one study or several in turn;
    ``failed`` counts the points whose label says ``(error)``."""

    def __init__(self, stream: Any = None, working: str = "") -> None:
        self.stream = stream or sys.stderr
        self.failed = 0
        self.working = working  # what a point does while the heartbeat waits ("" : running its points)
        self._bar: Any = None
        self._started = time.perf_counter()
        self._first: int | None = None
        self._last_line = 0.0
        self._total = self._done = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None

    @property
    def done(self) -> int:
        """Points finished so far (resumed ones included).

        Returns
        -------
        int
            The ``done`` of the latest call.
        """
        return self._done

    def __call__(self, done: int, total: int, label: str) -> None:
        with self._lock:
            self._update(done, total, label)
        if self._beat is None:
            self._beat = threading.Thread(target=self._heartbeat, name="study-progress", daemon=True)
            self._beat.start()

    def _heartbeat(self) -> None:
        while not self._stop.wait(HEARTBEAT):
            with self._lock:
                if self._first is None or self._done >= self._total:
                    continue
                if self._bar is not None:
                    self._bar.refresh()  # its clock and rate move on
                elif time.perf_counter() - self._last_line >= PLAIN_EVERY:
                    self._line(self._done, self._total, f"working: {self.working or 'running points'}")

    def _update(self, done: int, total: int, label: str) -> None:
        if self._first is not None and (total != self._total or done < self._done):
            self._restart()  # the next study of a command that runs several (``nmtf paper all``)
        self._total, self._done = total, done
        if label.endswith("(error)"):
            self.failed += 1
        if self._first is None:
            self._first = done
        if self._bar is None and self.stream.isatty():
            self._bar = _tqdm(total, done, self.stream)
        if self._bar is not None:
            self._bar.n = done
            self._bar.set_postfix_str(f"failed {self.failed}; {label[:30]}", refresh=False)
            self._bar.refresh()
            return
        if done in (self._first, total) or time.perf_counter() - self._last_line >= PLAIN_EVERY:
            self._line(done, total, label)

    def _line(self, done: int, total: int, label: str) -> None:
        now = time.perf_counter()
        self._last_line = now
        ran = done - (self._first or 0)
        rate = ran / (now - self._started) if now > self._started else 0.0
        eta = f", ETA {(total - done) / rate:.0f} s" if rate > 0 and done < total else ""
        print(f"{done}/{total} points ({label}), {self.failed} failed, {rate:.2f} points/s{eta}",
              file=self.stream, flush=True)

    def _restart(self) -> None:
        self._close_bar()
        self._bar, self._first, self._started, self._last_line = None, None, time.perf_counter(), 0.0

    def _close_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def close(self) -> None:
        """The heartbeat stopped and the bar closed (plain lines need no closing)."""
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
        with self._lock:
            self._close_bar()


def _tqdm(total: int, done: int, stream: Any) -> Any:
    if tqdm is None:  # the plain lines, then
        return None
    return tqdm(total=total, initial=done, file=stream, unit="point", dynamic_ncols=True)
