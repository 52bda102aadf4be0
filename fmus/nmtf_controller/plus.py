"""NMTF+: the coupled time-fuel problem re-solved on a shrinking horizon, with one period of modelled latency.

The law (``law = 1`` of the controller FMU), as pure functions over an immutable :class:`PlusState`:

1. **First plan**, at initialisation (the target is a parameter, known before the motion): the coupled problem
   of ``plan.py`` from the measured state, from several starts (time-scaled straight lines in joint space of
   different durations), the cheapest converged plan kept. Its wall time is the user's dead time.
2. **Applying a plan**: at each sample t_s the torque is the plan's torque averaged over [t_s, t_s + dt]
   (the plan's intervals need not line up with the samples).
3. **Re-plans** every ``replan_period`` P: at t_k the controller predicts, with its model, the state at
   t_k + P under the torques it will apply until then, and solves from that state; the new plan applies from
   t_k + P. The latency is one period whatever the wall time, so a run is deterministic. A solve that does not
   converge within ``max_iter`` iterations is tried again at once from a straight line with the first plan's
   budget; where that fails too the re-plan is counted as missed and the law keeps what it applies (a plan
   still watched by the guard, or the paper's law). Re-planning stops once less than ``min_horizon`` would
   remain.
4. **Payload estimate**: the dynamics are affine in the payload mass m (at the believed offset):
   u = tau_0(q, q', q'') + m b(q, q', q''). Over every sample interval the torque held is known and the
   motion measured (q'' from the difference of velocities, q and q' at the midpoint), so m is the weighted
   least-squares fit of all intervals up to the hand-off, clipped to the arm's accepted range. Re-plans,
   predictions and the hand-off use the model with the estimate.
5. **Hand-off**: when the plan ends, every joint goes to the project's PI stage (``pi.py``), bumplessly from
   the holding torque at the target.
6. **Input delay**: a parallel (Jacobi) master such as libcosim holds each output one sample later than it
   was computed. With ``input_delay = 1`` the law outputs at t the plan's torque for [t + dt, t + 2 dt], and
   the estimator and the prediction pair every interval with the torque the plant really held over it.
7. **Never a stale plan**: at every sample the measured state is compared with the state the applied plan
   predicts for now (at the first sample: the state the first plan was made from). The departure's worth is its
   first-order effect on the plan's cost, sum_i |dJ/dx_i| |dx_i| with the costates the solver returns
   (:func:`deviation_cost`). Past ``stale_tolerance`` (1 %) of the plan's J the law acts on the measured state
   at once: it predicts, on its model, the state one period on under four feedback actions (:data:`ACTIONS`:
   keep the plan; the brake, which decelerates every joint with gravity compensated; the paper's law, pure state
   feedback from the measured state; the tracker, computed torque along a straight line from the measured state
   to the target, which starts the move the way a plan would), re-plans from each, and takes the action
   whose cost over the period plus the new plan's J is lowest; the new plan applies one period later, as every
   plan does. Where none converges the paper's law is in charge until a plan does; a brake or a tracker whose
   next re-plan fails hands over to it too, so the arm never waits away from its target. The re-plan a surprise
   asks for is not restarted by the next sample's surprise (one solve at a time).
8. **A model that does not predict the arm**: where the plan a surprise asked for is itself missed at its first
   sample, ``distrust_after`` (3) times in a row, the departures are not a passing event (a 20 ms dropout gives at
   most two) but the model's: an unmodelled drive (friction, motor inertia, lag, encoders) or a lasting fault. The
   law then stops planning and the paper's law, pure state feedback that needs no prediction, finishes the move
   (logged as a warning by the FMU). Without this, on ``puma560_like`` the guard fired every period to the end
   and the arm stuck short of its target.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from puma_plant import drive as drives
from puma_plant import dynamics
from puma_plant.params import IDEAL, Drive, Puma600

from . import nmtf
from . import plan as nlp
from .nmtf import NMTF, PI, ControllerConfig, NmtfState, pi_torque

Vec3 = tuple[float, float, float]
_NAN3 = (math.nan, math.nan, math.nan)
HANDOFF_TOLERANCE = 1e-6  # in sample periods: a plan ending this close after a sample ends at it
STARTS = (1.0, 1.5, 0.75)  # the first plan's starts: straight lines of these times a rough duration
EXCITATION_MIN = 1e-3  # sum of b' W b before the payload estimate is trusted (W = diag(1 / u_max^2))
RANGE_MARGIN = math.radians(0.2)  # plans keep this far from the end stops, which the sampled arm would hit
NEAR_STOP = math.radians(0.1)  # the estimator skips intervals that end this close to an end stop
LAM_CONVERGES_MAX = 1e6  # N m: the largest lambda at which every paper case's first plan converged (5e6: case III
# did not); there each case is within 1 % of its minimum time already, so a larger lambda buys nothing
TRACK_FACTOR = 1.25  # the tracked line's duration in rough durations (bang_time); case I's start values: 1.0-2.0


@dataclass(frozen=True, slots=True)
class PlusConfig:
    """NMTF+ settings (SI)."""

    replan_period: float = 0.02  # s, a multiple of the sample period
    max_iter: int = 15  # a re-plan's iteration budget
    first_max_iter: int = 300  # the first plan's, per start
    starts: int = 1  # the first plan compares the first `starts` of STARTS (the others only where these fail)
    estimate_payload: bool = True
    min_horizon: float = 0.02  # s: no re-plan that would leave less than this
    input_delay: int = 0  # samples from an output to the plant applying it: 0 Gauss-Seidel, 1 Jacobi (parallel)
    stale_tolerance: float = 0.01  # re-plan at once when the prediction's error is worth this share of the plan's J
    distrust_after: int = 3  # surprises in a row, each at the first sample of the plan the one before asked for, after
    # which the model is not trusted for the rest of the move: the paper's law finishes it
    model_drive: Drive = IDEAL  # the friction and armature the model knows (a drive's lag, encoders and
    # velocity output are not modelled; the plans use the drive's smoothed Coulomb sign, puma_plant.drive)


DEFAULTS = PlusConfig()


@dataclass(frozen=True, slots=True)
class Line:
    """A straight line in joint space from ``q0`` to the target over ``T`` s from ``t0``, with the smooth scaling
    3s^2 - 2s^3 (at rest at both ends): the reference the tracker follows while a surprise's re-plan is made."""

    q0: Vec3
    t0: float  # s
    T: float  # s


