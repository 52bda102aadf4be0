"""Never a stale plan: what the measured state's departure from the plan is worth (:func:`deviation_cost`), and
the action and the plan a surprise asks for (``_surprise``; item 7 of :mod:`nmtf_controller.plus`'s docstring)."""

from __future__ import annotations

from .. import plan as nlp
from .actions import ACTIONS, _law, predicted
from .planning import _replan
from .state import Line, PlusContext, PlusState, Vec3


def deviation_cost(ctx: PlusContext, state: PlusState, p: nlp.Plan, x: tuple[float, ...], t: float,
                   payload: float) -> float:
    """What the measured state's departure from the plan's prediction for now is worth, N m s: the first-order
    change of the plan's cost to go, sum_i |dJ/dx_i| |x_i - x_plan,i| (the solver's costates), 0 where the plan
    predicts nothing for t (before its start, after its end). At the first sample the plan's prediction is the
    state it was made from; where the model knows a lag, the plan followed through it (``state.shadow``).

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    state : PlusState
        The state after the previous sample (its ``k`` and ``origin`` are used).
    p : plan.Plan
        The plan applied now.
    x : tuple of 6 float
        The measured state (q, q'), rad and rad/s.
    t : float
        Now, s (the law's time).
    payload : float
        The payload the model carries, kg.

    Returns
    -------
    float
        N m s.
    """
    if state.k == 0 and state.origin is not None:
        ref, sens = state.origin, p.costate[:6] or (0.0,) * 6
    elif p.t0 - 1e-12 <= t <= p.t_end:
        ref, sens = predicted_now(ctx, state, p, t, payload), p.sensitivity_at(t)
    else:
        return 0.0
    return sum(abs(sens[i]) * abs(x[i] - ref[i]) for i in range(6))


def predicted_now(ctx: PlusContext, state: PlusState, p: nlp.Plan, t: float, payload: float) -> tuple[float, ...]:
    """The state the applied plan ``p`` predicts for t: where the model knows a lag, the plan followed through it
    (``state.shadow``, once it follows ``p``), else the plan's own transcription (:meth:`plan.Plan.state_at`).

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    state : PlusState
        The state after the previous sample.
    p : plan.Plan
        The plan applied now.
    t : float
        Now, s.
    payload : float
        The payload the model carries, kg.

    Returns
    -------
    tuple of 6 float
        (q, q'), rad and rad/s.
    """
    if ctx.lag and state.shadow is not None and state.shadow_t0 == p.t0:
        return state.shadow
    return p.state_at(ctx.model(payload), t, ctx.dyn.rk4_step)


def _surprise(ctx: PlusContext, payload: float, p: nlp.Plan, x: tuple[float, ...], t: float, t_a: float,
              sent: Vec3, hopeless: bool, line: Line, applied: Vec3 = (0.0, 0.0, 0.0)
              ) -> tuple[str, nlp.Plan | None, bool]:
    """The action for the coming period and the plan from where it leaves the arm: every action's end state
    predicted on the model, a re-plan from each, the cheapest completion (cost over the period plus the plan's J)
    among those that converged; the paper's law where none did. ``hopeless``: the departure is worth more than
    the whole plan, so keeping it is not tried."""
    best: tuple[float, str, nlp.Plan | None] | None = None
    fallback = None
    for action in ACTIONS:
        if action == "keep" and hopeless:
            continue
        x_a, spent = predicted(ctx, payload, _law(ctx, payload, action, p, t, line=line), x, sent, applied)
        new, ok = _replan(ctx, payload, x_a, t_a, p)
        if ok and (best is None or spent + new.J < best[0]):
            best = (spent + new.J, action, new)
        if action == "paper":
            fallback = new
    if best is None:
        return "paper", fallback, False
    return best[1], best[2], True
