"""How many points a study sends in one task: enough that an engine's cost per task is small beside the points'
own time, few enough that the workers finish together.

A Dask task costs about 10 ms of CPU here (6 ms in the parent's scheduler and client, 4 ms in the worker),
whatever its points return; a ``random-200`` point takes 80-100 ms. One point per task would spend 10-12 % of
the machine on messages, a fixed batch of 16 would be far too coarse for points that take seconds (``--optimum``).
So a task gets about ``TASK_SECONDS`` of points, from the rate the study has run at so far, and fewer towards the
study's end, so that no worker waits idle on another's last batch.
"""

from __future__ import annotations

import time
from collections.abc import Callable

TASK_SECONDS = 1.0  # a task's points take about this long on a worker: a lost worker or a progress step ~1 s


class BatchSizer:
    """The size of the next task of a study of ``total`` points on ``workers`` workers, at most ``most`` points.

    Until the first points come back it sends one point to a task; then as many as take ``task_seconds`` at the
    rate seen (``workers`` x the wall time since the start / the points run), but never more than a share
    ``1 / (2 workers)`` of the points still to send."""

    def __init__(self, most: int, total: int, workers: int, task_seconds: float = TASK_SECONDS,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._most, self._total, self._workers = most, total, workers
        self._task_seconds, self._clock = task_seconds, clock
        self._started = clock()
        self._ran = 0

    def ran(self, points: int) -> None:
        """``points`` more have come back from the workers.

        Parameters
        ----------
        points : int
            How many came back.
        """
        self._ran += points

    def seconds_per_point(self) -> float | None:
        """One worker's time per point so far (None before any came back).

        Returns
        -------
        float or None
            s.
        """
        if not self._ran:
            return None
        return self._workers * (self._clock() - self._started) / self._ran

    def size(self, index: int) -> int:
        """Points in a task that holds point ``index`` (0-based) of the study.

        Parameters
        ----------
        index : int
            A point of the task (the run loop asks with each point it adds).

        Returns
        -------
        int
            At least 1, at most ``most``.
        """
        per_point = self.seconds_per_point()
        wanted = 1 if per_point is None else round(self._task_seconds / max(per_point, 1e-9))
        tail = (self._total - index) // (2 * self._workers)
        return max(1, min(self._most, wanted, tail))
