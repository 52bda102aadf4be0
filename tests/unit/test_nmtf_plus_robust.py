"""NMTF+ when the world departs from its plan: the guard against a stale plan, the paper's law as a bridge and the
retries, as pure functions on the controller's own model (CasADi is in the test extra; CI runs all of this)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from nmtf_controller import library, nmtf, plan, plus
from nmtf_controller.plus import actions, planning
from puma_plant import actuator, dynamics
from puma_plant.params import load_puma600

casadi = pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
Q0, QF = tuple(math.radians(v) for v in (45, -30, 150)), tuple(math.radians(v) for v in (0, -60, 210))
CFG = nmtf.default_config(ARM, QF, 1e-3)
DT, LAM = 1e-3, 100.0
REST = (math.radians(0.05), 0.01)
KNOCK = (61, (0.0, 0.0, 0.0, 0.0, -3.0, 0.0))  # just after a scheduled re-plan joint 2 is knocked: -3 rad/s


def context(**settings) -> plus.PlusContext:
    return plus.make_context(CFG, plus.PlusConfig(**settings), ARM)


def at_rest(x: tuple[float, ...]) -> bool:
    return max(abs(x[j] - QF[j]) for j in range(3)) <= REST[0] and max(map(abs, x[3:])) <= REST[1]


def run(ctx: plus.PlusContext, steps: int = 700, knock=None, fault=actuator.NO_FAULT, measured_first=None):
    """The sampled loop on the model: J to rest (inf if never), the last state, every sample's law state and
    output. ``knock`` = (k, dx) adds dx to the arm's state at sample k; ``measured_first`` = (q, qd) is what the
    first plan is made from (the arm itself starts at Q0, at rest)."""
    state = plus.first_plan(ctx, *(measured_first or (Q0, (0.0, 0.0, 0.0))))
    x = (*Q0, 0.0, 0.0, 0.0)
    cost, states, outputs = 0.0, [], []
    for k in range(steps):
        if knock is not None and k == knock[0]:
            x = tuple(a + b for a, b in zip(x, knock[1], strict=True))
        if at_rest(x) and k > 10:
            return cost, x, states, outputs
        u, state = plus.step(ctx, state, x[:3], x[3:])
        states.append(state)
        outputs.append(u)
        x, _ = actuator.advance(MODEL, x, u, k * DT, DT, DT, fault)
        cost += DT * (LAM + sum(abs(v) for v in u))
    return math.inf, x, states, outputs


def paper_law_cost(knock=None, fault=actuator.NO_FAULT) -> float:
    """J to rest of the paper's law on the same arm and disturbance."""
    p_final = nmtf.final_params(MODEL, CFG)
    state, x, cost = nmtf.initial_state(MODEL, Q0), (*Q0, 0.0, 0.0, 0.0), 0.0
    for k in range(700):
        if knock is not None and k == knock[0]:
            x = tuple(a + b for a, b in zip(x, knock[1], strict=True))
        if at_rest(x) and k > 10:
            return cost
        u, state = nmtf.step(MODEL, CFG, p_final, state, x[:3], x[3:])
        x, _ = actuator.advance(MODEL, x, u, k * DT, DT, DT, fault)
        cost += DT * (LAM + sum(abs(v) for v in u))
    return math.inf


def test_the_guard_fires_at_the_knock_and_the_law_recovers() -> None:
    cost, x, states, _ = run(context(), knock=KNOCK)
    assert states[KNOCK[0] - 1].stale == 0 and states[KNOCK[0]].stale == 1  # at the very sample it is measured
    adopted = states[KNOCK[0] + 20].plan  # the plan made then applies one period later
    assert adopted is not None and adopted.t0 == pytest.approx((KNOCK[0] + 20) * DT)
    assert math.isfinite(cost) and at_rest(x)
    blind, _, blind_states, _ = run(context(stale_tolerance=math.inf), knock=KNOCK)
    assert blind_states[-1].stale == 0
    assert cost < blind  # acting on the measured state at once beats waiting for the next scheduled re-plan
    assert cost <= paper_law_cost(knock=KNOCK)


def test_nominal_runs_never_fire_the_guard() -> None:
    cost, _, states, _ = run(context())
    assert states[-1].stale == 0 and states[-1].bridged == 0 and states[-1].missed == 0
    assert cost < 1.01 * 64.6  # the coupled optimum of case II (docs/benchmarks.md)


def test_a_first_sample_unlike_the_first_plan_s_start_re_plans_from_it() -> None:
    """A host that leaves the inputs at their start values: the first plan is made from case III's start."""
    elsewhere = tuple(math.radians(v) for v in (-45, -150, 200))
    cost, x, states, _ = run(context(), measured_first=(elsewhere, (0.0, 0.0, 0.0)))
    assert states[0].stale == 1 and states[0].pending is not None and states[0].pending.t0 == pytest.approx(0.02)
    assert states[0].pending.x[:6] != pytest.approx(states[0].plan.x[:6] if states[0].plan else ())
    assert at_rest(x) and cost < 1.10 * 64.6
    assert cost <= paper_law_cost()