@dataclass(frozen=True, slots=True)
class PlusState:
    """All hidden state of NMTF+ between samples."""

    k: int = 0
    u_prev: Vec3 = (0.0, 0.0, 0.0)
    u_prev2: Vec3 = (0.0, 0.0, 0.0)  # the output before u_prev (what a one-sample-delay plant applies now)
    mode: tuple[int, int, int] = (NMTF, NMTF, NMTF)
    integ: Vec3 = (0.0, 0.0, 0.0)
    plan: nlp.Plan | None = None  # applied now
    pending: nlp.Plan | None = None  # computed at the last re-plan, applied from its t0
    draft: nlp.Plan | None = None  # the last iterate of a re-plan that missed its budget: the next warm start
    replans: int = 0  # re-plans made (converged)
    missed: int = 0  # re-plans that did not converge within the budget (previous plan kept)
    x_prev: tuple[float, ...] | None = None  # the state measured at the previous sample
    s_bb: float = 0.0  # estimator sums
    s_br: float = 0.0
    payload: float = 0.0  # kg, the mass the model now assumes
    origin: tuple[float, ...] | None = None  # the state the first plan was made from (as measured)
    bridge: NmtfState | None = None  # the paper's law in charge while no plan may be followed, with its state
    braking: bool = False  # the brake in charge while no plan may be followed
    line: Line | None = None  # the line tracked while no plan may be followed
    stale: int = 0  # plans dropped because the measured state left their prediction
    bridged: int = 0  # samples the paper's law was in charge
    next_replan: int = 0  # the sample of the next scheduled re-plan
    forced: bool = False  # the re-plan under way was asked for by the guard (another firing does not restart it)
    replan_wall_max: float = 0.0  # s: the longest re-plan's wall time (not part of the law: it never acts on it)
    replans_late: int = 0  # re-plans whose wall time exceeded replan_period
    streak: int = 0  # surprises in a row, each at the first sample of the plan the one before asked for
    last_surprise: int = -(2 ** 31)  # the sample of the last surprise
    distrusted: bool = False  # the model failed `distrust_after` plans in a row: the paper's law finishes the move

    # the paper law's outputs (lambda_j, T_sync, sync_ok) have no meaning here: their neutral values
    @property
    def lambdas(self) -> Vec3:
        """The paper law's lambda_j output: none under NMTF+.

        Returns
        -------
        tuple of 3 float
            nan, nan, nan (N m).
        """
        return _NAN3

    @property
    def t_sync(self) -> float:
        """The paper law's T_sync output: none under NMTF+.

        Returns
        -------
        float
            nan (s).
        """
        return math.nan

    @property
    def sync_ok(self) -> tuple[bool, bool, bool]:
        """The paper law's sync_ok output: none under NMTF+.

        Returns
        -------
        tuple of 3 bool
            True, True, True.
        """
        return (True, True, True)


