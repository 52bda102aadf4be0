"""The near-minimum time-fuel controller of Kim & Shin (1985), Section II-B to II-D, as pure functions.

At every sample k the controller (Fig. 5):
1. computes D(q)^-1 and f = g + h from the plant's own dynamics code (``puma_plant.dynamics``);
2. per joint, alpha_j = (D^-1)_jj and beta_j = sum_{i != j} (D^-1)_ji u_i(k-1) - sum_i (D^-1)_ji f_i (eq. 12);
3. averages them with the final-state values (eq. 20, footnote 3): p = eta p(k) + (1 - eta) p(f), where
   p(f) is computed once at (q_f, q_f') with the holding torque g(q_f) as the input;
4. at the first sample (and every ``sync_every`` samples if asked) synchronises the final times: T_j from
   the exact arc plan, T = max T_j, and lambda_j of the other joints by bisection on T_j(lambda_j) = T;
5. applies the sampled switching law, or, once |e_p| < b_p and |e_v| < b_v, the PI stage (latched).

The end game (``end_game``, on by default; off, the law is the paper's as printed, handing off joint by joint):
- where a joint's exact plan reaches the target inside the coming sample, no bound torque held over the whole
  sample follows it (the sampled rule leaves up to alpha u_max dT / 2 of velocity there: the chatter near the
  target). The controller holds instead the torque that brings the joint's velocity error to zero at the end of
  the sample, as the plan does: acceleration -e_v / dT, solved with the full model D(q)^-1, f(q, q') at this
  sample and the other joints' torques of this sample (the averaged model and u(k-1) of eq. 12 cannot see
  torques that change within the end game), clipped to the bounds;
- the joints hand off to PI together, once every joint is in its box: the PI stage is designed and checked
  (``pi_loop``) with every joint in PI, and a joint in PI while another still bangs takes that joint's full
  torque through the coupling (without the end game the PI saturated after the hand-off in 8 of 30 random moves
  at 1 ms: ``benchmarks/bench_end_game.py``).

With encoders (``encoder``, the counts the law is told; all 0 by default, and then nothing below runs):
- the law (its averaged dynamics, switching, end game and hand-off test) uses the velocity that
  :func:`.sensing.estimate` makes of the counts instead of the measured one, a backward difference of counts
  that is 0 or at least a count per sample (0.1 rad/s at 1e-4 rad and 1 ms);
- a joint whose end game has begun is held at the target from the next sample on by a critically damped loop
  through the same full model, q'' = -2 omega_h e_v - omega_h^2 e_p (:func:`.sensing.hold_rate`), until the
  hand-off or until it leaves its box: a target between two counts has no plan that ends in a sample, and a
  velocity known to a count per sample cannot be stopped in one, so re-deciding every sample flipped the joint
  between the bounds;
- the PI stage keeps the measured velocity (a difference over one sample, whose lag the gains can take: longer
  windows made them hunt) and freezes its integrator while |e_p| <= one count, the best the encoder resolves;
  the gain rule (``pi_design``) picks gains whose D term turns one count of velocity noise into at most
  :data:`.sensing.RESOLVED_SPEED` of motion.

Everything is plain floats; :class:`NmtfState` is immutable and holds every bit of hidden state, so an FMU
can save, restore and serialise it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from puma_plant import dynamics
from puma_plant.params import Puma600

from . import pi_design, sensing, switching
from .choices import SAMPLE_PERIOD
from .pi import PIGains, pi_output, pi_update

Vec3 = tuple[float, float, float]
Sym3 = tuple[float, float, float, float, float, float]

NMTF, PI = 0, 1  # values of the mode signal


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Settings of one controller (SI units). ``gains`` must be set (see ``pi_design.design_pi``)."""

    q_target: Vec3
    u_min: Vec3
    u_max: Vec3
    b_p: Vec3
    b_v: Vec3
    gains: PIGains
    qd_target: Vec3 = (0.0, 0.0, 0.0)
    lam: float = 100.0
    eta: float = 0.5
    sample_period: float = SAMPLE_PERIOD
    sync: bool = True
    sync_every: int = 0  # 0: synchronise once, at the first sample (the paper's practice)
    lambda_min_ratio: float = 1e-3  # lambda_j is never driven below lam * this
    variant: str = "stated"  # or "paper": the printed law (see switching.py)
    end_game: bool = True  # stop each joint within the sample its plan ends in; all joints hand off together
    encoder: Vec3 = (0.0, 0.0, 0.0)  # rad: each joint's encoder count the law is told (0: exact angles and
    # velocities, the law as it always was); > 0: the law estimates that joint's velocity from the counts, holds it
    # once its end game begins and freezes its PI integrator within one count (see ``sensing``)


