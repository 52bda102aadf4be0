"""NmtfController: Kim & Shin's NMTF controller (law 0, :mod:`.nmtf`) or NMTF+ (law 1, :mod:`.plus`) as an FMI 2.0
co-simulation slave, a thin wrapper over them.

The law runs at the sample instants t_s = k * sample_period (absolute simulation time): a doStep(t, h) takes
one ``nmtf.step`` for every sample instant in [t, t + h), on the inputs held over the step, and its outputs
are those of the last sample taken (u is held until the next sample). The controller's model of the arm is
``puma_plant.dynamics.ArmModel`` for ``load_puma600().with_payload(model.payload_mass, model.payload_offset)``.
The variable table and the rules (sampling, unset PI gains, refusals): the project's ``docs/fmus.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

from nmtf_fmi import (
    Causality,
    DefaultExperiment,
    Fmi2Status,
    TableSlave,
    Variability,
    Variable,
    fmi_index,
    fmi_name,
)
from puma_plant.dynamics import ArmModel, gravity
from puma_plant.params import Drive, load_puma600

import nmtf_controller
from nmtf_controller import library, nmtf, pi, pi_design, plan, plus
from nmtf_controller.choices import COUPLINGS, LAWS, MIN_SAMPLE_PERIOD, NMTF_PLUS, SAMPLE_PERIOD, VARIANTS
from nmtf_controller.manifest import built_with

PARAMS = load_puma600()
Q_INPUT, QD_INPUT = 10.0, 1000.0  # rad, rad/s: beyond these a measured input is no measurement of this arm
TORQUE_LIMIT = 1e5  # N m: the largest |u_min|, u_max accepted (the PUMA's are 165-400; the gain rule's searches
# scale with the bound, and 1e300 kept exitInitializationMode busy for good: issue 32 H2)
MAX_SAMPLES = 100_000  # samples one doStep may take (a few seconds of work at most): bounded work per call
SAMPLE_TOLERANCE = 1e-9  # in units of sample_period: how close to k * sample_period an instant counts as on it
_Q_MIN, _Q_MAX = PARAMS.q_min, PARAMS.q_max
_isfinite, _floor = math.isfinite, math.floor
_step = nmtf.step

_IN, _OUT, _PAR = Causality.input, Causality.output, Causality.parameter
_CALC = Causality.calculatedParameter
_CONT, _DISC, _FIXED = Variability.continuous, Variability.discrete, Variability.fixed
_MODEL = ("model.payload_mass", "model.payload_offset")
_MODEL_DRIVE = ("model.friction.viscous", "model.friction.coulomb", "model.armature")  # what the plans know
_FIRST_PLAN = ("q", "qd", "q_target", "qd_target", "lambda", "sample_period", "u_min", "u_max", *_MODEL, "law",
               "plan_starts", "input_delay", *_MODEL_DRIVE)
_GAIN_RULE = "all twelve 0 (their start values): the gain rule's, in {name}_used (docs/fmus.md)"
_BOX_RULE = "0 (the start value): the box rule's, in {name}_used (docs/fmus.md)"
# what the gain rule and the box rule depend on (InitialUnknowns of the *_used calculated parameters)
_RULE_INPUTS = ("q_target", "sample_period", "u_min", "u_max", "b_p", "b_v", "kp", "ki_p", "ki_v", "kd",
                "model.payload_mass", "model.payload_offset", "input_delay", "law", "model.encoder.resolution")


def _non_negative(_slave: object, _j: int, value: float) -> str | None:
    return None if value >= 0.0 else "must be >= 0 (0: sized by the box rule)"


def _positive(_slave: object, _j: int, value: float) -> str | None:
    return None if value > 0.0 else "must be > 0"


def _below_zero(_slave: object, j: int, value: float) -> str | None:
    return None if value < 0.0 else f"must be < 0 N.m (the law needs u_min[{fmi_index(j)}] < 0 < u_max[{fmi_index(j)}])"


def _above_zero(_slave: object, j: int, value: float) -> str | None:
    return None if value > 0.0 else f"must be > 0 N.m (the law needs u_min[{fmi_index(j)}] < 0 < u_max[{fmi_index(j)}])"


def _count(_slave: object, _j: int, value: float) -> str | None:
    return None if value >= 0.0 else "must be >= 0 rad (0: exact angles and velocities)"


def _non_negative_int(_slave: object, _j: int, value: int) -> str | None:
    return None if value >= 0 else "must be >= 0"


def _variant_code(_slave: object, _j: int, value: int) -> str | None:
    return None if 0 <= value < len(VARIANTS) else "must be 0 (stated) or 1 (paper)"


def _law_code(_slave: object, _j: int, value: int) -> str | None:
    return None if 0 <= value < len(LAWS) else "must be 0 (the paper's NMTF) or 1 (NMTF+)"


def _starts(_slave: object, _j: int, value: int) -> str | None:
    n = len(plus.STARTS)
    return None if 1 <= value <= n else f"must be in 1..{n}"


def _delay_code(_slave: object, _j: int, value: int) -> str | None:
    return None if value in (0, 1) else "must be 0 or 1 samples"


def _at_least_one(_slave: object, _j: int, value: int) -> str | None:
    return None if value >= 1 else "must be >= 1"


def _gain(name: str, unit: str, what: str) -> Variable:
    return Variable(name, _PAR, _FIXED, f"PI stage {what} gain of joint {{j}}, >= 0; {_GAIN_RULE.format(name=name)}",
                    unit=unit, size=3, attr=f"_{name}", start=[0.0, 0.0, 0.0], min=0.0)


def _used(name: str, unit: str, what: str, display_unit: str | None = None) -> Variable:
    """The value of ``name`` the controller runs with: as set, or the rule's (a calculated parameter)."""
    return Variable(f"{name}_used", _CALC, _FIXED, f"the {what} of joint {{j}} in use: {name} as set, or the "
                    "rule's where it was left at 0; set at exitInitializationMode", unit=unit,
                    display_unit=display_unit, size=3, attr=f"_{name}_used", initial_depends_on=_RULE_INPUTS)