@dataclass(frozen=True)
class PlusContext:
    """What NMTF+ derives once from its configuration: models, bounds and the solvers (not state)."""

    cfg: ControllerConfig
    pcfg: PlusConfig
    arm: Puma600  # the believed arm (its payload is the estimate's start)
    first: nlp.Solver
    replan: nlp.Solver
    rescue: nlp.Solver  # a re-plan's second try, from a straight line with the first plan's budget
    missing: str = ""  # why the solvers run the uncompiled problem ("" where they have the compiled one)
    basis: tuple[dynamics.ArmModel, dynamics.ArmModel] = field(init=False)  # the arm with 0 and `unit` kg
    unit: float = field(init=False)  # kg, the basis payload
    weights: Vec3 = field(init=False)  # the estimator's 1 / u_max^2 per joint
    every: int = field(init=False)  # samples per re-plan
    dyn: Any = field(init=False, compare=False, repr=False)  # the model's dynamics: puma_plant.dynamics, or with
    # the model's drive (puma_plant.drive.smoothed)
    _models: dict[float, tuple[dynamics.ArmModel, Vec3]] = field(init=False, default_factory=dict, compare=False,
                                                                 repr=False)
    _finals: dict[float, nmtf.JointParams] = field(init=False, default_factory=dict, compare=False, repr=False)
    timings: list[tuple[str, float]] | None = field(default=None, compare=False, repr=False)  # a benchmark sets a
    # list: ("regular" or "surprise", wall s) of every re-plan (all the solves it took)

    def __post_init__(self) -> None:
        off = self.arm.payload.offset
        unit = min(1.0, self.arm.payload_mass_max)
        object.__setattr__(self, "unit", unit)
        object.__setattr__(self, "weights", tuple(1.0 / (u * u) for u in self.cfg.u_max))
        object.__setattr__(self, "basis", (dynamics.ArmModel.from_params(self.arm.with_payload(0.0, off)),
                                           dynamics.ArmModel.from_params(self.arm.with_payload(unit, off))))
        object.__setattr__(self, "every", replan_samples(self.pcfg.replan_period, self.cfg.sample_period,
                                                         self.pcfg.input_delay))
        object.__setattr__(self, "dyn", drives.smoothed(self.pcfg.model_drive))

    def model(self, payload: float) -> dynamics.ArmModel:
        """The arm model carrying ``payload`` kg at the believed offset.

        Parameters
        ----------
        payload : float
            The payload the model carries, kg.

        Returns
        -------
        dynamics.ArmModel
            Remembered per payload.
        """
        return self._model_and_holding(payload)[0]

    def holding(self, payload: float) -> Vec3:
        """g(q_target) of that model: the torque that holds the arm at the target.

        Parameters
        ----------
        payload : float
            The payload the model carries, kg.

        Returns
        -------
        tuple of 3 float
            N m.
        """
        return self._model_and_holding(payload)[1]

    def final_params(self, payload: float) -> nmtf.JointParams:
        """The paper's p(final) on that model (for the paper's law when it bridges).

        Parameters
        ----------
        payload : float
            The payload the model carries, kg.

        Returns
        -------
        nmtf.JointParams
            alpha (rad/s^2 per N m) and beta (rad/s^2) at the target (:func:`.nmtf.final_params`).
        """
        known = self._finals.get(payload)
        if known is None:
            if len(self._finals) > 64:
                self._finals.clear()
            known = self._finals[payload] = nmtf.final_params(self.model(payload), self.cfg)
        return known

    def _model_and_holding(self, payload: float) -> tuple[dynamics.ArmModel, Vec3]:
        """Both, remembered (pure functions of the payload; the estimate changes rarely once converged)."""
        known = self._models.get(payload)
        if known is None:
            if len(self._models) > 64:
                self._models.clear()
            model = dynamics.ArmModel.from_params(self.arm.with_payload(payload, self.arm.payload.offset))
            known = self._models[payload] = (model, dynamics.gravity(model, self.cfg.q_target))
        return known


