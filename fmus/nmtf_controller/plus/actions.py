"""What NMTF+ does over a period while no plan may be followed, and where each action leaves the arm on the
model: the brake, the tracker on a straight line, the plan kept, the paper's law (:data:`ACTIONS`,
:func:`predicted`)."""

from __future__ import annotations

from collections.abc import Callable

from .. import nmtf
from .. import plan as nlp
from ..nmtf import ControllerConfig, NmtfState
from .planning import bang_time
from .state import Line, PlusContext, Vec3

TRACK_FACTOR = 1.25  # the tracked line's duration in rough durations (bang_time); case I's start values: 1.0-2.0
ACTIONS = ("keep", "brake", "paper", "track")  # what the arm does while a surprise's re-plan is made


def brake(ctx: PlusContext, payload: float, q: Vec3, qd: Vec3) -> Vec3:
    """The brake: the torque (within the bounds) that decelerates every joint as q'' = -q' / P (P the re-plan
    period) on the model, gravity and coupling compensated; at rest it is the holding torque g(q). State feedback
    that stops the arm where it is while a plan is being made.

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    payload : float
        The payload the model carries, kg.
    q, qd : tuple of 3 float
        The measured angles (rad) and velocities (rad/s).

    Returns
    -------
    tuple of 3 float
        N m, within the bounds.
    """
    P = ctx.pcfg.replan_period
    u = ctx.dyn.inverse_dynamics(ctx.model(payload), q, qd, (-qd[0] / P, -qd[1] / P, -qd[2] / P))
    return _clipped(ctx.cfg, u)


def line_from(ctx: PlusContext, payload: float, x: tuple[float, ...], t: float) -> Line:
    """The line a surprise at t would track from the measured state x: TRACK_FACTOR rough durations long.

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    payload : float
        The payload the model carries, kg.
    x : tuple of 6 float
        The measured state (q, q'), rad and rad/s.
    t : float
        The line's start, s.

    Returns
    -------
    Line
        From x's angles at t, TRACK_FACTOR times :func:`bang_time` long (s).
    """
    return Line(x[:3], t, TRACK_FACTOR * bang_time(ctx.model(payload), ctx.cfg, x, ctx.dyn))


def track(ctx: PlusContext, payload: float, line: Line, t: float, q: Vec3, qd: Vec3) -> Vec3:
    """The tracker: computed torque on the model (within the bounds) that follows ``line`` at time t, its errors
    closed critically damped at 1 / P rad/s (P the re-plan period). State feedback that starts the move the way a
    plan would while the plan is being made.

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    payload : float
        The payload the model carries, kg.
    line : Line
        The line tracked.
    t : float
        Time the torque is held from, s.
    q, qd : tuple of 3 float
        The measured angles (rad) and velocities (rad/s).

    Returns
    -------
    tuple of 3 float
        N m, within the bounds.
    """
    cfg, w = ctx.cfg, 1.0 / ctx.pcfg.replan_period
    s = (t - line.t0) / line.T
    if 0.0 <= s < 1.0:
        pos, vel, acc = 3 * s * s - 2 * s ** 3, (6 * s - 6 * s * s) / line.T, (6 - 12 * s) / (line.T * line.T)
    else:  # before or after the line: at rest at its start or at the target
        pos, vel, acc = float(s >= 1.0), 0.0, 0.0
    qdd = []
    for j in range(3):
        move = cfg.q_target[j] - line.q0[j]
        qdd.append(move * acc + w * w * (line.q0[j] + move * pos - q[j]) + 2.0 * w * (move * vel - qd[j]))
    return _clipped(cfg, ctx.dyn.inverse_dynamics(ctx.model(payload), q, qd, (qdd[0], qdd[1], qdd[2])))


Output = Callable[[int, tuple[float, ...]], Vec3]  # (sample i of the period, state) -> the law's output


def _law(ctx: PlusContext, payload: float, action: str, p: nlp.Plan | None, t: float,
         bridge: NmtfState | None = None, line: Line | None = None) -> Output:
    """The outputs of ``action`` (:data:`ACTIONS`) at sample i of the coming period from t: the plan's torque for
    the interval the plant will hold it over (one sample later with an input delay), the brake, the tracker on
    ``line`` (at the time the plant will hold its torque from), or the paper's law continuing from ``bridge`` (a
    fresh one where None)."""
    cfg, dt, d = ctx.cfg, ctx.cfg.sample_period, ctx.pcfg.input_delay
    if action == "keep":
        g_f = ctx.holding(payload)
        return lambda i, _x: _clipped(cfg, p.mean_torque(t + (i + d) * dt, t + (i + d + 1) * dt, g_f))
    if action == "brake":
        return lambda _i, x: brake(ctx, payload, x[:3], x[3:])
    if action == "track":
        return lambda i, x: track(ctx, payload, line, t + (i + d) * dt, x[:3], x[3:])
    model, p_final, state = ctx.model(payload), ctx.final_params(payload), [bridge or NmtfState()]

    def paper(_i: int, x: tuple[float, ...]) -> Vec3:
        u, state[0] = nmtf.step(model, cfg, p_final, state[0], x[:3], x[3:])
        return u

    return paper


def predicted(ctx: PlusContext, payload: float, output: Output, x: tuple[float, ...], sent: Vec3,
              applied: Vec3 = (0.0, 0.0, 0.0)) -> tuple[tuple[float, ...], float]:
    """The state one re-plan period on, on the model carrying ``payload``, with the law ``output`` in charge (with
    an input delay the plant holds each output one sample late, first ``sent``, the output before this sample's),
    and the cost int (lambda + sum |u|) dt incurred meanwhile.

    Parameters
    ----------
    ctx : PlusContext
        Configuration, models and solvers (:func:`make_context`).
    payload : float
        The payload the model carries, kg.
    output : callable
        (sample i of the period, state) -> the law's output, N m.
    x : tuple of 6 float
        The measured state (q, q'), rad and rad/s.
    sent : tuple of 3 float
        The output before this sample's, N m.
    applied : tuple of 3 float
        The torque the plant applies now (where the model knows a lag: each sample moves the arm under the lagged
        torque's mean), N m.

    Returns
    -------
    x : tuple of 6 float
        The predicted state, rad and rad/s.
    cost : float
        N m s.
    """
    dt, lam, model, delay = ctx.cfg.sample_period, ctx.cfg.lam, ctx.model(payload), ctx.pcfg.input_delay
    cost = 0.0
    for i in range(ctx.every):
        u = output(i, x)
        held = sent if delay else u
        if ctx.lag:
            applied, mean = ctx.applied(applied, held)
            x = ctx.dyn.rk4_step(model, x, mean, dt)
        else:
            x = ctx.dyn.rk4_step(model, x, held, dt)
        cost += dt * (lam + abs(held[0]) + abs(held[1]) + abs(held[2]))
        sent = u
    return x, cost


def _clipped(cfg: ControllerConfig, u: Vec3) -> Vec3:
    return (min(max(u[0], cfg.u_min[0]), cfg.u_max[0]), min(max(u[1], cfg.u_min[1]), cfg.u_max[1]),
            min(max(u[2], cfg.u_min[2]), cfg.u_max[2]))
