"""What every benchmark row is measured with: the metrics of a record, as a plain dict.

The arms and the controller configuration of a scenario come from ``orchestrator.mapping``, as for a run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..metrics import move_metrics


def metrics(t, q, qd, u, qf, lam: float, u_max) -> dict[str, Any]:
    """``orchestrator.metrics.move_metrics`` of a record, as a plain dict."""
    return move_metrics(t, q, qd, u, np.array(qf), lam, np.array(u_max)).as_dict()