def replan_samples(replan_period: float, sample_period: float, input_delay: int = 0) -> int:
    """Samples per re-plan; ValueError unless replan_period is a whole multiple of sample_period longer than
    the input delay (0 or 1 samples).

    Parameters
    ----------
    replan_period : float
        s.
    sample_period : float
        s.
    input_delay : int
        Samples, 0 or 1.

    Returns
    -------
    int
        replan_period / sample_period.

    Raises
    ------
    ValueError
        input_delay is not 0 or 1, or replan_period is no whole multiple of sample_period longer than the delay.
    """
    if input_delay not in (0, 1):
        raise ValueError(f"input_delay must be 0 or 1 samples, got {input_delay!r}")
    ratio = replan_period / sample_period
    every = round(ratio)
    if every <= input_delay or abs(ratio - every) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"replan_period = {replan_period!r} s must be a whole multiple of sample_period = "
                         f"{sample_period!r} s" + (" and longer than it (one sample of input delay)"
                                                   if input_delay else ""))
    return every


def make_context(cfg: ControllerConfig, pcfg: PlusConfig, arm: Puma600) -> PlusContext:
    """Solvers from the compiled problem (compiled on this machine once if it is not shipped): the rigid arm's, or
    where the model knows a drive's friction or armature, that variant's; the uncompiled problem where there is
    none or this CasADi refuses it (``missing`` says why).

    Parameters
    ----------
    cfg : ControllerConfig
        The controller's settings (target, bounds, lambda, sample period, PI stage).
    pcfg : PlusConfig
        NMTF+'s settings.
    arm : Puma600
        The believed arm (its payload is the estimate's start).

    Returns
    -------
    PlusContext
        With the solvers of the first plan, the re-plans and the rescue.

    Raises
    ------
    plan.SolverUnavailable
        CasADi or its fatrop plugin is missing.
    ValueError
        ``pcfg.replan_period`` or ``pcfg.input_delay`` does not fit the sample period (:func:`replan_samples`).
    """
    drive = not pcfg.model_drive.rigid
    lib, why = nlp.locate_library(drive=drive)
    try:
        solvers = _solvers(pcfg, lib, drive)
    except nlp.LibraryRefused as exc:  # this CasADi cannot load it: the uncompiled problem, and why
        lib, why = None, str(exc)
        solvers = _solvers(pcfg, lib, drive)
    return PlusContext(cfg, pcfg, arm, *solvers, why)


def _solvers(pcfg: PlusConfig, lib, drive: bool) -> tuple[nlp.Solver, nlp.Solver, nlp.Solver]:
    return (_solver(pcfg.first_max_iter, lib, True, drive=drive), _solver(pcfg.max_iter, lib, False, drive=drive),
            _solver(pcfg.first_max_iter, lib, True, "rescue", drive))


