"""A study's progress on stderr: a bar with rate and ETA on a terminal (tqdm), plain lines otherwise, and the
count of failed points either way."""

from __future__ import annotations

import sys
import time
from typing import Any

PLAIN_EVERY = 10.0  # s between two plain lines


class StudyProgress:
    """A ``ProgressFn`` (done, total, label) for ``orchestrator.sweep.run_sweep``, for one study or several in turn;
    ``failed`` counts the points whose label says ``(error)``."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stderr
        self.failed = 0
        self._bar: Any = None
        self._started = time.perf_counter()
        self._first: int | None = None
        self._last_line = 0.0
        self._total = self._done = 0

    @property
    def done(self) -> int:
        """Points finished so far (resumed ones included)."""
        return self._done

    def __call__(self, done: int, total: int, label: str) -> None:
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
        now = time.perf_counter()
        if done in (self._first, total) or now - self._last_line >= PLAIN_EVERY:
            self._last_line = now
            ran = done - (self._first or 0)
            rate = ran / (now - self._started) if now > self._started else 0.0
            eta = f", ETA {(total - done) / rate:.0f} s" if rate > 0 and done < total else ""
            print(f"{done}/{total} points ({label}), {self.failed} failed, {rate:.2f} points/s{eta}",
                  file=self.stream, flush=True)

    def _restart(self) -> None:
        self.close()
        self._bar, self._first, self._started, self._last_line = None, None, time.perf_counter(), 0.0

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _tqdm(total: int, done: int, stream: Any) -> Any:
    try:
        from tqdm import tqdm
    except ImportError:  # the plain lines, then
        return None
    return tqdm(total=total, initial=done, file=stream, unit="point", dynamic_ncols=True)
