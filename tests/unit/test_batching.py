"""A study's task size (``orchestrator.study.batching``): about a second of points at the rate seen, never more than the
engine allows, and single points towards the end."""

from __future__ import annotations

from orchestrator.study.batching import BatchSizer


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_one_point_to_a_task_until_the_first_come_back() -> None:
    sizer = BatchSizer(most=32, total=10_000, workers=2, clock=_Clock())
    assert sizer.seconds_per_point() is None
    assert [sizer.size(i) for i in range(5)] == [1] * 5


def test_a_task_holds_about_task_seconds_of_points_at_the_rate_seen() -> None:
    clock = _Clock()
    sizer = BatchSizer(most=32, total=10_000, workers=2, task_seconds=1.0, clock=clock)
    clock.now += 4.0
    sizer.ran(100)  # 2 workers x 4 s / 100 points: 80 ms a point on one worker
    assert abs(sizer.seconds_per_point() - 0.08) < 1e-12
    assert sizer.size(200) == round(1.0 / 0.08)
    clock.now += 96.0
    sizer.ran(100)  # now 1 s a point: one to a task
    assert sizer.size(200) == 1


def test_never_more_than_the_engine_allows_nor_than_a_share_of_what_is_left() -> None:
    clock = _Clock()
    sizer = BatchSizer(most=16, total=1000, workers=2, task_seconds=1.0, clock=clock)
    clock.now += 0.2
    sizer.ran(100)  # 4 ms a point: 250 wanted
    assert sizer.size(0) == 16
    assert [sizer.size(i) for i in (960, 980, 992, 996, 999)] == [10, 5, 2, 1, 1]  # (1000 - i) // 4
