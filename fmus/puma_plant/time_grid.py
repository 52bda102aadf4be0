"""The time grid every loop shares (pure math): how many equal integration substeps a step takes, and how many
communication points a run has. One rule each, so that the plant FMU, the in-process loop, the master, the
optimum's replay and a scenario's size check agree to the substep."""

from __future__ import annotations

import math

TOLERANCE = 1e-9  # a ratio this little below a whole number counts as that number (floating-point noise)


def substeps(h: float, max_step: float) -> int:
    """The equal RK4 substeps that cut a step of ``h`` s into pieces of at most ``max_step`` s (at least 1).

    Parameters
    ----------
    h : float
        The step, s.
    max_step : float
        The longest substep, s, > 0.

    Returns
    -------
    int
        ceil(h / max_step), a ratio up to ``TOLERANCE`` above a whole number counting as that number; at least 1.
    """
    return max(1, math.ceil(h / max_step - TOLERANCE))


def samples(end_time: float, h: float) -> int:
    """The communication points t = 0, h, 2 h, ... up to ``end_time`` s (a run's recorded rows).

    Parameters
    ----------
    end_time : float
        s.
    h : float
        The communication step, s, > 0.

    Returns
    -------
    int
        floor(end_time / h) + 1, a ratio up to ``TOLERANCE`` below a whole number counting as that number.
    """
    return math.floor(end_time / h + TOLERANCE) + 1