@dataclass(frozen=True, slots=True)
class JointParams:
    """alpha (rad/s^2 per N m) and beta (rad/s^2) of each joint."""

    alpha: Vec3
    beta: Vec3


@dataclass(frozen=True, slots=True)
class NmtfState:
    """All hidden state of the controller between samples."""

    k: int = 0  # samples taken
    u_prev: Vec3 = (0.0, 0.0, 0.0)  # u(k-1), N m
    mode: tuple[int, int, int] = (NMTF, NMTF, NMTF)
    integ: Vec3 = (0.0, 0.0, 0.0)  # PI integrators, N m
    lambdas: Vec3 = (math.nan, math.nan, math.nan)  # lambda_j, N m (nan before the first sample)
    t_sync: float = math.nan  # synchronised final time T, s
    sync_ok: tuple[bool, bool, bool] = (True, True, True)  # False where T_j(lambda_j) = T has no root
    no_authority: tuple[bool, bool, bool] = (False, False, False)  # drift beat the bound at the last sample
    angles: tuple[Vec3, ...] = ()  # with encoders: the angles read at the last samples, the newest first
    held: tuple[bool, bool, bool] = (False, False, False)  # with encoders: the end game holds the joint


def joint_params(model: dynamics.ArmModel, q: Vec3, qd: Vec3, u_prev: Vec3) -> JointParams:
    """alpha_j, beta_j of eq. (12) at (q, q') with the other joints' previous torques.

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).
    u_prev : tuple of 3 float
        u(k-1), N m.

    Returns
    -------
    JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2) of each joint.
    """
    return _params(*model_terms(model, q, qd), u_prev)


def model_terms(model: dynamics.ArmModel, q: Vec3, qd: Vec3) -> tuple[Sym3, Vec3]:
    """D(q)^-1 (upper triangle a11, a12, a13, a22, a23, a33) and f = h + g at (q, q').

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    minv : tuple of 6 float
        Upper triangle of D(q)^-1, 1/(kg m^2) (rad/s^2 per N m).
    f : tuple of 3 float
        h(q, q') + g(q), N m.
    """
    d, f = dynamics.mass_and_bias(model, q, qd)
    return dynamics.invert_symmetric(d), f


def _params(minv: Sym3, f: Vec3, u_prev: Vec3) -> JointParams:
    """eq. (12) from D^-1 and f (hot path: written out)."""
    a11, a12, a13, a22, a23, a33 = minv
    f1, f2, f3 = f
    u1, u2, u3 = u_prev
    return JointParams(
        (a11, a22, a33),
        (a12 * u2 + a13 * u3 - (a11 * f1 + a12 * f2 + a13 * f3),
         a12 * u1 + a23 * u3 - (a12 * f1 + a22 * f2 + a23 * f3),
         a13 * u1 + a23 * u2 - (a13 * f1 + a23 * f2 + a33 * f3)),
    )


def final_params(model: dynamics.ArmModel, cfg: ControllerConfig) -> JointParams:
    """p_j(f): the parameters at the target with the static holding torque g(q_f) as input.

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    cfg : ControllerConfig
        Its ``q_target`` (rad) and ``qd_target`` (rad/s) are used.

    Returns
    -------
    JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2) of each joint.
    """
    return joint_params(model, cfg.q_target, cfg.qd_target, dynamics.gravity(model, cfg.q_target))


