"""Both laws on the arm of ``plant.preset = puma560_like`` (friction, motor inertia, a 1 ms actuator lag, 1e-4 rad
encoders, differenced velocities), believing the ideal arm, in process (the FMUs' loop; CasADi is in the test
extra): every paper case comes to rest, and NMTF+, whose model does not predict this arm, hands the move to the
paper's law instead of re-planning for ever."""

from __future__ import annotations

import math

import pytest

from orchestrator import scenario
from orchestrator.bench.cases import metrics
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.mapping import believed_arm, controller_config, plant_arm, plus_config, rest_counts, world


def real_run(name: str, law: str):
    from nmtf_controller import plus

    s = scenario.load(name, sets=["plant.preset=puma560_like", f"controller.law={law}", "run.end_time=1.5"])
    plant, believed, cfg = plant_arm(s), believed_arm(s), controller_config(s)
    ctx = plus.make_context(cfg, plus_config(s), believed) if law == "nmtf+" else None
    rec = run_inprocess(plant, believed, cfg, s.move.q0, s.move.qd0, s.run.end_time, s.plant.max_step,
                        plus_ctx=ctx, **world(s))
    return rec, metrics(rec.t, rec.q, rec.qd, rec.u, s.move.q_target, s.controller.lam, plant.u_max, rest_counts(s))


@pytest.mark.parametrize("name", ["case-i", "case-ii", "case-iii"])
def test_both_laws_come_to_rest_on_the_real_arm(name: str) -> None:
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    (_, nmtf), (rec, plus_m) = real_run(name, "nmtf"), real_run(name, "nmtf+")
    assert math.isfinite(nmtf["time_to_rest"]) and math.isfinite(plus_m["time_to_rest"])
    assert rec.final_state.distrusted  # friction it does not know: three plans in a row missed at once
    assert plus_m["cost_to_rest"] <= 1.05 * nmtf["cost_to_rest"]  # measured 0.64, 1.00, 1.04 of NMTF's J
