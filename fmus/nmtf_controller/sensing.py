"""What the paper's law measures through encoders: a velocity estimate from the counts, and the rates it allows.

A drive without a tachometer reports the velocity as the backward difference of its quantised angle over one
sample, (q_k - q_(k-1)) / dT: 0 or at least one count per sample (1e-4 rad at 1 ms: 0.1 rad/s), whatever the
joint does in between. Fed to the law as it is, that noise drives the end game's stopping torque (the acceleration
-q'/dT, 100 rad/s^2 per count) from bound to bound, and a joint whose target lies between two counts never sees
its plan end.

The controller told its encoders' counts r_j (``ControllerConfig.encoder``) estimates each joint's velocity from its
own last angles instead, by first-order adaptive windowing (Janabi-Sharifi, Hayward and Chen, "Discrete-time
adaptive windowing for velocity estimation", IEEE Trans. Control Systems Technology 8(6), 2000): the slope
(q_k - q_(k-m)) / (m dT) over the longest window m <= n_max whose straight line passes within one count of every
angle read inside it. A reading is the true angle rounded to a count, within r/2 of it, so a line through two
readings is within r of any straight true motion: the band is one count, and a motion straight to within it is
measured over the whole window. Fast or turning motion shortens the window (down to one sample, the plain
difference: a joint braking at 100 rad/s^2 is measured over 2-3 samples), slow motion lengthens it, up to n_max
samples, over which one count is :data:`RESOLVED_SPEED`.

Pure functions on plain floats (no FMI, no numpy), as the rest of the law.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]

RESOLVED_SPEED = 0.01  # rad/s: one count over the longest window (the speed metrics call rest); also the most a
# count of velocity noise may change a joint's velocity through the PI's D term (pi_design)
MAX_WINDOW = 50  # samples: the longest window whatever the count and the sample period
HOLD_WINDOWS = 2.0  # the end game's hold has a time constant of this many longest windows (hold_rate)
_BAND = 1.0 + 1e-9  # a line exactly one count off a reading is within the band, to rounding


def window(count: float, sample_period: float) -> int:
    """n_max, the longest window: the samples over which one count is :data:`RESOLVED_SPEED` (at least 1, at most
    :data:`MAX_WINDOW`).

    Parameters
    ----------
    count : float
        The encoder's resolution, rad (> 0).
    sample_period : float
        s, > 0.

    Returns
    -------
    int
        Samples: ceil(count / (RESOLVED_SPEED dT)); 10 for 1e-4 rad at 1 ms, 1 from 10 ms.
    """
    return max(1, min(MAX_WINDOW, math.ceil(count / (RESOLVED_SPEED * sample_period) - 1e-9)))


def hold_rate(count: float, sample_period: float) -> float:
    """omega_h of the end game's hold: 1 / (HOLD_WINDOWS n_max dT), rad/s.

    The hold closes a critically damped loop, q'' = -2 omega_h e_v - omega_h^2 e_p, on the estimated velocity, which
    lags by up to half the longest window (n_max dT / 2): a quarter of the hold's time constant 1 / omega_h.

    Parameters
    ----------
    count : float
        The encoder's resolution, rad (> 0).
    sample_period : float
        s, > 0.

    Returns
    -------
    float
        rad/s: 50 for 1e-4 rad at 1 ms.
    """
    return 1.0 / (HOLD_WINDOWS * window(count, sample_period) * sample_period)


def adaptive_velocity(angles: tuple[float, ...], count: float, sample_period: float) -> float:
    """One joint's velocity from its last angles by first-order adaptive windowing.

    Parameters
    ----------
    angles : tuple of float
        The angles read at the last samples, the newest first (q_k, q_(k-1), ...), rad; at least two.
    count : float
        The band: one encoder count, rad (> 0).
    sample_period : float
        s, > 0.

    Returns
    -------
    float
        (q_k - q_(k-m)) / (m dT) over the longest window m <= len(angles) - 1 whose line passes within ``count`` of
        every angle inside it, rad/s.
    """
    q0, band = angles[0], count * _BAND
    best = 1
    for m in range(2, len(angles)):
        slope = (q0 - angles[m]) / m  # rad per sample
        for i in range(1, m):
            if abs(angles[i] - (q0 - slope * i)) > band:
                return (q0 - angles[best]) / (best * sample_period)
        best = m
    return (q0 - angles[best]) / (best * sample_period)


def estimate(counts: Vec3, sample_period: float, angles: tuple[Vec3, ...], qd: Vec3) -> Vec3:
    """The velocities the law uses: :func:`adaptive_velocity` of each joint with a count, over its own longest
    window; the measured velocity of a joint without one, and of every joint while fewer than two angles are known.

    Parameters
    ----------
    counts : tuple of 3 float
        Each encoder's resolution, rad (0: exact angles and velocities).
    sample_period : float
        s.
    angles : tuple of (tuple of 3 float)
        The angles read at this and the last samples, the newest first, rad (:func:`remember`).
    qd : tuple of 3 float
        The measured velocities, rad/s.

    Returns
    -------
    tuple of 3 float
        rad/s.
    """
    if len(angles) < 2:
        return qd
    v = [qd[0], qd[1], qd[2]]
    for j in range(3):
        c = counts[j]
        if c > 0.0:
            v[j] = adaptive_velocity(tuple(a[j] for a in angles[:window(c, sample_period) + 1]), c, sample_period)
    return v[0], v[1], v[2]


def remember(counts: Vec3, sample_period: float, angles: tuple[Vec3, ...], q: Vec3) -> tuple[Vec3, ...]:
    """The angles to keep: q in front of the earlier ones, as many as the longest window needs.

    Parameters
    ----------
    counts : tuple of 3 float
        Each encoder's resolution, rad (0: exact).
    sample_period : float
        s.
    angles : tuple of (tuple of 3 float)
        The angles read at the last samples, the newest first, rad.
    q : tuple of 3 float
        The angles read now, rad.

    Returns
    -------
    tuple of (tuple of 3 float)
        At most max_j n_max,j + 1 angles, the newest first.
    """
    n = max(window(c, sample_period) for c in counts if c > 0.0)
    return ((q[0], q[1], q[2]), *angles[:n])