def _model_drive(name: str, unit: str, what: str) -> Variable:
    return Variable(f"model.{name}", _PAR, _FIXED, f"NMTF+ (law = 1): the {what} of joint {{j}} its model knows, "
                    ">= 0 (0: none, the paper's ideal arm); law 0 does not use it", unit=unit, size=3,
                    attr="_model_" + name.replace(".", "_"), start=[0.0, 0.0, 0.0], min=0.0, check=_non_negative)


VARIABLES = (
    Variable("q", _IN, _CONT, "measured angle of joint {j}, read at each sample instant (held over the "
             "communication step)", unit="rad", display_unit="deg", size=3, attr="_q",
             start=list(PARAMS.start)),
    Variable("qd", _IN, _CONT, "measured angular velocity of joint {j}, read at each sample instant",
             unit="rad/s", display_unit="deg/s", size=3, attr="_qd", start=[0.0, 0.0, 0.0]),
    Variable("u", _OUT, _DISC, "torque command of joint {j} from the last sample, held until the next sample "
             "(before the first sample: the holding torque g(q) of the q measured at initialization)",
             unit="N.m", size=3, get=lambda s, j: s.torque(j), depends_on=(),
             initial_depends_on=("q", *_MODEL)),
    Variable("mode", _OUT, _DISC, "law of joint {j} at the last sample: 0 NMTF, 1 PI (latched once "
             "|q - q_target| < b_p and |qd - qd_target| < b_v, qd as estimated where model.encoder.resolution is "
             "set); 0 before the first sample", type="Integer",
             size=3, get=lambda s, j: s._state.mode[j], min=0, max=1, depends_on=(),
             initial_depends_on=()),
    Variable("lambda_j", _OUT, _DISC, "weight of time of joint {j} after synchronisation (lambda where it is "
             "the slowest joint or sync is false); NaN before the first sample", unit="N.m", size=3,
             get=lambda s, j: s._state.lambdas[j], depends_on=(), initial_depends_on=()),
    Variable("T_sync", _OUT, _DISC, "synchronised final time T from the last synchronisation (the slowest "
             "joint's T_j), measured from that sample; NaN before the first sample", unit="s",
             get=lambda s, _: s._state.t_sync, depends_on=(), initial_depends_on=()),
    Variable("sync_ok", _OUT, _DISC, "false where joint {j}'s final time could not be matched to T_sync "
             "(lambda_j then at its knee, where the switching's Lambda = |beta_j|, clipped to [floor, lambda]) "
             "or the joint has no authority; true before the first sample",
             type="Boolean", size=3, get=lambda s, j: s._state.sync_ok[j], depends_on=(),
             initial_depends_on=()),
    Variable("samples", _OUT, _DISC, "sample instants since the start time so far (under NMTF+ including any "
             "the host skipped: the law keeps the host's clock)", type="Integer",
             get=lambda s, _: s._state.k, min=0, depends_on=(), initial_depends_on=()),
    Variable("plan_T", _OUT, _DISC, "NMTF+ (law = 1): absolute time at which the plan applied now ends; NaN "
             "under law 0", unit="s", get=lambda s, _: s.plan_value("t_end"), depends_on=(),
             initial_depends_on=_FIRST_PLAN),
    Variable("plan_J", _OUT, _DISC, "NMTF+ (law = 1): the cost integral of (lambda + sum |u|) dt the plan "
             "applied now predicts from its start to its end; NaN under law 0", unit="N.m.s",
             get=lambda s, _: s.plan_value("J"), depends_on=(), initial_depends_on=_FIRST_PLAN),
    Variable("replans", _OUT, _DISC, "NMTF+ (law = 1): re-plans that converged within plan_max_iter so far "
             "(the first plan not counted); 0 under law 0", type="Integer",
             get=lambda s, _: s.plus_count("replans"), min=0, depends_on=(), initial_depends_on=()),
    Variable("replans_missed", _OUT, _DISC, "NMTF+ (law = 1): re-plans that did not converge within "
             "plan_max_iter (the previous plan was kept); 0 under law 0", type="Integer",
             get=lambda s, _: s.plus_count("missed"), min=0, depends_on=(), initial_depends_on=()),
    Variable("replans_surprised", _OUT, _DISC, "NMTF+ (law = 1): samples at which the measured state had left "
             "the applied plan's prediction by more than 1 % of the plan's cost (first-order, from the solver's "
             "costates): the law then re-planned at once from the measured state, keeping the plan, braking, tracking "
             "a straight line or handing over to the paper's law meanwhile, whichever completes cheapest; 0 under "
             "law 0",
             type="Integer",
             get=lambda s, _: s.plus_count("stale"), min=0, depends_on=(), initial_depends_on=()),
    Variable("bridged_samples", _OUT, _DISC, "NMTF+ (law = 1): samples at which a bridging feedback (the brake, "
             "the tracker or the paper's law) was in charge because no plan could be followed; 0 under law 0",
             type="Integer",
             get=lambda s, _: s.plus_count("bridged"), min=0, depends_on=(), initial_depends_on=()),
    Variable("replan_wall_max", _OUT, _DISC, "NMTF+ (law = 1): the longest wall time one re-plan took so far on "
             "this machine (the law models replan_period of latency whatever it takes); 0 under law 0",
             unit="s", get=lambda s, _: s.plus_wall(), min=0.0, depends_on=(), initial_depends_on=()),
    Variable("replans_late", _OUT, _DISC, "NMTF+ (law = 1): re-plans whose wall time exceeded replan_period, "
             "where the modelled latency is optimistic on this machine (logged once per run as a warning); 0 "
             "under law 0", type="Integer", get=lambda s, _: s.plus_count("replans_late"), min=0,
             depends_on=(), initial_depends_on=()),
    Variable("payload_estimate", _OUT, _DISC, "NMTF+ (law = 1): the payload mass its model assumes now, "
             "estimated from the measured motion until the hand-off (model.payload_mass until the motion "
             "tells); NaN under law 0", unit="kg", get=lambda s, _: s.plan_value("payload"), depends_on=(),
             initial_depends_on=("law", "model.payload_mass")),
    Variable("q_target", _PAR, _FIXED, "target angle of joint {j}, within its range", unit="rad",
             display_unit="deg", size=3, attr="_q_target", start=list(PARAMS.target),
             min=_Q_MIN, max=_Q_MAX),
    Variable("qd_target", _PAR, _FIXED, "target angular velocity of joint {j}", unit="rad/s",
             display_unit="deg/s", size=3, attr="_qd_target", start=[0.0, 0.0, 0.0]),
    Variable("lambda", _PAR, _FIXED, "weight of time in the cost integral of (lambda + |u|) dt, in [1e-6, 1e9]",
             unit="N.m", attr="_lam", start=100.0, min=1e-6, max=1e9, check=_positive),
    Variable("eta", _PAR, _FIXED, "averaging weight: p = eta p(k) + (1 - eta) p(final), in [0, 1]", unit="1",
             attr="_eta", start=0.5, min=0.0, max=1.0),
    Variable("sample_period", _PAR, _FIXED, "the law updates u only at t = k * sample_period, whatever the "
             f"communication step; >= {MIN_SAMPLE_PERIOD} s, at most {MAX_SAMPLES} samples per doStep", unit="s",
             attr="_sample_period", start=SAMPLE_PERIOD, min=MIN_SAMPLE_PERIOD, check=_positive),
    Variable("u_min", _PAR, _FIXED, f"lower torque bound of joint {{j}} used by the law, < 0 and >= {-TORQUE_LIMIT:g}",
             unit="N.m", size=3, attr="_u_min", start=[-v for v in PARAMS.u_max], min=-TORQUE_LIMIT,
             check=_below_zero),
    Variable("u_max", _PAR, _FIXED, f"upper torque bound of joint {{j}} used by the law, > 0 and <= {TORQUE_LIMIT:g}",
             unit="N.m", size=3, attr="_u_max", start=list(PARAMS.u_max), max=TORQUE_LIMIT, check=_above_zero),
    Variable("b_p", _PAR, _FIXED, "hand-off box of joint {j}: PI once |q - q_target| < b_p (and the velocity "
             f"test); {_BOX_RULE.format(name='b_p')}", unit="rad", display_unit="deg", size=3, attr="_b_p",
             start=[0.0] * 3, min=0.0, check=_non_negative),
    Variable("b_v", _PAR, _FIXED, "hand-off box of joint {j}: PI once |qd - qd_target| < b_v (and the angle "
             f"test); {_BOX_RULE.format(name='b_v')}", unit="rad/s", display_unit="deg/s", size=3, attr="_b_v",
             start=[0.0] * 3, min=0.0, check=_non_negative),
    _gain("kp", "N.m/rad", "proportional (position error)"),
    _gain("ki_p", "N.m/(rad.s)", "integral (position error)"),
    _gain("ki_v", "N.m/rad", "integral (velocity error)"),
    _gain("kd", "N.m.s/rad", "derivative (velocity error)"),
    _used("b_p", "rad", "hand-off box in angle", "deg"),
    _used("b_v", "rad/s", "hand-off box in speed", "deg/s"),
    _used("kp", "N.m/rad", "proportional gain"),
    _used("ki_p", "N.m/(rad.s)", "integral gain (position error)"),
    _used("ki_v", "N.m/rad", "integral gain (velocity error)"),
    _used("kd", "N.m.s/rad", "derivative gain"),
    Variable("model.payload_mass", _PAR, _FIXED, "payload the controller's arm model assumes on the forearm "
             "axis z3", unit="kg", attr="_payload_mass", start=0.0, min=0.0, max=PARAMS.payload_mass_max,
             on_set=lambda s: s.payload_changed()),
    Variable("model.payload_offset", _PAR, _FIXED, "position along z3 of the assumed payload", unit="m",
             attr="_payload_offset", start=PARAMS.payload.offset, min=PARAMS.payload_offset_range[0],
             max=PARAMS.payload_offset_range[1], on_set=lambda s: s.payload_changed()),
    _model_drive("friction.viscous", "N.m.s/rad", "viscous friction"),
    _model_drive("friction.coulomb", "N.m", "Coulomb friction"),
    _model_drive("armature", "kg.m2", "motor inertia reflected through the gears (added to D's diagonal)"),
    _model_drive("actuator.time_constant", "s", "first-order lag from the commanded to the applied torque (in the "
                 "predictions, the guard and the payload estimate; not in the plans)"),
    Variable("model.encoder.resolution", _PAR, _FIXED, "law 0: the encoder count joint {j}'s q comes in, >= 0; "
             "0 (the default): q and qd are exact. > 0: the law estimates the velocity from the counts, holds the "
             "joint once its end game begins, freezes its PI integrator within one count and the gain rule bounds "
             "kd (docs/fmus.md); NMTF+ (law = 1) does not use it", unit="rad",
             size=3, attr="_model_encoder_resolution", start=[0.0, 0.0, 0.0], min=0.0, check=_count),
    Variable("end_game", _PAR, _FIXED, "NMTF's end game: true: a joint whose plan ends within the coming "
             "sample is stopped at its end (the full arm model, the other joints' torques of this sample), and "
             "the joints hand off to PI together once all are in their boxes; false: the paper's sampled law to "
             "the end and a hand-off joint by joint", type="Boolean", attr="_end_game", start=True),
    Variable("sync", _PAR, _FIXED, "synchronise the joints' final times (Section II-C); false: every joint "
             "uses lambda", type="Boolean", attr="_sync", start=True),
    Variable("sync_every", _PAR, _FIXED, "0: synchronise once, at the first sample; n > 0: also every n "
             "samples", type="Integer", attr="_sync_every", start=0, min=0, check=_non_negative_int),
    Variable("variant", _PAR, _FIXED, "switching law: 0 stated (optimal for the stated cost, alpha lambda), "
             "1 paper (the law as printed, lambda)", type="Integer", attr="_variant", start=0, min=0, max=1,
             check=_variant_code),
    Variable("law", _PAR, _FIXED, "0: the paper's NMTF law (Kim & Shin); 1: NMTF+, the coupled time-fuel "
             "problem re-solved every replan_period (needs the Python package casadi in the host's Python)",
             type="Integer", attr="_law", start=0, min=0, max=1, check=_law_code),
    Variable("replan_period", _PAR, _FIXED, "NMTF+: a plan computed from the state measured at t applies from "
             "t + replan_period (one period of latency, whatever the wall time); a whole multiple of "
             f"sample_period, >= {MIN_SAMPLE_PERIOD} s", unit="s", attr="_replan_period",
             start=plus.DEFAULTS.replan_period, min=MIN_SAMPLE_PERIOD, check=_positive),
    Variable("plan_max_iter", _PAR, _FIXED, "NMTF+: a re-plan's iteration budget; one that does not converge "
             "within it keeps the previous plan (counted in replans_missed); >= 1", type="Integer",
             attr="_plan_max_iter", start=plus.DEFAULTS.max_iter, min=1, check=_at_least_one),
    Variable("plan_starts", _PAR, _FIXED, "NMTF+: starts of the first plan (straight lines of 1, 1.5 and 0.75 "
             "times a rough duration, in this order); the cheapest converged plan is kept", type="Integer",
             attr="_plan_starts", start=plus.DEFAULTS.starts, min=1, max=len(plus.STARTS),
             check=_starts),
    Variable("input_delay", _PAR, _FIXED, "samples between an output of u and the plant holding it (NMTF+ "
             "models it, and the PI gain rule designs for it when no gains are set): 0 for a master that steps "
             "the controller first (Gauss-Seidel), 1 for one that steps both FMUs in parallel (Jacobi, e.g. "
             "libcosim)", type="Integer", attr="_input_delay", start=0, min=0, max=1,
             check=_delay_code),
    Variable("estimate_payload", _PAR, _FIXED, "NMTF+: estimate the payload mass from the measured motion and "
             "re-plan on the estimate; false: keep model.payload_mass", type="Boolean",
             attr="_estimate_payload", start=True),
)


