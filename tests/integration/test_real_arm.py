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


def real_run(name: str, law: str, sets=()):
    from nmtf_controller import plus

    s = scenario.load(name, sets=["plant.preset=puma560_like", f"controller.law={law}", "run.end_time=1.5", *sets])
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


KNOWN = ["controller.model_preset=puma560_like", "plant.actuator_time_constant=[0, 0, 0]",
         "controller.model_time_constant=[0, 0, 0]", "plant.encoder_resolution_deg=[0, 0, 0]",
         "plant.velocity_output=exact"]
LAG = ["controller.model_preset=puma560_like", "plant.encoder_resolution_deg=[0, 0, 0]", "plant.velocity_output=exact"]


def test_nmtf_plus_told_the_actuator_lag_follows_its_plans_through_it() -> None:
    """Issue 28: told the 1 ms lag (``model.actuator.time_constant``, here by its model preset), NMTF+ predicts,
    guards and estimates through it: on case III no surprise and a cheaper move than told friction and armature
    only, whose guard reads the lag as departures from the plan (measured 140.9 against 144.4 N m s, 3
    surprises)."""
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    told, m_told = real_run("case-iii", "nmtf+", LAG)
    blind, m_blind = real_run("case-iii", "nmtf+", [*LAG, "controller.model_time_constant=[0, 0, 0]"])
    assert told.final_state.stale == 0 and blind.final_state.stale > 0
    assert math.isfinite(m_told["time_to_rest"])
    assert m_told["cost_to_rest"] < 0.99 * m_blind["cost_to_rest"]


def test_nmtf_plus_whose_model_knows_the_friction_and_motor_inertia_reaches_that_arms_optimum() -> None:
    """Issue 28: told the drives' friction and armature (``controller.model_preset``), NMTF+ plans on that arm
    (``puma_plant.drive.smooth_rk4_step``) and, on that arm without the lag and the encoders it is not told of,
    costs what the arm's own coupled optimum costs (friction and armature in it too): measured 1.003 x on case II,
    where believing the ideal arm it cost 1.69 x and handed the move to the paper's law."""
    pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")
    from types import SimpleNamespace

    from orchestrator import verdict

    rec, m = real_run("case-ii", "nmtf+", KNOWN)
    assert not rec.final_state.distrusted and rec.final_state.stale == 0  # its plans predict this arm
    s = scenario.load("case-ii", sets=["plant.preset=puma560_like", "controller.law=nmtf+", *KNOWN])
    run = SimpleNamespace(t=rec.t, column_block=lambda n: {"q": rec.q, "qd": rec.qd, "u": rec.u}[n])
    opt = verdict.optimum_figures(s, run, SimpleNamespace(**m))
    assert opt["success"] and not opt["rigid_plant"]
    assert m["cost_to_rest"] <= 1.01 * opt["J_opt"] and m["time_to_rest"] <= 1.02 * opt["T_opt"]
