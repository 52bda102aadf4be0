"""One sample of NMTF+ (:func:`step`): the plan applied, the guard, the re-plans, the bridges and the hand-off to
the PI stage."""

from __future__ import annotations

import math
import time

from .. import nmtf
from ..nmtf import NMTF, PI, NmtfState, pi_torque
from .actions import _clipped, _law, brake, line_from, predicted, track
from .estimate import _estimate
from .guard import _surprise, deviation_cost, predicted_now
from .planning import _replan
from .state import PlusContext, PlusState, Vec3

HANDOFF_TOLERANCE = 1e-6  # in sample periods: a plan ending this close after a sample ends at it


def step(ctx: PlusContext, state: PlusState, q: Vec3, qd: Vec3) -> tuple[Vec3, PlusState]:
    """One sample of NMTF+: the torque to hold over the next sample and the next state.

    Following a plan, the law compares the measured state with the plan's prediction for now
    (:func:`deviation_cost`); past ``stale_tolerance`` of the plan's cost it re-plans at once, keeping the plan,
    braking, tracking a straight line or handing over to the paper's law meanwhile, whichever completes cheapest
    on the model (item 7 of the package's docstring). A re-plan that misses its budget is tried again at once from a
    straight line; where that fails too, the law keeps what it applies (a plan still guarded, or the paper's law).

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    state : PlusState
        The state after the previous sample (:func:`first_plan` before the first).
    q, qd : tuple of 3 float
        The measured angles (rad) and velocities (rad/s).

    Returns
    -------
    u : tuple of 3 float
        Torque to hold until the next sample, N m, within [u_min, u_max].
    state : PlusState
        The next state (``state`` is not changed: it is immutable).
    """
    cfg, pc, dt = ctx.cfg, ctx.pcfg, ctx.cfg.sample_period
    t = state.k * dt
    x = (*q, *qd)
    s_bb, s_br, payload = _estimate(ctx, state, x)
    plan, pending, bridge, draft = state.plan, state.pending, state.bridge, state.draft
    replans, missed, stale, bridged = state.replans, state.missed, state.stale, state.bridged
    wall_max, late, next_replan = state.replan_wall_max, state.replans_late, state.next_replan
    lead = pc.input_delay * dt  # the output of this sample is held by the plant from t + lead
    forced, braking, line = state.forced, state.braking, state.line
    streak, last_surprise, distrusted = state.streak, state.last_surprise, state.distrusted
    if pending is not None and t + lead >= pending.t0 - 0.5 * dt:
        if bridge is None or bridge.mode == (NMTF, NMTF, NMTF):  # a bridge in its PI stage finishes the move
            plan, bridge, braking, line = pending, None, False, None
        pending, forced = None, False  # the guard watches the plan it asked for from now
    moving = state.mode == (NMTF, NMTF, NMTF)
    due, surprised = state.k >= next_replan, False
    if moving and bridge is None and plan is not None and not forced:  # (no plan while braking or tracking)
        cost = deviation_cost(ctx, state, plan, x, t, payload)
        surprised = cost > pc.stale_tolerance * plan.J
    if surprised:
        streak = streak + 1 if state.k - last_surprise <= ctx.every + 1 else 1  # the plan it asked for failed at once
        last_surprise = state.k
        if streak >= pc.distrust_after:  # plans made from the measured state keep missing it: this model does not
            plan, bridge, pending, draft = None, NmtfState(), None, None  # predict the arm (an unmodelled drive,
            distrusted, surprised, stale = True, False, stale + 1  # a lasting fault); pure state feedback from now
    if moving and not distrusted and (surprised or (due and (plan is None or plan.t_end - (t + pc.replan_period)
                                                                >= pc.min_horizon))):
        t_a = t + pc.replan_period
        started = time.perf_counter()
        if surprised:  # act on the measured state (package docstring, item 7)
            line = line_from(ctx, payload, x, t + lead)
            action, new, ok = _surprise(ctx, payload, plan, x, t, t_a, state.u_prev, cost > plan.J, line,
                                         state.applied)
            if action != "keep":
                plan, bridge, braking = None, NmtfState() if action == "paper" else None, action == "brake"
            line = line if action == "track" else None
            stale, forced, draft, pending = stale + 1, True, None, None
        else:
            action = ("paper" if bridge is not None else "brake" if braking else "track" if line is not None
                      else "keep")
            x_a, _ = predicted(ctx, payload, _law(ctx, payload, action, plan, t, bridge, line), x, state.u_prev,
                               state.applied)
            new, ok = _replan(ctx, payload, x_a, t_a, draft if draft is not None else plan)
        wall = time.perf_counter() - started
        wall_max, late = max(wall_max, wall), late + (wall > pc.replan_period)
        if ctx.timings is not None:
            ctx.timings.append(("surprise" if surprised else "regular", wall))
        if ok:
            pending, draft, replans = new, None, replans + 1
        else:
            draft, missed = new, missed + 1
            if braking or line is not None:  # no plan from where the brake or the tracker leaves the arm: the
                braking, line, bridge = False, None, NmtfState()  # paper's law takes it to the target
        next_replan = state.k + ctx.every
    mode, integ = list(state.mode), list(state.integ)
    g_f = ctx.holding(payload)
    following = (bridge is None and not braking and line is None and moving and plan is not None
                 and t + lead < plan.t_end - HANDOFF_TOLERANCE * dt)
    if bridge is not None:
        u, bridge = nmtf.step(ctx.model(payload), cfg, ctx.final_params(payload), bridge, q, qd)
        mode, bridged = list(bridge.mode), bridged + 1
    elif braking:
        u, bridged = brake(ctx, payload, q, qd), bridged + 1
    elif line is not None:
        u, bridged = track(ctx, payload, line, t + lead, q, qd), bridged + 1
    elif following:
        u = _clipped(cfg, plan.mean_torque(t + lead, t + lead + dt, g_f))
    else:
        if mode != [PI, PI, PI]:
            for j in range(3):
                if mode[j] != PI:
                    mode[j], integ[j] = PI, g_f[j]  # bumpless: from the holding torque at the target
        out = []
        for j in range(3):
            u_j, integ[j] = pi_torque(cfg, j, cfg.q_target[j] - q[j], cfg.qd_target[j] - qd[j], integ[j])
            out.append(u_j)
        u = (out[0], out[1], out[2])
    applied, applied_mean, shadow, shadow_t0 = state.applied, state.applied_mean, None, math.nan
    if ctx.lag:  # the torque the plant applies over this sample (the model's lag), and the plan followed through it
        applied, applied_mean = ctx.applied(state.applied, state.u_prev if pc.input_delay else u)
        if following:
            base = predicted_now(ctx, state, plan, t, payload)
            shadow, shadow_t0 = ctx.dyn.rk4_step(ctx.model(payload), base, applied_mean, dt), plan.t0
    new_state = PlusState(k=state.k + 1, u_prev=u, u_prev2=state.u_prev, mode=(mode[0], mode[1], mode[2]),
                          integ=(integ[0], integ[1], integ[2]), plan=plan, pending=pending, draft=draft,
                          replans=replans, missed=missed, x_prev=x, s_bb=s_bb, s_br=s_br, payload=payload,
                          bridge=bridge, braking=braking, line=line, stale=stale, bridged=bridged,
                          next_replan=next_replan, forced=forced, replan_wall_max=wall_max, replans_late=late,
                          streak=streak, last_surprise=last_surprise, distrusted=distrusted, applied=applied,
                          applied_mean=applied_mean, shadow=shadow, shadow_t0=shadow_t0)
    return u, new_state