def test_a_missed_re_plan_never_leaves_the_arm_on_a_diverged_plan() -> None:
    """Re-plans that never converge: at the knock the plan is dropped for the paper's law, which is pure state
    feedback, and the arm comes to rest all the same."""
    lib = library.find_library()
    ctx = context()
    starved = plus.PlusContext(ctx.cfg, ctx.pcfg, ARM, ctx.first, plan.Solver(1, lib), plan.Solver(1, lib, cold=True))
    cost, x, states, outputs = run(starved, knock=KNOCK)
    k = KNOCK[0]
    assert states[k - 1].bridge is None and states[k].bridge is not None and states[k].plan is None
    # the output at the knock is the paper's law's first sample from the measured state
    before = states[k - 1]
    knocked = tuple(a + b for a, b in zip(_state_before(starved, k), KNOCK[1], strict=True))
    expected, _ = nmtf.step(MODEL, CFG, nmtf.final_params(MODEL, CFG), nmtf.NmtfState(), knocked[:3], knocked[3:])
    assert outputs[k] == expected and before.missed >= 2
    assert all(s.plan is None for s in states[k:])  # no plan ever converges again: the paper's law to the end
    assert math.isfinite(cost) and at_rest(x)


def _state_before(ctx: plus.PlusContext, k: int) -> tuple[float, ...]:
    """The arm's state at sample k of the undisturbed run (the same law, the same model)."""
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x = (*Q0, 0.0, 0.0, 0.0)
    for i in range(k):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x, _ = actuator.advance(MODEL, x, u, i * DT, DT, DT)
    return x


@pytest.mark.parametrize("joint", [1, 2])
def test_a_dropout_costs_no_more_than_under_the_paper_s_law(joint: int) -> None:
    fault = actuator.ActuatorFault(joint, 0.02, 0.02, 0.0)
    cost, x, states, _ = run(context(), fault=fault)
    assert at_rest(x) and states[-1].stale >= 1
    assert cost <= paper_law_cost(fault=fault)
    assert not states[-1].distrusted  # a fault of one period is re-planned around, the model still trusted


def test_a_lasting_fault_hands_the_move_to_the_paper_s_law() -> None:
    """Joint 2 delivering 60 % of its torque for good: every plan made from the measured state misses it at its
    first sample, so after three in a row NMTF+ stops planning and the paper's law brings the arm to rest."""
    fault = actuator.ActuatorFault(2, 0.0, 10.0, 0.6)
    cost, x, states, _ = run(context(), steps=1500, fault=fault)
    assert math.isfinite(cost) and at_rest(x)
    k = next(i for i, st in enumerate(states) if st.distrusted)
    assert states[k].stale == plus.DEFAULTS.distrust_after and states[k].plan is None and states[k].bridge is not None
    assert all(st.distrusted and st.plan is None and st.pending is None for st in states[k:])
    assert states[-1].replans == states[k].replans  # no plan after it


def test_the_deviation_cost_is_the_first_order_change_of_the_plan_s_cost() -> None:
    """The guard's measure: sum |dJ/dx| |dx| with the solver's costates, which predict the cost of a re-solve
    from a nearby start (finite differences of the plan's J)."""
    ctx = context()
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    p = state.plan
    for i, d in ((1, 1e-3), (4, 1e-2)):
        x = [*Q0, 0.0, 0.0, 0.0]
        x[i] += d
        other = plus.first_plan(ctx, tuple(x[:3]), tuple(x[3:])).plan
        assert (other.J - p.J) / d == pytest.approx(p.costate[i], rel=0.05)
        assert plus.deviation_cost(ctx, state, p, tuple(x), 0.0, 0.0) == pytest.approx(abs(p.costate[i]) * d)
    assert plus.deviation_cost(ctx, replace(state, k=1), p, p.state_at(MODEL, 0.001), 0.001, 0.0) == 0.0


def test_the_brake_holds_the_arm_at_rest_and_stops_it_in_motion() -> None:
    ctx = context()
    q = (0.3, math.radians(-40), math.radians(160))
    assert plus.brake(ctx, 0.0, q, (0.0, 0.0, 0.0)) == pytest.approx(dynamics.gravity(MODEL, q), abs=1e-12)
    x = (*q, 0.5, -0.4, 0.3)
    for _ in range(100):  # 0.1 s: five times the brake's time constant (one re-plan period)
        x = dynamics.rk4_step(MODEL, x, plus.brake(ctx, 0.0, x[:3], x[3:]), DT)
    assert max(map(abs, x[3:])) < 0.01 * 0.5
    assert all(lo <= u <= hi for u, lo, hi in zip(plus.brake(ctx, 0.0, q, (50.0, -50.0, 50.0)), CFG.u_min, CFG.u_max,
                                                  strict=True))


