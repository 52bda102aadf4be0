"""NMTF+'s settings (:class:`PlusConfig`), its hidden state between samples (:class:`PlusState`) and what it
derives once from its configuration (:class:`PlusContext`: the models, the bounds and the solvers,
:func:`make_context`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from puma_plant import drive as drives
from puma_plant import dynamics
from puma_plant.params import IDEAL, Drive, Puma600

from .. import library, nmtf
from .. import plan as nlp
from ..nmtf import NMTF, ControllerConfig, NmtfState

Vec3 = tuple[float, float, float]
_NAN3 = (math.nan, math.nan, math.nan)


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
    model_drive: Drive = IDEAL  # the friction, armature and actuator lag the model knows (encoders and the
    # velocity output are not modelled; the plans use the drive's smoothed Coulomb sign, puma_plant.drive; the lag
    # is in the predictions, the guard and the estimate, not in the plans: item 9 of the package's docstring)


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
    applied: Vec3 = (0.0, 0.0, 0.0)  # N m: the torque the plant applies now, as the model's lag has it (with a lag)
    applied_mean: Vec3 = (0.0, 0.0, 0.0)  # N m: its mean over the last sample (with a lag)
    shadow: tuple[float, ...] | None = None  # with a lag: the plan's prediction for now, followed with the lag
    shadow_t0: float = math.nan  # s: the start of the plan `shadow` follows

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
    lag: bool = field(init=False)  # the model knows an actuator lag (model_drive.time_constant)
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
        object.__setattr__(self, "lag", any(v > 0.0 for v in self.pcfg.model_drive.time_constant))

    def applied(self, u_a: Vec3, held: Vec3) -> tuple[Vec3, Vec3]:
        """The applied torque one sample on and its mean over the sample, from the applied ``u_a`` under the command
        ``held`` (the model's lag: ``puma_plant.drive.lagged``, the plant's own; without one, ``held`` twice).

        Parameters
        ----------
        u_a : tuple of 3 float
            The applied torque now, N m.
        held : tuple of 3 float
            The command the plant holds over the sample, N m.

        Returns
        -------
        end, mean : tuple of 3 float
            N m.
        """
        if not self.lag:
            return held, held
        return drives.lagged(u_a, held, self.pcfg.model_drive.time_constant, self.cfg.sample_period)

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
    lib, why = library.locate_library(drive=drive)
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