_SOLVERS: dict[tuple[int, bool, str, str, bool], nlp.Solver] = {}  # per process: loading a library takes ~20 ms


def _solver(max_iter: int, lib, cold: bool, role: str = "", drive: bool = False) -> nlp.Solver:
    key = (max_iter, cold, str(lib), role, drive)
    if key not in _SOLVERS:
        _SOLVERS[key] = nlp.Solver(max_iter, lib, cold, drive)
    return _SOLVERS[key]


# ---- plans -------------------------------------------------------------------------------------------------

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


# ---- the sampled law -----------------------------------------------------------------------------------------

def _estimate(ctx: PlusContext, state: PlusState, x: tuple[float, ...]) -> tuple[float, float, float]:
    """The estimator sums and the payload after the interval from state.x_prev to x under the torque the
    plant held over it (the last output, or the one before it with an input delay)."""
    if (state.x_prev is None or not ctx.pcfg.estimate_payload or state.mode == (PI, PI, PI)
            or _near_stop(ctx.arm, x)):
        return state.s_bb, state.s_br, state.payload  # after the hand-off nothing uses the estimate
    xp, dt = state.x_prev, ctx.cfg.sample_period
    q = (0.5 * (xp[0] + x[0]), 0.5 * (xp[1] + x[1]), 0.5 * (xp[2] + x[2]))
    qd = (0.5 * (xp[3] + x[3]), 0.5 * (xp[4] + x[4]), 0.5 * (xp[5] + x[5]))
    qdd = ((x[3] - xp[3]) / dt, (x[4] - xp[4]) / dt, (x[5] - xp[5]) / dt)
    m0, m1 = ctx.basis
    t0 = ctx.dyn.inverse_dynamics(m0, q, qd, qdd)
    t1 = ctx.dyn.inverse_dynamics(m1, q, qd, qdd)
    s_bb, s_br = state.s_bb, state.s_br
    held = state.u_prev2 if ctx.pcfg.input_delay else state.u_prev
    for j in range(3):
        w = ctx.weights[j]
        b = (t1[j] - t0[j]) / ctx.unit
        s_bb += w * b * b
        s_br += w * b * (held[j] - t0[j])
    if s_bb < EXCITATION_MIN:
        return s_bb, s_br, state.payload
    return s_bb, s_br, min(max(s_br / s_bb, 0.0), ctx.arm.payload_mass_max)


def _near_stop(arm: Puma600, x: tuple[float, ...]) -> bool:
    """A joint at (or next to) its end stop: the motion there is not the torque's alone."""
    return any(x[j] - arm.q_min[j] < NEAR_STOP or arm.q_max[j] - x[j] < NEAR_STOP for j in range(3))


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


def predicted(ctx: PlusContext, payload: float, output: Output, x: tuple[float, ...], sent: Vec3
              ) -> tuple[tuple[float, ...], float]:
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
        x = ctx.dyn.rk4_step(model, x, held, dt)
        cost += dt * (lam + abs(held[0]) + abs(held[1]) + abs(held[2]))
        sent = u
    return x, cost


def _clipped(cfg: ControllerConfig, u: Vec3) -> Vec3:
    return (min(max(u[0], cfg.u_min[0]), cfg.u_max[0]), min(max(u[1], cfg.u_min[1]), cfg.u_max[1]),
            min(max(u[2], cfg.u_min[2]), cfg.u_max[2]))


