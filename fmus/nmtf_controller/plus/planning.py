"""NMTF+'s plans: the first plan from several straight-line starts (:func:`first_plan`), why none converged
(:func:`no_plan_reason`), and a re-plan warm-started from the plan it replaces, retried at once from a straight
line (``_replan``)."""

from __future__ import annotations

import math

from puma_plant import dynamics

from .. import plan as nlp
from ..nmtf import ControllerConfig
from .state import PlusContext, PlusState, Vec3

STARTS = (1.0, 1.5, 0.75)  # the first plan's starts: straight lines of these times a rough duration
RANGE_MARGIN = math.radians(0.2)  # plans keep this far from the end stops, which the sampled arm would hit
LAM_CONVERGES_MAX = 1e6  # N m: the largest lambda at which every paper case's first plan converged (5e6: case III
# did not); there each case is within 1 % of its minimum time already, so a larger lambda buys nothing


def straight_guess(model: dynamics.ArmModel, cfg: ControllerConfig, x0: tuple[float, ...], T: float,
                   dyn=dynamics) -> tuple[float, list[float], list[float]]:
    """A straight line in joint space with the smooth scaling 3s^2 - 2s^3 over T, its inverse-dynamics torques
    (``dyn``: the model's dynamics, :attr:`PlusContext.dyn`).

    Parameters
    ----------
    model : dynamics.ArmModel
        The model the torques are computed on.
    cfg : ControllerConfig
        Its target (rad) and torque bounds (N m) are used.
    x0 : tuple of 6 float
        Start state; only its angles (rad) are used (the line starts at rest).
    T : float
        Duration, s.
    dyn : module
        Dynamics with ``inverse_dynamics`` (default ``puma_plant.dynamics``).

    Returns
    -------
    T : float
        Duration, s.
    xs : list of float
        (N + 1) * 6 node states (q, q'), rad and rad/s.
    us : list of float
        N * 3 interval torques (inverse dynamics at each interval's first node, clipped to the bounds), N m.
    """
    q0, qf = x0[:3], cfg.q_target
    xs, us = [], []
    for k in range(nlp.N + 1):
        s = k / nlp.N
        pos, vel, acc = 3 * s * s - 2 * s ** 3, (6 * s - 6 * s * s) / T, (6 - 12 * s) / (T * T)
        q = tuple(q0[j] + (qf[j] - q0[j]) * pos for j in range(3))
        qd = tuple((qf[j] - q0[j]) * vel for j in range(3))
        xs += [*q, *qd]
        if k < nlp.N:
            u = dyn.inverse_dynamics(model, q, qd, tuple((qf[j] - q0[j]) * acc for j in range(3)))
            us += [min(max(u[j], cfg.u_min[j]), cfg.u_max[j]) for j in range(3)]
    return T, xs, us


def bang_time(model: dynamics.ArmModel, cfg: ControllerConfig, x0: tuple[float, ...], dyn=dynamics) -> float:
    """A rough duration: each joint's bang-bang time on half its authority at the start; the slowest.

    Parameters
    ----------
    model : dynamics.ArmModel
        The model whose D(q)^-1 gives the authority.
    cfg : ControllerConfig
        Its target (rad) and torque bounds (N m) are used.
    x0 : tuple of 6 float
        Start state; only its angles (rad) are used.
    dyn : module
        Dynamics with ``inverse_mass_matrix`` (default ``puma_plant.dynamics``).

    Returns
    -------
    float
        s, at least 0.05.
    """
    inv = dyn.inverse_mass_matrix(model, x0[:3])
    alpha = (inv[0], inv[3], inv[5])
    T = 0.05
    for j in range(3):
        a = 0.5 * alpha[j] * min(cfg.u_max[j], -cfg.u_min[j])
        T = max(T, 2.0 * math.sqrt(abs(cfg.q_target[j] - x0[j]) / a))
    return T


def resampled(p: nlp.Plan, t_a: float) -> tuple[float, list[float], list[float]]:
    """The rest of plan p from t_a on a fresh grid of N intervals: the warm start of a re-plan.

    Parameters
    ----------
    p : plan.Plan
        The plan to cut.
    t_a : float
        Absolute time the rest starts at, s.

    Returns
    -------
    T : float
        Duration, s.
    xs : list of float
        (N + 1) * 6 node states (q, q'), rad and rad/s.
    us : list of float
        N * 3 interval torques, N m.
    """
    T = p.t_end - t_a
    h_old, h = p.T / nlp.N, T / nlp.N
    xs, us = [], []
    for k in range(nlp.N + 1):
        s = min(max((t_a + k * h - p.t0) / h_old, 0.0), float(nlp.N))
        i = min(int(s), nlp.N - 1)
        f = s - i
        xs += [(1 - f) * p.x[6 * i + c] + f * p.x[6 * i + 6 + c] for c in range(6)]
        if k < nlp.N:
            us += list(p.mean_torque(t_a + k * h, t_a + (k + 1) * h, p.torque(nlp.N - 1)))
    return T, xs, us


