"""NMTF+ as pure functions: the plan's torques, the coupled problem's solutions, the latency model, the estimate.

CasADi is in the test extra (CI runs all of this); without it only the tests of plain functions run.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from nmtf_controller import library, nmtf, plan, plus
from puma_plant import dynamics
from puma_plant.params import load_puma600

ARM = load_puma600()
MODEL = dynamics.ArmModel.from_params(ARM)
Q0, QF = tuple(math.radians(v) for v in (45, -30, 150)), tuple(math.radians(v) for v in (0, -60, 210))
CFG = nmtf.default_config(ARM, QF, 1e-3)


def a_plan(T: float = 0.2, t0: float = 0.1) -> plan.Plan:
    u = tuple(float((i % 7) - 3) * 10.0 + j for i in range(plan.N) for j in range(3))
    return plan.Plan(t0, T, (0.0,) * (6 * (plan.N + 1)), u, 0.0, 0)


@pytest.mark.parametrize(("t_a", "t_b"), [(0.1, 0.101), (0.1234, 0.1301), (0.05, 0.12), (0.295, 0.31),
                                          (0.2999, 0.3001), (0.31, 0.32)])
def test_mean_torque_is_the_integral_of_the_piecewise_constant_plan(t_a: float, t_b: float) -> None:
    p, after = a_plan(), (1.0, 2.0, 3.0)
    n = 20000
    acc = [0.0, 0.0, 0.0]
    for i in range(n):  # midpoint rule on a fine grid: an independent evaluation of the same integral
        t = t_a + (i + 0.5) * (t_b - t_a) / n
        if t >= p.t_end:
            u = after
        else:
            k = min(max(int((t - p.t0) / (p.T / plan.N)), 0), plan.N - 1)
            u = p.torque(k)
        acc = [a + v / n for a, v in zip(acc, u, strict=True)]
    assert p.mean_torque(t_a, t_b, after) == pytest.approx(acc, abs=2e-3 * 30)


def test_straight_guess_starts_at_x0_ends_at_the_target_at_rest() -> None:
    T, xs, us = plus.straight_guess(MODEL, CFG, (*Q0, 0.0, 0.0, 0.0), 0.3)
    assert T == 0.3 and len(xs) == 6 * (plan.N + 1) and len(us) == 3 * plan.N
    assert xs[:6] == pytest.approx([*Q0, 0, 0, 0]) and xs[-6:] == pytest.approx([*QF, 0, 0, 0], abs=1e-12)
    assert all(lo <= u <= hi for k in range(plan.N) for u, lo, hi in
               zip(us[3 * k:3 * k + 3], CFG.u_min, CFG.u_max, strict=True))


casadi = pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")


def context(**settings) -> plus.PlusContext:
    return plus.make_context(CFG, plus.PlusConfig(**settings), ARM)


def test_the_first_plan_replayed_on_the_plant_reaches_the_target() -> None:
    """The plan's model is the plant's dynamics: its torques, applied with 1 ms RK4 substeps, end at (q_f, 0)."""
    p = plus.first_plan(context(), Q0, (0.0, 0.0, 0.0)).plan
    x = (*Q0, 0.0, 0.0, 0.0)
    for k in range(plan.N):
        x = dynamics.integrate(MODEL, x, p.torque(k), p.T / plan.N, 1e-3)
    assert max(abs(x[j] - QF[j]) for j in range(3)) < math.radians(0.05)
    assert max(abs(v) for v in x[3:]) < 0.01
    assert all(abs(u) <= m * (1 + 1e-9) for k in range(plan.N) for u, m in zip(p.torque(k), ARM.u_max,
                                                                                strict=True))
    fuel = sum(abs(u) for u in p.u) * p.T / plan.N
    assert pytest.approx(p.J, rel=1e-6) == 100.0 * p.T + fuel  # the solver relaxes the bounds by ~1e-8
    assert 64.0 < p.J < 66.0  # the coupled optimum of case II is 64.6 N m s on a fine grid (docs/benchmarks.md)


def test_the_uncompiled_problem_gives_the_compiled_solution() -> None:
    """Without a compiled library NMTF+ solves the same problem, only slower."""
    ctx = context()
    compiled = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0)).plan
    slow = plus.PlusContext(ctx.cfg, ctx.pcfg, ARM, plan.Solver(300, None, cold=True), ctx.replan, ctx.rescue)
    assert ctx.first.compiled and not slow.first.compiled
    other = plus.first_plan(slow, Q0, (0.0, 0.0, 0.0)).plan
    assert abs(other.J - compiled.J) < 1e-6 * compiled.J and abs(other.T - compiled.T) < 1e-5 * compiled.T


def test_a_re_plan_applies_one_period_later_from_the_predicted_state() -> None:
    ctx = context()
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x = (*Q0, 0.0, 0.0, 0.0)
    u, state = plus.step(ctx, state, x[:3], x[3:])  # sample 0: re-plans for t = 20 ms
    pending = state.pending
    assert pending is not None and pending.t0 == pytest.approx(0.02, abs=1e-15) and state.plan is not pending
    predicted = (*Q0, 0.0, 0.0, 0.0)
    g_f = dynamics.gravity(MODEL, QF)
    for i in range(20):  # what the law applies until then, on its model
        uu = tuple(min(max(v, -m), m) for v, m in zip(state.plan.mean_torque(i * 1e-3, (i + 1) * 1e-3, g_f),
                                                       ARM.u_max, strict=True))
        predicted = dynamics.rk4_step(MODEL, predicted, uu, 1e-3)
    assert pending.x[:6] == pytest.approx(predicted, abs=1e-9)
    for k in range(1, 21):
        x = dynamics.rk4_step(MODEL, x, u, 1e-3)
        u, state = plus.step(ctx, state, x[:3], x[3:])
        assert (state.plan is pending) == (k == 20)


def test_the_payload_estimate_finds_the_load_from_the_measured_motion() -> None:
    """Believing 0 kg, driving an arm that carries 2.25 kg: the estimate converges to 2.25 kg."""
    loaded = dynamics.ArmModel.from_params(ARM.with_payload(2.25))
    ctx = context()
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x = (*Q0, 0.0, 0.0, 0.0)
    estimates = []
    for _ in range(60):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x = dynamics.integrate(loaded, x, u, 1e-3, 1e-3)
        estimates.append(state.payload)
    assert estimates[0] == 0.0  # no interval measured yet
    assert estimates[-1] == pytest.approx(2.25, abs=0.01)


def test_without_estimation_the_believed_payload_is_kept() -> None:
    loaded = dynamics.ArmModel.from_params(ARM.with_payload(2.25))
    ctx = context(estimate_payload=False)
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x = (*Q0, 0.0, 0.0, 0.0)
    for _ in range(40):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x = dynamics.integrate(loaded, x, u, 1e-3, 1e-3)
    assert state.payload == 0.0


def test_a_re_plan_that_misses_its_budget_is_tried_again_at_once_from_a_straight_line() -> None:
    ctx = context(max_iter=1)  # no warm re-plan converges in one iteration; the straight-line retry does
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    first = state.plan
    x = (*Q0, 0.0, 0.0, 0.0)
    for _ in range(45):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x = dynamics.rk4_step(MODEL, x, u, 1e-3)
    assert state.plan is not first and state.plan.t0 == pytest.approx(0.04)
    assert state.missed == 0 and state.replans == 3 and state.bridge is None


def starved(ctx: plus.PlusContext) -> plus.PlusContext:
    """The context with re-plans that never converge (one iteration for the warm try and for the retry)."""
    lib = library.find_library()
    return plus.PlusContext(ctx.cfg, ctx.pcfg, ARM, ctx.first, plan.Solver(1, lib), plan.Solver(1, lib, cold=True))


def test_when_no_re_plan_converges_the_plan_is_kept_while_the_arm_follows_it() -> None:
    ctx = starved(context())
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    first = state.plan
    x = (*Q0, 0.0, 0.0, 0.0)
    for _ in range(45):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x = dynamics.rk4_step(MODEL, x, u, 1e-3)
    assert state.plan is first and state.pending is None and state.bridge is None
    assert state.missed == 3 and state.replans == 0 and state.stale == 0 and state.draft is not None


def test_replan_period_must_be_a_multiple_of_the_sample_period() -> None:
    with pytest.raises(ValueError, match="whole multiple"):
        context(replan_period=0.0205)


def test_with_a_one_sample_input_delay_the_law_still_comes_to_rest_near_the_optimum() -> None:
    """A parallel master holds every output one sample late: input_delay = 1 plans for that."""
    def run(delay: int) -> tuple[float, tuple[float, ...]]:
        ctx = context(input_delay=delay)
        state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
        x, held, cost = (*Q0, 0.0, 0.0, 0.0), state.u_prev, 0.0
        for _ in range(240):
            if max(abs(x[j] - QF[j]) for j in range(3)) < math.radians(0.05) and max(map(abs, x[3:])) < 0.01:
                break  # at rest: J to rest is complete
            u, state = plus.step(ctx, state, x[:3], x[3:])
            applied = held if delay else u
            x = dynamics.integrate(MODEL, x, applied, 1e-3, 1e-3)
            held = u
            cost += 1e-3 * (100.0 + sum(abs(v) for v in applied))
        return cost, x

    for delay in (0, 1):
        cost, x = run(delay)
        assert max(abs(x[j] - QF[j]) for j in range(3)) < math.radians(0.05), delay
        assert cost < 1.01 * 64.6, (delay, cost)  # the coupled optimum of case II (docs/benchmarks.md)


def test_ignoring_the_delay_costs_more_than_planning_for_it() -> None:
    """The same delayed plant with input_delay = 0 (the law believes its torque acts at once) ends worse."""
    ctx = context(input_delay=0)
    state = plus.first_plan(ctx, Q0, (0.0, 0.0, 0.0))
    x, held = (*Q0, 0.0, 0.0, 0.0), state.u_prev
    for _ in range(230):
        u, state = plus.step(ctx, state, x[:3], x[3:])
        x = dynamics.integrate(MODEL, x, held, 1e-3, 1e-3)
        held = u
    assert max(abs(x[j] - QF[j]) for j in range(3)) > math.radians(0.05) or max(abs(v) for v in x[3:]) > 0.01


def test_a_target_next_to_an_end_stop_is_planned_to() -> None:
    """Issue 32 P8: a target 0.1 deg inside joint 3's stop (225 deg) gave "no plan converged": the plans' 0.2 deg
    margin cut the target off. The margin never cuts off the target now (nor the start)."""
    qf = (QF[0], QF[1], math.radians(224.9))
    cfg = nmtf.default_config(ARM, qf, 1e-3)
    p = plus.first_plan(plus.make_context(cfg, plus.PlusConfig(), ARM), Q0, (0.0, 0.0, 0.0)).plan
    x = (*Q0, 0.0, 0.0, 0.0)
    for k in range(plan.N):
        x = dynamics.integrate(MODEL, x, p.torque(k), p.T / plan.N, 1e-3)
    assert abs(x[2] - qf[2]) < math.radians(0.05) and x[2] < ARM.q_max[2]
    assert max(p.x[6 * k + 2] for k in range(plan.N + 1)) <= qf[2] + 1e-6  # never nearer the stop than the target


def test_a_lambda_past_the_converging_range_is_named_when_no_plan_converges() -> None:
    """Issue 32 P8: lambda = 1e7 (inside the FMU's declared range) said only "no plan converged", in radians."""
    cfg = dataclasses.replace(CFG, lam=1e7)
    with pytest.raises(ValueError) as refused:
        plus.first_plan(plus.make_context(cfg, plus.PlusConfig(first_max_iter=40), ARM), Q0, (0.0, 0.0, 0.0))
    text = str(refused.value)
    assert "q_target = [0, -60, 210] deg" in text and "within 40 iterations" in text
    assert "lambda = 1e+07 N.m is above 1e+06" in text and "law = 0" in text