def averaged(p_now: JointParams, p_final: JointParams, eta: float) -> JointParams:
    """p = eta p(k) + (1 - eta) p(f) (eq. 20 with footnote 3).

    Parameters
    ----------
    p_now : JointParams
        p(k), at this sample.
    p_final : JointParams
        p(f), :func:`final_params`.
    eta : float
        Averaging weight, dimensionless (in [0, 1]).

    Returns
    -------
    JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2) of each joint.
    """
    a, b, c = p_now.alpha, p_final.alpha, 1.0 - eta
    x, y = p_now.beta, p_final.beta
    return JointParams(
        (eta * a[0] + c * b[0], eta * a[1] + c * b[1], eta * a[2] + c * b[2]),
        (eta * x[0] + c * y[0], eta * x[1] + c * y[1], eta * x[2] + c * y[2]),
    )


def joint_problem(cfg: ControllerConfig, p: JointParams, j: int, lam: float) -> switching.JointProblem:
    """Joint j's constant-parameter problem (Problem 2) for the parameters p and weight lam.

    Parameters
    ----------
    cfg : ControllerConfig
        Its torque bounds (N m) and variant are used.
    p : JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2).
    j : int
        Joint, 0-based.
    lam : float
        lambda_j, N m.

    Returns
    -------
    switching.JointProblem
        alpha_j, beta_j, joint j's bounds, lam and the variant.
    """
    return switching.JointProblem(p.alpha[j], p.beta[j], cfg.u_min[j], cfg.u_max[j], lam, cfg.variant)


def _errors(cfg: ControllerConfig, q: Vec3, qd: Vec3, j: int) -> tuple[float, float]:
    """(z_p, z_v) = (q - q_f, q' - q_f') of joint j."""
    return q[j] - cfg.q_target[j], qd[j] - cfg.qd_target[j]


def final_time(cfg: ControllerConfig, p: JointParams, q: Vec3, qd: Vec3, j: int, lam: float) -> float:
    """T_j(lambda_j) from the exact arc plan (inf when the drift beats the bound).

    Parameters
    ----------
    cfg : ControllerConfig
        Target, bounds, box, gains, lambda, eta, sample period, synchronisation.
    p : JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2).
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).
    j : int
        Joint, 0-based.
    lam : float
        lambda_j, N m.

    Returns
    -------
    float
        s, from now.

    Raises
    ------
    ValueError
        A joint's problem is invalid: not u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    z_p, z_v = _errors(cfg, q, qd, j)
    try:
        return switching.plan(z_p, z_v, joint_problem(cfg, p, j, lam)).final_time
    except switching.NoAuthorityError:
        return math.inf


def synchronise(
    cfg: ControllerConfig, p: JointParams, q: Vec3, qd: Vec3
) -> tuple[Vec3, float, tuple[bool, bool, bool]]:
    """lambda_j giving every joint the slowest joint's final time T (Section II-C).

    T = max T_j(lam) over the joints with authority. T_j is non-increasing in lambda_j, so each other joint's
    lambda_j in [lam * lambda_min_ratio, lam] is found by bisection on log(lambda_j) (the largest one found with
    T_j(lambda_j) >= T). Where even that floor leaves T_j < T (a joint riding a strong drift, cases B/C, where
    T_j(lambda_j) is flat, or one already at its target) there is no root: lambda_j is set to the knee, the
    lambda_j at which Lambda = |beta_j| (the boundary of case A: |beta_j| / alpha_j for the stated variant,
    |beta_j| for the paper's), clipped to [lam * lambda_min_ratio, lam] (so it is the floor only where the knee
    is below it), and the joint is reported (sync_ok False). The slowest joint, every joint where T <= 0, and
    the joints with no authority (T_j infinite; sync_ok False) keep lam.

    Parameters
    ----------
    cfg : ControllerConfig
        Target, bounds, box, gains, lambda, eta, sample period, synchronisation.
    p : JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2).
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    lambdas : tuple of 3 float
        lambda_j, N m; where there is no root, the lambda_j at which Lambda = |beta_j| (the boundary of case A),
        clipped to [lam * lambda_min_ratio, lam]; lam for the slowest joint and those with no authority.
    t_sync : float
        T, s from now (nan where no joint has authority).
    sync_ok : tuple of 3 bool
        False where T_j(lambda_j) = T has no root or the joint has no authority.

    Raises
    ------
    ValueError
        A joint's problem is invalid: not u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    times = [final_time(cfg, p, q, qd, j, cfg.lam) for j in range(3)]
    finite = [t for t in times if math.isfinite(t)]
    t_sync = max(finite) if finite else math.nan
    lambdas, ok = [], []
    lo_lam = cfg.lam * cfg.lambda_min_ratio
    for j, t_j in enumerate(times):
        if not math.isfinite(t_j) or t_j >= t_sync or t_sync <= 0.0:
            lambdas.append(cfg.lam)
            ok.append(math.isfinite(t_j))
            continue
        if final_time(cfg, p, q, qd, j, lo_lam) < t_sync:
            knee = abs(p.beta[j]) / p.alpha[j] if cfg.variant == "stated" else abs(p.beta[j])
            lambdas.append(min(max(lo_lam, knee), cfg.lam))
            ok.append(False)
            continue
        lo, hi = math.log(lo_lam), math.log(cfg.lam)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if final_time(cfg, p, q, qd, j, math.exp(mid)) >= t_sync:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-10:
                break
        lambdas.append(math.exp(lo))
        ok.append(True)
    return tuple(lambdas), t_sync, tuple(ok)  # type: ignore[return-value]