def deviation_cost(ctx: PlusContext, state: PlusState, p: nlp.Plan, x: tuple[float, ...], t: float,
                   payload: float) -> float:
    """What the measured state's departure from the plan's prediction for now is worth, N m s: the first-order
    change of the plan's cost to go, sum_i |dJ/dx_i| |x_i - x_plan,i| (the solver's costates), 0 where the plan
    predicts nothing for t (before its start, after its end). At the first sample the plan's prediction is the
    state it was made from.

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
        ref, sens = p.state_at(ctx.model(payload), t, ctx.dyn.rk4_step), p.sensitivity_at(t)
    else:
        return 0.0
    return sum(abs(sens[i]) * abs(x[i] - ref[i]) for i in range(6))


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


ACTIONS = ("keep", "brake", "paper", "track")  # what the arm does while a surprise's re-plan is made


def _surprise(ctx: PlusContext, payload: float, p: nlp.Plan, x: tuple[float, ...], t: float, t_a: float,
              sent: Vec3, hopeless: bool, line: Line) -> tuple[str, nlp.Plan | None, bool]:
    """The action for the coming period and the plan from where it leaves the arm: every action's end state
    predicted on the model, a re-plan from each, the cheapest completion (cost over the period plus the plan's J)
    among those that converged; the paper's law where none did. ``hopeless``: the departure is worth more than
    the whole plan, so keeping it is not tried."""
    best: tuple[float, str, nlp.Plan | None] | None = None
    fallback = None
    for action in ACTIONS:
        if action == "keep" and hopeless:
            continue
        x_a, spent = predicted(ctx, payload, _law(ctx, payload, action, p, t, line=line), x, sent)
        new, ok = _replan(ctx, payload, x_a, t_a, p)
        if ok and (best is None or spent + new.J < best[0]):
            best = (spent + new.J, action, new)
        if action == "paper":
            fallback = new
    if best is None:
        return "paper", fallback, False
    return best[1], best[2], True


def step(ctx: PlusContext, state: PlusState, q: Vec3, qd: Vec3) -> tuple[Vec3, PlusState]:
    """One sample of NMTF+: the torque to hold over the next sample and the next state.

    Following a plan, the law compares the measured state with the plan's prediction for now
    (:func:`deviation_cost`); past ``stale_tolerance`` of the plan's cost it re-plans at once, keeping the plan,
    braking, tracking a straight line or handing over to the paper's law meanwhile, whichever completes cheapest
    on the model (item 7 of the module's docstring). A re-plan that misses its budget is tried again at once from a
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
        if surprised:  # act on the measured state (module docstring, item 7)
            line = line_from(ctx, payload, x, t + lead)
            action, new, ok = _surprise(ctx, payload, plan, x, t, t_a, state.u_prev, cost > plan.J, line)
            if action != "keep":
                plan, bridge, braking = None, NmtfState() if action == "paper" else None, action == "brake"
            line = line if action == "track" else None
            stale, forced, draft, pending = stale + 1, True, None, None
        else:
            action = ("paper" if bridge is not None else "brake" if braking else "track" if line is not None
                      else "keep")
            x_a, _ = predicted(ctx, payload, _law(ctx, payload, action, plan, t, bridge, line), x, state.u_prev)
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
    if bridge is not None:
        u, bridge = nmtf.step(ctx.model(payload), cfg, ctx.final_params(payload), bridge, q, qd)
        mode, bridged = list(bridge.mode), bridged + 1
    elif braking:
        u, bridged = brake(ctx, payload, q, qd), bridged + 1
    elif line is not None:
        u, bridged = track(ctx, payload, line, t + lead, q, qd), bridged + 1
    elif moving and plan is not None and t + lead < plan.t_end - HANDOFF_TOLERANCE * dt:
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
    new_state = PlusState(k=state.k + 1, u_prev=u, u_prev2=state.u_prev, mode=(mode[0], mode[1], mode[2]),
                          integ=(integ[0], integ[1], integ[2]), plan=plan, pending=pending, draft=draft,
                          replans=replans, missed=missed, x_prev=x, s_bb=s_bb, s_br=s_br, payload=payload,
                          bridge=bridge, braking=braking, line=line, stale=stale, bridged=bridged,
                          next_replan=next_replan, forced=forced, replan_wall_max=wall_max, replans_late=late,
                          streak=streak, last_surprise=last_surprise, distrusted=distrusted)
    return u, new_state
