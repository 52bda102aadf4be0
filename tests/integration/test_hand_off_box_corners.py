"""The hand-off box holds on the nonlinear arm: from every corner of the box, for every shipped scenario and each
of Table VI's sample periods, the sampled PI loop stays within u_max and comes to rest (issue 15).

The points of every shipped scenario (each sweep point, each random move of ``random-200``), grouped by what
decides the PI loop: the design inputs and the plant. Each group's checked design (``design_for_scenario``) runs
from the box's 64 corners on the plant as it is (``orchestrator.design.corners``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from orchestrator import mapping, scenario
from orchestrator.design import design_for_scenario
from orchestrator.design.corners import corners, run_corners

TABLE_VI = (0.001, 0.002, 0.005, 0.01, 0.02)


def _loops() -> dict[str, scenario.Scenario]:
    """One point per distinct PI loop (design inputs and plant) over every shipped scenario, and case II at each
    of Table VI's sample periods (the dt-sweep is one of the scenarios)."""
    loops: dict[tuple, tuple[str, scenario.Scenario]] = {}
    for name in scenario.shipped():
        for assignment, point in scenario.load(name).iter_points():
            key = (mapping.design_inputs(point), mapping.plant_arm(point))
            loops.setdefault(key, (f"{name}[{scenario.point_label(assignment)}]" if assignment else name, point))
    return dict(loops.values())


LOOPS = _loops()


def test_every_table_vi_period_is_among_the_loops():
    periods = {p.controller.sample_period for p in LOOPS.values() if tuple(p.move.q_target) == tuple(
        math.radians(v) for v in (0.0, -60.0, 210.0)) and p.plant.payload_mass == 0.0}
    assert periods >= set(TABLE_VI)


def test_the_corners_are_the_boxs():
    dq, dqd = corners((0.1, 0.2, 0.3), (1.0, 2.0, 3.0))
    assert dq.shape == dqd.shape == (3, 64)
    points = {tuple(c) for c in zip(*dq, *dqd, strict=True)}
    assert len(points) == 64 and all(abs(v) in (0.1, 0.2, 0.3, 1.0, 2.0, 3.0) for p in points for v in p)


@pytest.mark.parametrize("name", list(LOOPS))
def test_from_every_corner_the_pi_stays_within_u_max_and_comes_to_rest(name: str):
    """The checked design's own corner runs (on the arm the controller believes), and where the plant differs
    (an unknown load) the corners run again on the plant as it is."""
    point = LOOPS[name]
    d = design_for_scenario(point)
    assert d.ok, d.verdict()
    assert d.verification.corners["ok"], d.verification.corners
    plant, believed = mapping.plant_arm(point), mapping.believed_arm(point)
    if plant != believed:
        run = run_corners(d, plant, believed)
        assert run.ok, run.as_dict()


def test_a_box_too_large_for_the_gains_fails_the_corner_runs():
    """The corner runs can fail: the case II design's gains from a box twice as large saturate the PI."""
    point = scenario.load("case-ii")
    d = design_for_scenario(point)
    big = replace(d, b_p=tuple(2.0 * b for b in d.b_p))
    run = run_corners(big, mapping.plant_arm(point), mapping.believed_arm(point))
    assert run.at_rest and not run.ok
    saturated = [j + 1 for j, (p, u) in enumerate(zip(run.peak_torque, run.u_max, strict=True)) if p >= u]
    assert saturated[:2] == [1, 2]
    from orchestrator.design.control_check import verify

    problems = verify(big, mapping.believed_arm(point)).problems  # a design's check refuses it
    assert [p.split("'s PI")[0] for p in problems] == [
        f"nonlinear arm: from a corner of the hand-off box joint {j}" for j in saturated]