def default_config(arm: Puma600, q_target: Vec3, sample_period: float = SAMPLE_PERIOD, coupling: str = "gauss-seidel",
                   **settings) -> ControllerConfig:
    """A configuration with the arm's torque bounds and, unless given, the hand-off box of the box rule
    (:func:`.pi_design.hand_off_box`) and the PI gains of the one gain rule (:func:`.pi_design.design_pi`, which
    may shrink b_p so the PI does not saturate in the box).

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (payload included).
    q_target : tuple of 3 float
        Target angles, rad.
    sample_period : float
        s.
    coupling : str
        How the master couples the FMUs (``"gauss-seidel"`` or ``"jacobi"``: the torque arrives one sample
        late), for the gain rule.
    **settings
        Any other ControllerConfig field (lam, eta, sync, variant, gains, b_p, b_v, u_min, u_max, ...).

    Returns
    -------
    ControllerConfig
        With the bounds, the box and the gains filled in where not given.

    Raises
    ------
    ValueError
        No gains given and the rule finds no design that passes its check (the message is its verdict), or
        (no gains given) an unknown ``coupling`` or a sample period at which the sampled joint model overflows.
    TypeError
        A keyword of ``settings`` is no ControllerConfig field.
    """
    fields = {
        "q_target": tuple(q_target),
        "u_min": tuple(-u for u in arm.u_max),
        "u_max": arm.u_max,
        "sample_period": sample_period,
        **settings,
    }
    u_bound = pi_design.torque_bound(fields["u_min"], fields["u_max"])
    rule_p, rule_v = pi_design.hand_off_box(arm, fields["q_target"], sample_period, u_bound)
    fields.setdefault("b_p", rule_p)
    fields.setdefault("b_v", rule_v)
    if "gains" not in fields:
        d = pi_design.design_pi(arm, fields["q_target"], sample_period, coupling, fields["b_p"], fields["b_v"],
                                u_bound=u_bound, counts=fields.get("encoder"))
        if not d.ok:
            raise ValueError(d.verdict())
        fields["gains"], fields["b_p"] = d.gains, d.b_p
    return ControllerConfig(**fields)


def initial_state(model: dynamics.ArmModel, q0: Vec3) -> NmtfState:
    """State before the first sample, output u = g(q0) (a host that reads u before the first sample gets the
    holding torque); the first sample itself takes u(-1) = g(q) at the q it measures.

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    q0 : tuple of 3 float
        Angles at initialisation, rad.

    Returns
    -------
    NmtfState
        u_prev = g(q0), N m; every other field at its start value.
    """
    return NmtfState(u_prev=dynamics.gravity(model, q0))