def _solve(ctx: PlusContext, solver: nlp.Solver, payload: float, x0: tuple[float, ...], guess, t0: float):
    c = ctx.cfg
    qf = c.q_target  # the margin never cuts off the start or the target (a target next to a stop is reachable)
    q_min = tuple(min(v + RANGE_MARGIN, x0[j], qf[j]) for j, v in enumerate(ctx.arm.q_min))
    q_max = tuple(max(v - RANGE_MARGIN, x0[j], qf[j]) for j, v in enumerate(ctx.arm.q_max))
    d = ctx.pcfg.model_drive
    drive = () if d.rigid else (*d.viscous, *d.coulomb, *d.armature)
    return solver.solve(nlp.model_vector(ctx.model(payload)), c.lam, x0, c.q_target, c.u_max, c.u_min, q_min,
                        q_max, guess, t0, drive)


def first_plan(ctx: PlusContext, q0: Vec3, qd0: Vec3) -> PlusState:
    """The state before the first sample, with the first plan (from every start; the cheapest kept).

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    q0, qd0 : tuple of 3 float
        The angles (rad) and velocities (rad/s) measured at initialisation.

    Returns
    -------
    PlusState
        The first plan, u_prev = g(q0) (N m) and the believed payload.

    Raises
    ------
    ValueError
        No start converges (the message is :func:`no_plan_reason`'s).
    """
    payload = ctx.arm.payload.mass
    model = ctx.model(payload)
    hold = dynamics.gravity(model, q0)
    x0, t0 = (*q0, *qd0), ctx.pcfg.input_delay * ctx.cfg.sample_period
    if t0 > 0.0:  # a delayed plant holds the initial output g(q0) first: plan from where that leaves the arm
        x0 = ctx.dyn.rk4_step(model, x0, hold, t0)
    T = bang_time(model, ctx.cfg, x0, ctx.dyn)
    best = None
    for i, factor in enumerate(STARTS):
        if best is not None and i >= ctx.pcfg.starts:
            break  # the fallback starts are tried only where none of the configured ones converged
        p, ok = _solve(ctx, ctx.first, payload, x0, straight_guess(model, ctx.cfg, x0, factor * T, ctx.dyn), t0)
        if ok and (best is None or p.J < best.J):
            best = p
    if best is None:
        raise ValueError(no_plan_reason(ctx, q0))
    return PlusState(u_prev=hold, u_prev2=hold, plan=best, payload=payload, origin=(*q0, *qd0))


def no_plan_reason(ctx: PlusContext, q0: Vec3) -> str:
    """Why no first plan converged, in the FMU's terms: the move, the budget, and the cause where it is known.

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    q0 : tuple of 3 float
        The start angles, rad.

    Returns
    -------
    str
        The message of the first plan's ValueError.
    """
    c = ctx.cfg
    deg = ", ".join(f"{math.degrees(v):.6g}" for v in q0), ", ".join(f"{math.degrees(v):.6g}" for v in c.q_target)
    text = (f"no NMTF+ plan from q = [{deg[0]}] deg to q_target = [{deg[1]}] deg converged within "
            f"{ctx.pcfg.first_max_iter} iterations from any of {len(STARTS)} starts")
    if c.lam > LAM_CONVERGES_MAX:
        return (f"{text}: lambda = {c.lam:g} N.m is above {LAM_CONVERGES_MAX:g}, the largest at which NMTF+'s plans "
                "are known to converge (at 1e6 the paper's cases are within 1 % of their minimum time already): "
                "lower lambda, or use the paper's law (law = 0), which takes any lambda")
    return (f"{text} (the plans keep {math.degrees(RANGE_MARGIN):g} deg from the end stops, except where the move "
            "starts or ends nearer): use the paper's law (law = 0) for this move")


def _replan(ctx: PlusContext, payload: float, x_a: tuple[float, ...], t_a: float, warm: nlp.Plan | None
            ) -> tuple[nlp.Plan | None, bool]:
    """A plan from x_a at t_a: warm-started from ``warm`` (resampled) within the re-plan budget, and where that
    fails (or there is no warm start) at once from a straight line with the first plan's budget."""
    new, ok = None, False
    if warm is not None and warm.t_end > t_a + ctx.pcfg.min_horizon:
        new, ok = _solve(ctx, ctx.replan, payload, x_a, resampled(warm, t_a), t_a)
    if not ok:
        model = ctx.model(payload)
        cold, ok = _solve(ctx, ctx.rescue, payload, x_a, straight_guess(
            model, ctx.cfg, x_a, bang_time(model, ctx.cfg, x_a, ctx.dyn), ctx.dyn), t_a)
        new = cold if ok or new is None else new
    return new, ok
