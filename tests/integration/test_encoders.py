"""The paper's law (law 0) with 1e-4 rad encoders and differenced velocities (``plant.velocity_output =
difference``), told its counts (``controller.model_encoder_resolution_deg``), in process (the FMUs' loop, 1 ms):
on the paper's arm with only the encoders, and on ``plant.preset = puma560_like`` (friction, motor inertia, a 1 ms
lag, whose encoders are 1.0, 0.73 and 1.17e-4 rad), it comes to rest on each paper case, no torque reverses once
the joints have handed off to the PI stage and the PI's torque at rest stays small. On the paper's arm it also
reverses less often than the same law told nothing, which chattered from bound to bound in its end game (case II:
25 and 24 reversals on joints 2 and 3) and whose PI kicked 60-80 N m at every count; on puma560_like the friction
hid that (its joints stick), and told or not the law reverses 4-20 times a joint there, as it does with exact
sensing (5-7): the drives it does not know, not the encoders (docs/controller.md, "Encoders")."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from orchestrator import scenario
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.mapping import believed_arm, controller_config, plant_arm, plant_drive, rest_counts, world
from orchestrator.metrics import move_metrics, torque_reversals

R_DEG = math.degrees(1e-4)
ENCODERS = {  # the paper's arm with only the encoders, and the real arm's drives
    "encoders": ["plant.preset=ideal", f"plant.encoder_resolution_deg=[{R_DEG}, {R_DEG}, {R_DEG}]",
                 "plant.velocity_output=difference"],
    "puma560_like": ["plant.preset=puma560_like"],
}
RIPPLE = 0.2  # of u_max: the most the PI's torque moves about its median once the arm is at rest (measured 0.15)


def encoder_run(name: str, plant: str, told: bool):
    s = scenario.load(name, sets=[*ENCODERS[plant], "run.end_time=2.0"])
    if told:
        s = replace(s, controller=replace(s.controller, model_encoder_resolution=plant_drive(s).resolution))
    arm, believed, cfg = plant_arm(s), believed_arm(s), controller_config(s)
    assert cfg.encoder == (plant_drive(s).resolution if told else (0.0, 0.0, 0.0))
    rec = run_inprocess(arm, believed, cfg, s.move.q0, s.move.qd0, s.run.end_time, s.plant.max_step, **world(s))
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(s.move.q_target), s.controller.lam, np.array(arm.u_max),
                     rec.mode, counts=np.array(rest_counts(s)))
    return rec, m, np.array(arm.u_max)


def _check_told(name: str, plant: str, against_untold: bool) -> None:
    rec, m, u_max = encoder_run(name, plant, told=True)
    assert math.isfinite(m.time_to_rest), (name, plant)
    handed = int(np.flatnonzero(rec.mode.min(axis=1) > 0)[0])
    assert torque_reversals(rec.u[handed:], u_max) == [0, 0, 0]  # no chatter once in the PI stage
    rest = rec.u[rec.t >= m.time_to_rest]
    assert (np.abs(rest - np.median(rest, axis=0)).max(axis=0) <= RIPPLE * u_max).all()
    if against_untold:
        _, untold, _ = encoder_run(name, plant, told=False)
        assert sum(m.torque_reversals) <= sum(untold.torque_reversals)


def test_case_ii_with_encoders_told_comes_to_rest_without_chatter() -> None:
    """The fast tier's case: measured at rest at 0.277 s (exact sensing 0.300 s), J 80.0 N m s (83.4), reversals
    2, 3, 4 (told nothing: 2, 25, 24)."""
    _check_told("case-ii", "encoders", against_untold=False)


@pytest.mark.parametrize("plant", list(ENCODERS))
@pytest.mark.parametrize("name", ["case-i", "case-ii", "case-iii"])
def test_the_papers_cases_with_encoders_told_come_to_rest_without_chatter(name: str, plant: str) -> None:
    _check_told(name, plant, against_untold=plant == "encoders")