def sample_params(
    model: dynamics.ArmModel, cfg: ControllerConfig, p_final: JointParams, state: NmtfState, q: Vec3, qd: Vec3
) -> JointParams:
    """The averaged alpha_j, beta_j the law uses at this sample (steps 2-4 of Section II-D).

    u(k-1) at the first sample is the holding torque g(q): the arm is taken to have been held where it is
    measured now.

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    cfg : ControllerConfig
        Target, bounds, box, gains, lambda, eta, sample period, synchronisation.
    p_final : JointParams
        :func:`final_params` of ``model`` and ``cfg``.
    state : NmtfState
        The state after the previous sample (its ``k`` and ``u_prev``, N m, are used).
    q, qd : tuple of 3 float
        Angles (rad) and velocities (rad/s).

    Returns
    -------
    JointParams
        alpha (rad/s^2 per N m) and beta (rad/s^2) of each joint.
    """
    return _sample_params(model, cfg, p_final, state, q, model_terms(model, q, qd))


def _sample_params(model: dynamics.ArmModel, cfg: ControllerConfig, p_final: JointParams, state: NmtfState,
                   q: Vec3, terms: tuple[Sym3, Vec3]) -> JointParams:
    u_prev = dynamics.gravity(model, q) if state.k == 0 else state.u_prev
    return averaged(_params(*terms, u_prev), p_final, cfg.eta)


def _stopping_torques(terms: tuple[Sym3, Vec3], u: list[float], stop: list[int], accel: list[float],
                      cfg: ControllerConfig) -> None:
    """Set u[j] for the joints in ``stop`` so that their accelerations are ``accel`` (same order), the other
    joints keeping their torques u[i]: rows J of q'' = D^-1 (u - f), solved for u_J, clipped to the bounds."""
    a11, a12, a13, a22, a23, a33 = terms[0]
    m = ((a11, a12, a13), (a12, a22, a23), (a13, a23, a33))
    f1, f2, f3 = terms[1]
    rows = []
    for j, a in zip(stop, accel, strict=True):
        mj = m[j]
        rhs = a + mj[0] * f1 + mj[1] * f2 + mj[2] * f3
        for i in range(3):
            if i not in stop:
                rhs -= mj[i] * u[i]
        rows.append([mj[i] for i in stop] + [rhs])
    solved = ([rows[0][1] / rows[0][0]] if len(rows) == 1  # one joint: the common case
              else dynamics.solve_spd([r[:-1] for r in rows], [r[-1] for r in rows]))
    for x, j in zip(solved, stop, strict=True):
        u[j] = min(max(x, cfg.u_min[j]), cfg.u_max[j])


def pi_torque(cfg: ControllerConfig, j: int, e_p: float, e_v: float, integ: float) -> tuple[float, float]:
    """Joint j's PI stage (Section II-D): the saturated torque and the next integrator value for the errors
    e_p = q_f - q, e_v = q_f' - q'; NMTF+ hands over to the same stage.

    Parameters
    ----------
    cfg : ControllerConfig
        Its gains, torque bounds (N m) and sample period (s) are used.
    j : int
        Joint, 0-based.
    e_p : float
        q_f - q, rad.
    e_v : float
        q_f' - q', rad/s.
    integ : float
        The integrator, N m.

    Returns
    -------
    u : float
        Torque within [u_min, u_max], N m.
    integ : float
        The integrator's next value, N m (unchanged while |e_p| <= the joint's encoder count, where one is told).
    """
    raw = pi_output(j, cfg.gains, e_p, e_v, integ)
    return pi_update(j, cfg.gains, e_p, e_v, integ, raw, cfg.u_min[j], cfg.u_max[j], cfg.sample_period,
                     cfg.encoder[j])