class NmtfController(TableSlave):
    """Kim & Shin's near-minimum time-fuel controller for PUMA joints 1-3: q, qd in, sampled torque out."""

    author = "puma-nmtf"
    description = ("Kim & Shin 1985 near-minimum time-fuel controller with PI hand-off for PUMA 600 joints 1-3, "
                   "sampled at sample_period; law = 1: NMTF+, the coupled time-fuel problem re-solved every "
                   "replan_period")
    version = nmtf_controller.__version__
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=SAMPLE_PERIOD)
    optional_requirements = (("casadi>=3.7", "law = 1 (NMTF+)"),)

    variables = VARIABLES
    shipped_modules = ("puma_plant", "nmtf_controller", "nmtf_fmi")
    state_attributes = ("_q", "_qd", "_q_target", "_qd_target", "_lam", "_eta", "_sample_period", "_u_min",
                        "_u_max", "_b_p", "_b_v", "_kp", "_ki_p", "_ki_v", "_kd", "_b_p_used", "_b_v_used",
                        "_kp_used", "_ki_p_used", "_ki_v_used", "_kd_used", "_payload_mass",
                        "_payload_offset", "_end_game", "_sync", "_sync_every", "_variant", "_law", "_replan_period",
                        "_plan_max_iter", "_plan_starts", "_input_delay", "_estimate_payload",
                        "_model_friction_viscous", "_model_friction_coulomb", "_model_armature",
                        "_model_actuator_time_constant", "_model_encoder_resolution", "_cfg", "_pcfg", "_state",
                        "_origin")
    derived_attributes = ("_model", "_p_final", "_plus")
    state_classes = (nmtf.ControllerConfig, nmtf.NmtfState, pi.PIGains, plus.PlusConfig, plus.PlusState, plus.Line,
                     plan.Plan, Drive)

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        nan3 = [math.nan] * 3  # every row has a start value: register_table fills these in
        self._q, self._qd, self._q_target, self._qd_target = list(nan3), list(nan3), list(nan3), list(nan3)
        self._lam = self._eta = self._sample_period = math.nan
        self._u_min, self._u_max, self._b_p, self._b_v = list(nan3), list(nan3), list(nan3), list(nan3)
        self._kp, self._ki_p, self._ki_v, self._kd = list(nan3), list(nan3), list(nan3), list(nan3)
        self._b_p_used, self._b_v_used = [0.0] * 3, [0.0] * 3  # what runs: set at exitInitializationMode
        self._kp_used, self._ki_p_used, self._ki_v_used, self._kd_used = [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3
        self._payload_mass = self._payload_offset = math.nan
        self._end_game = self._sync = True
        self._sync_every = 0
        self._variant = 0
        self._law = 0
        self._replan_period = math.nan
        self._plan_max_iter = self._plan_starts = self._input_delay = 0
        self._estimate_payload = True
        self._model_friction_viscous, self._model_friction_coulomb, self._model_armature = (
            list(nan3), list(nan3), list(nan3))
        self._model_actuator_time_constant = list(nan3)
        self._model_encoder_resolution = list(nan3)
        self._pcfg: plus.PlusConfig | None = None  # NMTF+ settings, built at initialization under law 1
        self._plus: plus.PlusContext | None = None  # NMTF+ models and solvers (derived from _cfg, _pcfg)
        self._cfg: nmtf.ControllerConfig | None = None  # built at initialization
        self._state: nmtf.NmtfState | plus.PlusState = nmtf.NmtfState()  # every bit of the law's hidden state
        self._origin = 0.0  # s: the first sample instant of the host's run, the law's t = 0 (its sample k is at
        # origin + k sample_period): NMTF+'s plans are timed from it, plan_T is host time
        self._model: ArmModel | None = None
        self._p_final: nmtf.JointParams | None = None
        self.register_table()

    # ---- FMI callbacks -------------------------------------------------------------------------------------

    def initialize(self) -> None:
        """Build the configuration (deriving unset PI gains), p(final) and the state before the first sample.

        Called by exitInitializationMode, which logs what this raises; where the gain rule finds no gains the
        refusal is kept pending instead (every doStep refuses).

        Raises
        ------
        ValueError
            A measured q not finite (under NMTF+ also qd), a qd_target not 0 under NMTF+, a replan_period that
            is no whole multiple of sample_period, or no first NMTF+ plan.
        plan.SolverUnavailable
            NMTF+ without CasADi or its fatrop plugin.
        """
        self._model = self._plus = self._pcfg = None
        model = self.arm()
        q = (self._q[0], self._q[1], self._q[2])
        bad = [f"{fmi_name('q', j)} = {v!r} rad" for j, v in enumerate(q) if not _isfinite(v)]
        if LAWS[self._law] == NMTF_PLUS:
            bad += [f"{fmi_name('qd', j)} = {v!r} rad/s" for j, v in enumerate(self._qd) if not _isfinite(v)]
            moving = [f"{fmi_name('qd_target', j)} = {v!r} rad/s" for j, v in enumerate(self._qd_target) if v != 0.0]
            if moving:
                raise ValueError(f"NMTF+ (law = 1) plans to rest at q_target, but {', '.join(moving)}: set it to 0 "
                                 "or use law = 0")
        if bad:
            raise ValueError(f"measured input {', '.join(bad)} is not finite at exitInitializationMode "
                             "(the output before the first sample is the holding torque g(q); NMTF+ plans from "
                             "the measured q, qd)")
        self._state = nmtf.initial_state(model, q)
        r = self._time / self._sample_period  # the first sample instant at or after setupExperiment's start time:
        k0 = round(r) if abs(r - round(r)) <= SAMPLE_TOLERANCE else _floor(r) + 1  # the law's t = 0
        self._origin = k0 * self._sample_period
        self._size_box()
        gains = self._gains()
        if gains is None:
            return  # refused: every doStep says why
        self._cfg = nmtf.ControllerConfig(
            q_target=_vec(self._q_target), u_min=_vec(self._u_min), u_max=_vec(self._u_max),
            b_p=_vec(self._b_p_used), b_v=_vec(self._b_v_used), gains=gains, qd_target=_vec(self._qd_target),
            lam=self._lam, eta=self._eta,
            sample_period=self._sample_period, sync=bool(self._sync), sync_every=int(self._sync_every),
            variant=VARIANTS[self._variant], end_game=bool(self._end_game), encoder=self.encoder())
        self._p_final = nmtf.final_params(model, self._cfg)
        if LAWS[self._law] == NMTF_PLUS:
            self._pcfg = plus.PlusConfig(replan_period=self._replan_period, max_iter=int(self._plan_max_iter),
                                         starts=int(self._plan_starts),
                                         estimate_payload=bool(self._estimate_payload),
                                         input_delay=int(self._input_delay), model_drive=self.model_drive())
            self._state = plus.first_plan(self.plus_context(), q, _vec(self._qd))

    def step(self, current_time: float, step_size: float) -> bool:
        """One ``nmtf.step`` per sample instant in [t, t + h), on the held inputs; the last sample's outputs.

        Parameters
        ----------
        current_time : float
            The communication point t, s (doStep has checked it is finite and not in the past).
        step_size : float
            The communication step h, s (finite, > 0).

        Returns
        -------
        bool
            Step accepted; False (logged, state unchanged) for a measured input that is no measurement of this arm,
            more than MAX_SAMPLES samples in the step, or a non-finite torque.
        """
        q1, q2, q3 = self._q
        w1, w2, w3 = self._qd
        if not (-Q_INPUT < q1 < Q_INPUT and -Q_INPUT < q2 < Q_INPUT and -Q_INPUT < q3 < Q_INPUT
                and -QD_INPUT < w1 < QD_INPUT and -QD_INPUT < w2 < QD_INPUT and -QD_INPUT < w3 < QD_INPUT):
            return self._refuse_measurement(current_time)  # also NaN, which fails every comparison
        ts = self._sample_period
        r = current_time / ts
        k = round(r)
        first = k if abs(r - k) <= SAMPLE_TOLERANCE else _floor(r) + 1
        r = (current_time + step_size) / ts
        k = round(r)
        n = (k if abs(r - k) <= SAMPLE_TOLERANCE else _floor(r) + 1) - first
        if n <= 0:
            return True  # no sample instant in this step: u stays held
        if n > MAX_SAMPLES:
            return self.refuse(f"doStep at t = {current_time!r} s over {step_size!r} s would take {n} samples of "
                               f"sample_period = {ts!r} s, more than {MAX_SAMPLES} in one call: use shorter "
                               "communication steps; step refused, state unchanged",
                               Fmi2Status.discard)
        q, qd = (q1, q2, q3), (w1, w2, w3)
        state = self._state
        events = None
        if self._plus is not None:
            ctx = self._plus
            behind = first - round(self._origin / ts) - state.k  # samples the host never asked for
            if behind > 0:  # the host skipped samples (a first doStep after its start time, or a gap): the law's
                state = replace(state, k=state.k + behind, x_prev=None)  # clock follows the host's, the estimator
                # skips the gap, and the guard compares the arm with what the plan predicts for now
            for i in range(n):
                u, new = plus.step(ctx, state, q, qd)
                if (new.mode != state.mode or new.missed != state.missed or new.stale != state.stale
                        or new.replans_late != state.replans_late):
                    events = [*(events or ()), (state, new, (first + i) * ts)]
                state = new
        else:
            model, cfg, p_final = self._model, self._cfg, self._p_final
            for i in range(n):
                u, new = _step(model, cfg, p_final, state, q, qd)
                if (new.mode != state.mode or new.sync_ok is not state.sync_ok
                        or new.no_authority != state.no_authority):
                    events = [*(events or ()), (state, new, (first + i) * ts)]
                state = new
        if not (_isfinite(u[0]) and _isfinite(u[1]) and _isfinite(u[2])):
            return self.refuse(f"the law gave a non-finite torque u = {list(u)!r} N.m at t = {(first + n - 1) * ts!r} "
                               f"s from q = {list(q)!r} rad, qd = {list(qd)!r} rad/s; step refused, state unchanged")
        self._state = state
        if events:
            for old, new, t in events:
                self._note(old, new, t)
        return True

    def state_restored(self) -> None:
        """Rebuild the arm model, p(final) and the NMTF+ context from the restored parameters and configuration."""
        self._model = self._plus = None
        self._p_final = None if self._cfg is None else nmtf.final_params(self.arm(), self._cfg)
        if self._pcfg is not None and self._cfg is not None:
            self.plus_context()

    # ---- values for the outputs and setters ------------------------------------------------------------------

    def arm(self) -> ArmModel:
        """The controller's arm model for the assumed payload (built once, rebuilt after a payload change).

        Returns
        -------
        ArmModel
            ``model.payload_mass`` (kg) at ``model.payload_offset`` (m).
        """
        if self._model is None:
            self._model = ArmModel.from_params(PARAMS.with_payload(self._payload_mass, self._payload_offset))
        return self._model

    def model_drive(self) -> Drive:
        """The friction, armature and actuator lag NMTF+'s model knows (``model.friction.*``, ``model.armature``,
        ``model.actuator.time_constant``).

        Returns
        -------
        Drive
            Viscous (N m s/rad), Coulomb (N m), armature (kg m^2) and lag (s) per joint.
        """
        return Drive(viscous=_vec(self._model_friction_viscous), coulomb=_vec(self._model_friction_coulomb),
                     armature=_vec(self._model_armature), time_constant=_vec(self._model_actuator_time_constant))

    def encoder(self) -> tuple[float, float, float]:
        """The encoder counts the paper's law is told (``model.encoder.resolution``); 0 under NMTF+, which does not
        use them.

        Returns
        -------
        tuple of 3 float
            rad.
        """
        return (0.0, 0.0, 0.0) if LAWS[self._law] == NMTF_PLUS else _vec(self._model_encoder_resolution)

    def plus_context(self) -> plus.PlusContext:
        """NMTF+'s models and solvers for the configuration (the compiled problem is found here, or compiled where
        the FMU ships none and there is a C compiler; the log says which, and which CasADi made it).

        Returns
        -------
        plus.PlusContext
            Built on first use under law 1 (at initialization, or after a restored state), then remembered.

        Raises
        ------
        plan.SolverUnavailable
            CasADi or its fatrop plugin is missing.
        ValueError
            replan_period is no whole multiple of sample_period (longer than input_delay).
        """
        if self._plus is None:
            here = plan.casadi_module().__version__  # SolverUnavailable first: nothing to say about libraries
            lib, why = library.locate_library(compile_missing=False, drive=not self._pcfg.model_drive.rigid)
            compiling = lib is None and library.c_compiler() is not None
            if compiling:
                self.log(f"NMTF+: {why}; compiling its problem for this machine now, inside "
                         f"exitInitializationMode, once (20-45 s; into {library.cache_dir()}, where later runs find "
                         "it)", Fmi2Status.warning)
            started = time.perf_counter()
            arm = PARAMS.with_payload(self._payload_mass, self._payload_offset)
            self._plus = plus.make_context(self._cfg, self._pcfg, arm)
            lib = self._plus.first.library
            if lib is None:
                self.log_once("uncompiled", f"NMTF+: {self._plus.missing}: it runs the uncompiled problem (the "
                              "same plans, several times slower; re-plans may then take longer than replan_period "
                              "in wall time)", Fmi2Status.warning)
            else:
                built = built_with(lib)
                where = ("shipped in the FMU" if lib.parent == library.COMPILED_DIR
                         else f"compiled in {time.perf_counter() - started:.1f} s into {lib.parent}" if compiling
                         else f"from this machine's cache {lib.parent}")
                self.log_once("compiled", f"NMTF+ solves the compiled problem {lib.name} ({where}), generated by "
                              + (f"CasADi {built}, as this host's" if built == here else
                                 f"CasADi {built or '(version not recorded)'}, loaded by this host's CasADi {here} "
                                 "(the library calls nothing of CasADi's, and CasADi 3.6.6 to 3.8.2 load each "
                                 "other's alike)"), Fmi2Status.ok)
        return self._plus

    def plan_value(self, name: str) -> float:
        """plan_T, plan_J (of the plan applied now) or payload_estimate; NaN under law 0.

        Parameters
        ----------
        name : str
            ``"t_end"`` (plan_T), ``"J"`` (plan_J) or ``"payload"`` (payload_estimate).

        Returns
        -------
        float
            plan_T in s (host time), plan_J in N m s, payload_estimate in kg; NaN without a plan.
        """
        state = self._state
        if not isinstance(state, plus.PlusState):
            return math.nan
        if name == "payload":
            return state.payload
        if state.plan is None:
            return math.nan
        return self._origin + state.plan.t_end if name == "t_end" else getattr(state.plan, name)

    def plus_count(self, name: str) -> int:
        """An NMTF+ counter (replans, missed, stale, bridged, replans_late); 0 under law 0.

        Parameters
        ----------
        name : str
            The PlusState field.

        Returns
        -------
        int
            Its value, 0 under law 0.
        """
        return getattr(self._state, name) if isinstance(self._state, plus.PlusState) else 0

    def plus_wall(self) -> float:
        """replan_wall_max; 0 under law 0.

        Returns
        -------
        float
            s of wall time.
        """
        return self._state.replan_wall_max if isinstance(self._state, plus.PlusState) else 0.0

    def torque(self, j: int) -> float:
        """u[j]: the last sample's torque; before initialization the holding torque of the current input q.

        Parameters
        ----------
        j : int
            Joint, 0-based.

        Returns
        -------
        float
            N m.
        """
        if self._initialized:
            return self._state.u_prev[j]
        return gravity(self.arm(), _vec(self._q))[j]

    def payload_changed(self) -> None:
        """Forget the arm model: the next use rebuilds it with the new payload."""
        self._model = None

    # ---- helpers ---------------------------------------------------------------------------------------------

    def _size_box(self) -> None:
        """b_p_used, b_v_used: b_p[j], b_v[j] as set, or (left at 0) the box rule's (logged)."""
        self._b_p_used, self._b_v_used = list(self._b_p), list(self._b_v)
        if all(v > 0.0 for v in (*self._b_p, *self._b_v)):
            return
        arm = PARAMS.with_payload(self._payload_mass, self._payload_offset)
        rule = pi_design.hand_off_box(arm, _vec(self._q_target), self._sample_period,
                                      pi_design.torque_bound(self._u_min, self._u_max))
        for name, values, sized in (("b_p", self._b_p_used, rule[0]), ("b_v", self._b_v_used, rule[1])):
            for j in range(3):
                if values[j] == 0.0:
                    values[j] = sized[j]
                    self.log(f"{fmi_name(name + '_used', j)} = {sized[j]!r} (the box rule at sample_period = "
                             f"{self._sample_period!r} s)", Fmi2Status.ok)

    def _gains(self) -> pi.PIGains | None:
        """The gains as set, or (all twelve 0: their start values) the gain rule's, into kp_used .. kd_used (and
        the box it fits into b_p_used); None (and refused) if the rule finds no design. Setting every gain to its
        start value is setting none (FMI 2.0: a start value is the default); the parameters keep what was set."""
        if any(v != 0.0 for v in (*self._kp, *self._ki_p, *self._ki_v, *self._kd)):
            gains = pi.PIGains(_vec(self._kp), _vec(self._ki_p), _vec(self._ki_v), _vec(self._kd))
        else:
            arm = PARAMS.with_payload(self._payload_mass, self._payload_offset)
            coupling = COUPLINGS[self._input_delay]
            try:
                told = self.encoder()
                d = pi_design.design_pi(arm, _vec(self._q_target), self._sample_period, coupling,
                                        _vec(self._b_p_used), _vec(self._b_v_used),
                                        told if any(c > 0.0 for c in told) else None,
                                        pi_design.torque_bound(self._u_min, self._u_max))
                problem = None if d.ok else d.verdict()
            except BaseException as exc:  # anything unexpected (an interrupt too) is reported the same way
                problem = f"{exc} ({type(exc).__name__})"
            if problem is not None:
                self.reject("PI gains", f"no PI gain was set and the gain rule found none: {problem}; every doStep "
                            "is refused. Set kp, ki_p, ki_v and kd explicitly, or use a shorter sample_period or "
                            "another q_target, after fmi2Reset")
                return None
            gains = d.gains
            for j in range(3):
                if d.b_p[j] < self._b_p_used[j]:
                    self.log(f"the gain rule shrank {fmi_name('b_p_used', j)} from {self._b_p_used[j]!r} to "
                             f"{d.b_p[j]!r} rad so the PI does not saturate in the hand-off box", Fmi2Status.ok)
            self._b_p_used = list(d.b_p)
        self._kp_used, self._ki_p_used, self._ki_v_used, self._kd_used = (
            list(gains.kp), list(gains.ki_p), list(gains.ki_v), list(gains.kd))
        return gains

    def _refuse_measurement(self, t: float) -> bool:
        bad = [f"{fmi_name('q', j)} = {v!r} rad" for j, v in enumerate(self._q) if not -Q_INPUT < v < Q_INPUT]
        bad += [f"{fmi_name('qd', j)} = {v!r} rad/s" for j, v in enumerate(self._qd) if not -QD_INPUT < v < QD_INPUT]
        return self.refuse(f"measured input {', '.join(bad)} is not a measurement of this arm (finite, |q| < "
                           f"{Q_INPUT:g} rad, |qd| < {QD_INPUT:g} rad/s): doStep from t = {t!r} s refused, state "
                           "unchanged")

    def _note(self, old, new, t: float) -> None:
        """Log hand-offs, synchronisation failures, loss of authority and missed re-plans (once per run each)."""
        if isinstance(new, plus.PlusState):
            if new.mode != old.mode:
                self.log(f"the plan ended at t = {t!r} s: every joint handed over to the PI stage (mode = 1)",
                         Fmi2Status.ok)
            if new.missed != old.missed:
                self.log_once("replan-missed", f"NMTF+: the re-plan at t = {t!r} s did not converge within "
                              f"plan_max_iter = {self._plan_max_iter} iterations, nor from a straight line within "
                              f"{plus.DEFAULTS.first_max_iter}; the law keeps what it applies (a plan still "
                              "watched against the measured state, or the paper's law) and re-plans one period on "
                              "(counted in replans_missed; logged once per run)")
            if new.stale != old.stale:
                how = ("the paper's law bridges" if new.bridge is not None else "the brake holds the arm"
                       if new.braking else "the arm tracks a straight line to the target" if new.line is not None
                       else "the plan is kept")
                self.log(f"NMTF+: at t = {t!r} s the measured state had left the plan's prediction by more than "
                         f"{100 * plus.DEFAULTS.stale_tolerance:g} % of its cost: re-planned from it at once ({how} "
                         f"until the new plan applies at t = {t + self._replan_period!r} s)", Fmi2Status.ok)
            if new.distrusted and not old.distrusted:
                self.log(f"NMTF+: at t = {t!r} s the measured state had left {plus.DEFAULTS.distrust_after} plans in a "
                         "row at their first sample: the controller's model does not predict this arm (an unmodelled "
                         "drive or a lasting fault), so the paper's law, pure state feedback, finishes the move",
                         Fmi2Status.warning)
            if new.replans_late and not old.replans_late:
                self.log_once("replan-late", f"NMTF+: a re-plan took {new.replan_wall_max!r} s of wall time at t = "
                              f"{t!r} s, more than replan_period = {self._replan_period!r} s: the modelled latency "
                              "is optimistic on this machine (counted in replans_late; logged once per run)")
            return
        for j in range(3):
            if new.mode[j] != old.mode[j]:
                self.log(f"joint {fmi_index(j)} handed over to the PI stage at the sample t = {t!r} s "
                         f"({fmi_name('mode', j)} = 1)", Fmi2Status.ok)
            if not new.sync_ok[j] and new.sync_ok is not old.sync_ok:
                self.log_once(f"sync:{j}", f"joint {fmi_index(j)}: its final time cannot be matched to T_sync = "
                              f"{new.t_sync!r} s at t = {t!r} s; {fmi_name('lambda_j', j)} = {new.lambdas[j]!r} N.m "
                              f"({fmi_name('sync_ok', j)} = false; logged once per joint, as information: the "
                              "joint rides its drift, which the law expects)", Fmi2Status.ok)
            if new.no_authority[j] and not old.no_authority[j]:
                self.log_once(f"authority:{j}", f"joint {fmi_index(j)}: the drift beats the torque bound opposing "
                              f"it at t = {t!r} s; {fmi_name('u', j)} is held at the bound (logged once per joint)")


def _vec(v: list[float]) -> tuple[float, float, float]:
    return v[0], v[1], v[2]