def test_the_tracker_follows_its_line_to_the_target_and_starts_on_its_feedforward() -> None:
    """On the model, from rest at the line's start, the tracker's first torque is the line's own inverse dynamics
    (no error to close), and it brings the arm to rest at the target by the line's end."""
    ctx = context()
    x = (*Q0, 0.0, 0.0, 0.0)
    line = plus.line_from(ctx, 0.0, x, 0.0)
    assert plus.TRACK_FACTOR * plus.bang_time(MODEL, CFG, x) == line.T
    acc = tuple(6.0 * (QF[j] - Q0[j]) / line.T ** 2 for j in range(3))
    expected = actions._clipped(CFG, dynamics.inverse_dynamics(MODEL, Q0, (0.0, 0.0, 0.0), acc))
    assert plus.track(ctx, 0.0, line, 0.0, Q0, (0.0, 0.0, 0.0)) == pytest.approx(expected, rel=1e-12)
    for k in range(round(line.T / DT) + 100):
        x = dynamics.rk4_step(MODEL, x, plus.track(ctx, 0.0, line, k * DT, x[:3], x[3:]), DT)
    assert at_rest(x)


def test_a_surprise_takes_the_action_that_completes_cheapest_on_the_model() -> None:
    """At a first sample far from the first plan's start every action is re-planned from; the one taken has the
    lowest predicted cost over the period plus its plan's J."""
    ctx = context()
    elsewhere = tuple(math.radians(v) for v in (-45, -150, 200))
    state = plus.first_plan(ctx, elsewhere, (0.0, 0.0, 0.0))
    x = (*Q0, 0.0, 0.0, 0.0)
    costs, line = {}, plus.line_from(ctx, 0.0, x, 0.0)
    for action in ("brake", "paper", "track"):
        law = actions._law(ctx, 0.0, action, state.plan, 0.0, line=line)
        x_a, spent = plus.predicted(ctx, 0.0, law, x, state.u_prev)
        new, ok = planning._replan(ctx, 0.0, x_a, 0.02, state.plan)
        assert ok
        costs[action] = spent + new.J
    _, after = plus.step(ctx, state, x[:3], x[3:])
    taken = ("paper" if after.bridge is not None else "brake" if after.braking else "track"
             if after.line is not None else "keep")
    assert taken in costs and costs[taken] == min(costs.values())
    assert after.line is None or after.line == line


@pytest.mark.parametrize("action", ["brake", "track"])
def test_a_brake_or_tracker_whose_re_plan_fails_hands_over_to_the_paper_s_law(action: str) -> None:
    """The arm never waits away from its target on a feedback meant for one period: braking or tracking, a failed
    re-plan brings in the paper's law."""
    lib = library.find_library()
    ctx = context()
    starved = plus.PlusContext(ctx.cfg, ctx.pcfg, ARM, ctx.first, plan.Solver(1, lib), plan.Solver(1, lib, cold=True))
    holding = (dict(braking=True) if action == "brake"
               else dict(line=plus.line_from(ctx, 0.0, (*Q0, 0.0, 0.0, 0.0), 0.0)))
    before = replace(plus.first_plan(starved, Q0, (0.0, 0.0, 0.0)), plan=None, **holding)
    u, after = plus.step(starved, before, Q0, (0.0, 0.0, 0.0))
    assert not after.braking and after.line is None and after.bridge is not None and after.missed == 1
    expected, _ = nmtf.step(MODEL, CFG, nmtf.final_params(MODEL, CFG), nmtf.NmtfState(), Q0, (0.0, 0.0, 0.0))
    assert u == expected


@pytest.mark.parametrize("action", plus.ACTIONS)
def test_with_an_input_delay_a_prediction_holds_every_output_one_sample_late(action: str) -> None:
    """A parallel master: the plant holds at sample i what the law output at i - 1 (at i = 0, the output sent
    before); the prediction a surprise is judged by must be that loop, whatever the action."""
    ctx = context(input_delay=1)
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x0, sent = (*Q0, 0.2, -0.3, 0.1), (5.0, -80.0, 20.0)
    line = plus.line_from(ctx, 0.0, x0, DT)
    law = actions._law(ctx, 0.0, action, state.plan, 0.0, line=line)
    x, held, cost = x0, sent, 0.0
    for i in range(20):
        out = law(i, x)
        x = dynamics.rk4_step(MODEL, x, held, DT)
        cost += DT * (LAM + sum(abs(v) for v in held))
        held = out
    got = plus.predicted(ctx, 0.0, actions._law(ctx, 0.0, action, state.plan, 0.0, line=line), x0, sent)
    assert got == (x, pytest.approx(cost, rel=1e-12))