def step(
    model: dynamics.ArmModel,
    cfg: ControllerConfig,
    p_final: JointParams,
    state: NmtfState,
    q: Vec3,
    qd: Vec3,
) -> tuple[Vec3, NmtfState]:
    """One sample of the controller: the torque to hold over the next sample and the next state.

    Parameters
    ----------
    model : dynamics.ArmModel
        The controller's (believed) arm.
    cfg : ControllerConfig
        Target, bounds, box, gains, lambda, eta, sample period, synchronisation.
    p_final : JointParams
        :func:`final_params` of ``model`` and ``cfg`` (computed once per configuration).
    state : NmtfState
        The state after the previous sample (:func:`initial_state` before the first).
    q, qd : tuple of 3 float
        The measured angles (rad) and velocities (rad/s) at this sample.

    Returns
    -------
    u : tuple of 3 float
        Torque to hold until the next sample, N m, within [u_min, u_max].
    state : NmtfState
        The next state (``state`` is not changed: it is immutable).

    Raises
    ------
    ValueError
        A joint's problem is invalid: not u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    enc = cfg.encoder
    counted = enc[0] > 0.0 or enc[1] > 0.0 or enc[2] > 0.0
    angles, held, measured = state.angles, state.held, qd
    if counted:
        dt = cfg.sample_period
        angles = sensing.remember(enc, dt, angles, q)
        qd = sensing.estimate(enc, dt, angles, qd)
        held = list(held)
    terms = model_terms(model, q, qd)
    p = _sample_params(model, cfg, p_final, state, q, terms)
    lambdas, t_sync, sync_ok = state.lambdas, state.t_sync, state.sync_ok
    resync = cfg.sync_every > 0 and state.k % cfg.sync_every == 0
    if state.k == 0 or resync:
        if cfg.sync:
            lambdas, t_sync, sync_ok = synchronise(cfg, p, q, qd)
        else:
            lambdas = (cfg.lam,) * 3
            t_sync = max(final_time(cfg, p, q, qd, j, cfg.lam) for j in range(3))
    mode, integ = list(state.mode), list(state.integ)
    qf, vf, b_p, b_v = cfg.q_target, cfg.qd_target, cfg.b_p, cfg.b_v
    errors = ((q[0] - qf[0], qd[0] - vf[0]), (q[1] - qf[1], qd[1] - vf[1]), (q[2] - qf[2], qd[2] - vf[2]))
    ready = [mode[j] == PI or (abs(z_p) < b_p[j] and abs(z_v) < b_v[j]) for j, (z_p, z_v) in enumerate(errors)]
    if cfg.end_game and not (ready[0] and ready[1] and ready[2]):
        ready = [False, False, False]  # together: none hands off before every joint is in its box (PI is latched)
    u, no_auth, stop, accel = [0.0, 0.0, 0.0], [False, False, False], [], []
    g_final = None
    for j in range(3):
        z_p, z_v = errors[j]
        if mode[j] == NMTF and ready[j]:
            mode[j] = PI
            if g_final is None:
                g_final = dynamics.gravity(model, cfg.q_target)
            integ[j] = g_final[j]  # bumpless: start from the holding torque, not the last bang
        if mode[j] == PI:
            e_v = -z_v if not counted else vf[j] - measured[j]
            u[j], integ[j] = pi_torque(cfg, j, -z_p, e_v, integ[j])
            continue
        if counted and held[j]:
            if cfg.end_game and abs(z_p) < b_p[j]:
                w = sensing.hold_rate(enc[j], cfg.sample_period)
                stop.append(j)
                accel.append(-2.0 * w * z_v - w * w * z_p)
                continue
            held[j] = False  # pushed out of its box: the law brings it back
        prob = joint_problem(cfg, p, j, lambdas[j])
        try:
            u[j], ends = switching.sampled_step(z_p, z_v, prob, cfg.sample_period)
        except switching.NoAuthorityError:
            u[j] = cfg.u_min[j] if p.beta[j] > 0.0 else cfg.u_max[j]  # fight the drift with all we have
            no_auth[j] = True
            continue
        if cfg.end_game and ends:
            stop.append(j)
            accel.append(-z_v / cfg.sample_period)
            if counted and enc[j] > 0.0:
                held[j] = True
    if stop:
        _stopping_torques(terms, u, stop, accel, cfg)
    u_out = (u[0], u[1], u[2])
    new = NmtfState(k=state.k + 1, u_prev=u_out, mode=(mode[0], mode[1], mode[2]),
                    integ=(integ[0], integ[1], integ[2]), lambdas=lambdas, t_sync=t_sync, sync_ok=sync_ok,
                    no_authority=(no_auth[0], no_auth[1], no_auth[2]),
                    angles=angles, held=(held[0], held[1], held[2]))
    return u_out, new
