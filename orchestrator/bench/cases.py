"""What every benchmark row starts from: the arms of a scenario, the controller configuration, the metrics."""

from __future__ import annotations

from typing import Any

import numpy as np
from nmtf_controller import nmtf
from puma_plant.params import Puma600, load_puma600

from .. import scenario as scenarios
from ..metrics import move_metrics


def arms(s: scenarios.Scenario) -> tuple[Puma600, Puma600]:
    """(plant, believed): the arm as it is and as the controllers and planners model it."""
    base = load_puma600()
    return (base.with_payload(s.plant.payload_mass, s.plant.payload_offset),
            base.with_payload(s.controller.model_payload_mass, s.controller.model_payload_offset))


def nmtf_config(s: scenarios.Scenario, believed: Puma600) -> nmtf.ControllerConfig:
    """The controller configuration the FMU builds from the scenario's parameters."""
    c = s.controller
    extra: dict[str, Any] = {}
    if c.b_p is not None:
        extra["b_p"] = c.b_p
    if c.b_v is not None:
        extra["b_v"] = c.b_v
    return nmtf.default_config(believed, s.move.q_target, c.sample_period, lam=c.lam, eta=c.eta, sync=c.sync,
                               sync_every=c.sync_every, variant=c.variant, **extra)


def metrics(t, q, qd, u, qf, lam: float, u_max) -> dict[str, Any]:
    """``orchestrator.metrics.move_metrics`` of a record, as a plain dict."""
    return move_metrics(t, q, qd, u, np.array(qf), lam, np.array(u_max)).as_dict()
