"""Performance figures of a recorded point-to-point move (the paper defines none; ours are in docs/metrics.md).

A trajectory is sampled at t_k = k h: q[k], qd[k] at t_k and u[k] held over [t_k, t_k + h], so the
integrals of |u| are exact sums.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

REST_ANGLE = math.radians(0.05)  # rad: "at rest" means every |e| <= 0.05 deg ...
REST_SPEED = 0.01  # rad/s: ... and every |q'| <= 0.01 rad/s
REST_MOTION = 1.5  # counts: with encoders, "at most one count of motion" over the rest window, whatever the rounding


@dataclass(frozen=True)
class MoveMetrics:
    """Per-joint lists are indexed by joint (0-based inside, reported as joints 1..3)."""

    overshoot_pct: list[float]
    settling_time_2pct: float  # s; nan if never settled
    settling_time_half_deg: float  # s
    time_to_rest: float  # s; nan if never at rest for good
    fuel: float  # int sum |u| dt to the end of the record, N m s
    cost_to_rest: float  # J = int (lam + sum |u|) dt up to time_to_rest, N m s
    peak_torque_ratio: list[float]  # max |u_j| / u_max_j
    handoff_time: list[float]  # s; nan where a joint never handed off to PI
    fuel_to_rest: float = math.nan  # int sum |u| dt up to time_to_rest, N m s
    torque_reversals: list[int] = dataclasses.field(default_factory=lambda: [0, 0, 0])  # strong-torque sign
    # changes per joint (|u_j| >= u_max_j / 2): 1 for a clean bang-off-bang move, many where the law chatters

    def as_dict(self) -> dict:
        return asdict(self)


def overshoot_pct(q: np.ndarray, q0: np.ndarray, qf: np.ndarray) -> list[float]:
    """Max excursion past the target in the direction of motion, in % of the move |q_f - q_0|."""
    out = []
    for j in range(q.shape[1]):
        move = qf[j] - q0[j]
        if move == 0.0:
            out.append(0.0)
            continue
        past = (q[:, j] - qf[j]) * math.copysign(1.0, move)
        out.append(100.0 * max(0.0, float(past.max())) / abs(move))
    return out


def torque_reversals(u: np.ndarray, u_max: np.ndarray) -> list[int]:
    """Per joint: sign changes of u_j among the samples where |u_j| >= u_max_j / 2 (chatter counts, a clean
    accelerate-then-brake move counts 1, a PI tail near the holding torque counts nothing)."""
    out = []
    for j in range(u.shape[1]):
        strong = u[:, j][np.abs(u[:, j]) >= 0.5 * u_max[j]]
        out.append(int(np.count_nonzero(np.diff(np.sign(strong)) != 0)))
    return out


def first_time_for_good(t: np.ndarray, inside: np.ndarray) -> float:
    """The first sample time after which ``inside`` holds to the end of the record (nan if never)."""
    if not inside[-1]:
        return math.nan
    outside = np.flatnonzero(~inside)
    return float(t[0] if outside.size == 0 else t[outside[-1] + 1])


def is_rest(error, speed):
    """The rest predicate, element-wise on floats or arrays: |error| <= REST_ANGLE (rad) and |speed| <= REST_SPEED
    (rad/s). The metrics, the master's early stop and the PI design's corner runs all ask it."""
    return (abs(error) <= REST_ANGLE) & (abs(speed) <= REST_SPEED)


def rest_window(count: float, h: float) -> int:
    """n, the samples over which REST_SPEED moves one encoder count: ceil(count / (REST_SPEED h)), at least 1 (10 at
    1e-4 rad and 1 ms)."""
    return max(1, math.ceil(count / (REST_SPEED * h) - 1e-9))


def rest_test(q_target: Sequence[float], counts: Sequence[float] | None, h: float) -> Callable[..., bool]:
    """A test of one sample (q1, q2, q3, qd1, qd2, qd3) after another: every joint at rest at q_target as
    :func:`at_rest` judges the last sample of the record so far (a joint with a count by the angle over its rest
    window, the others by ``is_rest``). For the master's early stop (``run.rest_hold``): it stops on what the
    metrics will call rest."""
    target = tuple(float(v) for v in q_target)
    told = [0.0, 0.0, 0.0] if counts is None else [float(c) if h > 0.0 else 0.0 for c in counts]
    windows = [rest_window(c, h) if c > 0.0 else 0 for c in told]
    past: list[deque] = [deque(maxlen=n + 1) for n in windows]

    def at_rest_now(*sample: float) -> bool:
        rest = True
        for j in range(3):
            e = sample[j] - target[j]
            if told[j] > 0.0:
                past[j].append(sample[j])  # the first sample stands for the ones before it, as in at_rest
                rest = rest and is_rest(e, 0.0) and abs(sample[j] - past[j][0]) <= REST_MOTION * told[j]
            else:
                rest = rest and is_rest(e, sample[3 + j])
        return bool(rest)

    return at_rest_now


def at_rest(t: np.ndarray, q: np.ndarray, qd: np.ndarray, q_target: np.ndarray,
            counts: np.ndarray | None = None) -> np.ndarray:
    """Per sample: every |q_j - q_f,j| <= REST_ANGLE and every joint's speed <= REST_SPEED.

    A joint whose velocity is the backward difference of angles quantised to ``counts[j]`` rad (an encoder without
    a tachometer) has no speed below one count per sample period to report. Its speed is judged from the angle
    over the window in which REST_SPEED moves one count, n = ceil(count / (REST_SPEED h)) samples: at most one
    count of motion over it, |q_j[k] - q_j[k - n]| <= count. A joint that dithers between two counts is at rest
    in this sense (nothing finer can be measured), one that creeps faster than REST_SPEED is not.
    """
    rest = np.ones(q.shape[0], dtype=bool)
    h = float(t[1] - t[0]) if t.size > 1 else 0.0
    for j in range(q.shape[1]):
        count = 0.0 if counts is None else float(counts[j])
        if count > 0.0 and h > 0.0:
            n = rest_window(count, h)
            before = np.full(q.shape[0], q[0, j])  # the angle n samples earlier (the first one before that)
            before[n:] = q[:-n, j][:max(q.shape[0] - n, 0)]
            moved = q[:, j] - before  # at most one count over the window, whatever the rounding of its multiples
            rest &= is_rest(q[:, j] - q_target[j], 0.0) & (np.abs(moved) <= REST_MOTION * count)
        else:
            rest &= is_rest(q[:, j] - q_target[j], qd[:, j])
    return rest


def move_metrics(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    u: np.ndarray,
    q_target: np.ndarray,
    lam: float,
    u_max: np.ndarray,
    mode: np.ndarray | None = None,
    counts: np.ndarray | None = None,
) -> MoveMetrics:
    """Metrics of a move from q[0] to q_target; arrays are (n_samples,) and (n_samples, 3). ``counts``: per joint
    the encoder resolution (rad) where the recorded velocity is the backward difference of the quantised angle
    (:func:`at_rest`); None or 0 where velocities are exact."""
    q0 = q[0]
    err = q - q_target
    move = np.abs(q_target - q0)
    band2 = np.all(np.abs(err) <= np.maximum(0.02 * move, 1e-12), axis=1)
    band_half = np.all(np.abs(err) <= math.radians(0.5), axis=1)
    rest = at_rest(t, q, qd, q_target, counts)
    t_rest = first_time_for_good(t, rest)
    h = np.diff(t)
    h = np.append(h, h[-1] if h.size else 0.0)
    abs_u = np.abs(u).sum(axis=1)
    fuel = float((abs_u * h).sum())
    if math.isnan(t_rest):
        cost = fuel_rest = math.nan
    else:
        before = t < t_rest - 1e-12
        cost = float(((lam + abs_u[before]) * h[before]).sum())
        fuel_rest = float((abs_u[before] * h[before]).sum())
    handoff = [math.nan] * 3
    if mode is not None:
        for j in range(3):
            idx = np.flatnonzero(mode[:, j] > 0)
            handoff[j] = float(t[idx[0]]) if idx.size else math.nan
    return MoveMetrics(
        overshoot_pct=overshoot_pct(q, q0, q_target),
        settling_time_2pct=first_time_for_good(t, band2),
        settling_time_half_deg=first_time_for_good(t, band_half),
        time_to_rest=t_rest,
        fuel=fuel,
        cost_to_rest=cost,
        peak_torque_ratio=[float(v) for v in (np.abs(u).max(axis=0) / u_max)],
        handoff_time=handoff,
        fuel_to_rest=fuel_rest,
        torque_reversals=torque_reversals(u, u_max),
    )
