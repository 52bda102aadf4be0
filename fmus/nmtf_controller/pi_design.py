"""The one PI gain rule of the hand-off (Section II-D): decentralised gains and the hand-off box they fit.

The paper hands off to a decentralised P + I + D stage near the target but gives no gains and no stability
argument. This module designs the gains (and the hand-off box they need) and checks them. It needs numpy
only, because the controller FMU runs it when a host sets no gains; ``orchestrator.design`` runs the same
rule and checks its result independently with python-control before a run.

**Design** (decentralised, the paper's structure: kp, ki_p, ki_v, kd per joint). Joint j alone, the others
locked: D_jj e'' + G_jj e = u, sampled with a zero-order hold at the sample period (closed form) and augmented
with the controller's own forward-Euler integrator of e_p. Its three poles are placed at z = exp(-omega_j dT)
(a triple pole: a critically damped joint of bandwidth omega_j, rad/s) by Ackermann's formula. ki_v = 0: in the
sampled PI the integral of e_v is e_p up to a constant, so ki_v duplicates kp and is not used.

**Bandwidth rule.** omega_j = r_j omega with r_j in {0.5, 0.7, 1} and omega on a geometric grid from
min(100 rad/s, 0.3 / dT) (at least three samples per closed-loop time constant: the poles are placed on the
exactly sampled model, so the margins of the check, not a rule of thumb, decide how fast is safe) down to 1/50
of that. The
candidates are tried fastest slowest closed-loop mode first (decay rates within 2 % count as equal, then the
larger product of the omega_j first); the first whose box fits and whose check passes is the design. When
none passes, no decentralised design exists: the least unstable candidate is returned with ``ok`` False and
the reasons (``verdict()``).

**Hand-off box** (:func:`hand_off_box`). Sized from what the sampled law leaves near the target at this dT. Its end
game (``nmtf``) stops a joint within the sample its plan ends in, to within a position error of a_max dT^2 / 8 (a
velocity-exact stop from a plan shorter than a sample; a_max = (D^-1)_jj (u_max,j + |g_j|), the joint's largest
acceleration at the target). The box is b_p = max(B_P_MIN, 0.5 a_max dT^2) (four times that error) and b_v =
max(B_V_MIN, 0.05 a_max dT); the floors (0.005 rad, 0.15 rad/s) keep it reachable against the coupling between
joints that are still braking (``benchmarks/bench_end_game.py``'s 20 case I starts: with floors of 5e-4 rad and 0.01
rad/s, 10 settled within the paper's +-35 %, with these 17). Then it is fitted to the gains: in the box (|e_p| <=
b_p, |e_v| <= b_v) the PI's first torque is kp e_p + kd e_v + g_j(q_f) (the integrator starts at the holding
torque), at most (|kp| + |ki_v|) b_p + |kd| b_v + |g_j(q_f)|, and the linear transient of the sampled coupled loop
from any point of the box (every joint in PI at once, as they hand off together) peaks at a torque the check
computes exactly. b_p is shrunk per joint, where needed, until both are within 90 % of u_max,j, but never below the
end game's reach (a_max dT^2 / 4) nor 3 b_v dT (so the sampled trajectory cannot jump across the box); when that
does not fit, the bandwidth is lowered. ``orchestrator.design.corners`` runs the sampled nonlinear loop from every
corner of the box before every run, and the tests do for every shipped scenario.

**Encoders** (``counts``: the encoder resolution per joint the controller is told; none by default, and then
nothing here changes). A drive without a tachometer differences its counts, so the PI's velocity error carries a
count per sample of noise (r / dT: 0.1 rad/s at 1e-4 rad and 1 ms), which the D term holds for a sample: it changes
the joint's velocity by kd r / D_jj. A candidate passes only where that is at most :data:`QUIET_SPEED` (the rest
speed, 0.01 rad/s) for every joint with a count, kd_j <= 0.01 D_jj / r_j, so that a count of noise moves the joint
no faster than rest: about omega <= 33 rad/s at 1e-4 rad (0.01 / (3 r), kd being about 3 omega D_jj). At the
unbounded rule's omega (up to 100 rad/s) a count kicked a joint by 60-80 N m and at 0.03 rad/s, and the joints
hunted over several counts; half the bound (0.005 rad/s) left joints with Coulomb friction stuck outside the rest
band for seconds (the integrator, ki about omega^3 D_jj, builds the breakaway torque too slowly). The loop is
checked as without encoders: its margins (gain 2, phase 30 deg) cover the difference's half sample of lag, 0.5 deg
at these bandwidths.

The loop it is designed against and the check a design must pass are in :mod:`.pi_loop`.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from puma_plant import dynamics
from puma_plant.params import Puma600

from . import pi, sensing
from .choices import COUPLINGS
from .pi import PIGains
from .pi_loop import (
    GAIN_MARGIN,
    PHASE_MARGIN_DEG,
    TRANSIENT_BOX,
    Check,
    Linearisation,
    batch_matrices,
    batch_rho,
    check_gains,
    end_game_reach,
    linearise,
    loop_matrix,
    max_acceleration,
    payload_models,
    peak_responses,
    sampled_plant,
)

Vec3 = tuple[float, float, float]

OMEGA_MAX = 100.0  # rad/s: no joint bandwidth above this
SAMPLING_RULE = 0.3  # omega dT at most this
OMEGA_GRID = 48  # common bandwidths on a geometric grid from the cap down to OMEGA_MIN_RATIO times it
OMEGA_MIN_RATIO = 0.02  # the smallest candidate is this times the cap
RATIOS = tuple(itertools.product((0.5, 0.7, 1.0), repeat=3))  # per-joint bandwidth ratios omega_j / omega
RATE_BIN = 0.02  # decay rates within 2 % count as equal (then the larger product of the omega_j wins)
TORQUE_USE = 0.9  # the designed box asks for at most this fraction of u_max
BOX_SAMPLES = 3.0  # b_p >= BOX_SAMPLES * b_v * dT
B_P_MIN = 0.005  # rad: the box's smallest b_p before the fit
B_V_MIN = 0.15  # rad/s: its smallest b_v
BOX_P = 0.5  # b_p = max(B_P_MIN, BOX_P a_max dT^2) before the fit
BOX_V = 0.05  # b_v = max(B_V_MIN, BOX_V a_max dT)
REACH_P = 0.25  # b_p is never fitted below REACH_P a_max dT^2 (twice the end game's position error)
QUIET_SPEED = sensing.RESOLVED_SPEED  # rad/s: with encoders, the most one count of velocity noise may change a joint's
# velocity through kd (kd r / D_jj): no faster than rest
SCREEN_CHUNK = 16  # candidates screened per batch
PERIOD_HALVINGS = 8  # a refusal looks for a working sample period down to dT / 2^8


# ---- the gains -----------------------------------------------------------------------------------------------

def joint_zoh(inertia: float, stiffness: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH sampling of inertia e'' + stiffness e = u (state (e, e')), closed form (equal to ``control.c2d``,
    which the tests check; scipy's expm is needlessly slow on 3 x 3 matrices, and this runs in the design loop).

    Parameters
    ----------
    inertia : float
        D_jj, kg m^2.
    stiffness : float
        G_jj, N m/rad.
    dt : float
        Sample period, s.

    Returns
    -------
    phi : numpy.ndarray
        (2, 2) state transition over dt.
    gamma : numpy.ndarray
        (2, 1) input matrix, rad and rad/s per N m.

    Raises
    ------
    OverflowError
        stiffness < 0 and sqrt(-stiffness / inertia) dt too large for cosh (a period far too long).
    """
    a, b = stiffness / inertia, 1.0 / inertia
    if abs(a) * dt * dt < 1e-10:
        return np.array([[1.0, dt], [0.0, 1.0]]), np.array([[b * dt * dt / 2.0], [b * dt]])
    w = math.sqrt(abs(a))
    if a > 0.0:
        c, s = math.cos(w * dt), math.sin(w * dt)
        phi = np.array([[c, s / w], [-w * s, c]])
    else:
        c, s = math.cosh(w * dt), math.sinh(w * dt)
        phi = np.array([[c, s / w], [w * s, c]])
    return phi, np.array([[b * (1.0 - c) / a], [b * s / w]])


def joint_gains(inertia: float, stiffness: float, dt: float, omega: float) -> tuple[float, float, float]:
    """(kp, ki_p, kd) placing joint j's three sampled poles at exp(-omega dt).

    Joint model inertia e'' + stiffness e = u, ZOH at dt; the discrete PI u_k = -kp x_k - kd v_k - ki_p s_k with
    s_{k+1} = s_k + dt x_k (x = -e_p: the controller's integrator is I_k = g - ki_p s_k). Ackermann's formula
    (the tests hold it to ``control.acker``).

    Parameters
    ----------
    inertia : float
        D_jj, kg m^2.
    stiffness : float
        G_jj, N m/rad.
    dt : float
        Sample period, s.
    omega : float
        Closed-loop bandwidth, rad/s.

    Returns
    -------
    tuple of 3 float
        kp (N m/rad), ki_p (N m/(rad s)), kd (N m s/rad).

    Raises
    ------
    OverflowError
        stiffness < 0 and sqrt(-stiffness / inertia) dt too large for cosh (a period far too long).
    """
    kp, ki, kd = _joint_gains_batch(inertia, stiffness, dt, np.array([omega]))[0]
    return float(kp), float(ki), float(kd)


def _joint_gains_batch(inertia: float, stiffness: float, dt: float, omegas: np.ndarray) -> np.ndarray:
    """:func:`joint_gains` for many bandwidths at once, rows (kp, ki_p, kd): Ackermann's formula written out,
    K = e3' C^-1 phi(Phi) with phi(z) = (z - p)^3, p = exp(-omega dt)."""
    ad, bd = joint_zoh(inertia, stiffness, dt)
    phi = np.block([[ad, np.zeros((2, 1))], [np.array([[dt, 0.0]]), np.ones((1, 1))]])
    gamma = np.vstack([bd, [[0.0]]])
    ctrb = np.hstack([gamma, phi @ gamma, phi @ phi @ gamma])
    r0 = np.linalg.solve(ctrb.T, np.array([0.0, 0.0, 1.0]))  # e3' C^-1
    r1, r2, r3 = r0 @ phi, r0 @ phi @ phi, r0 @ phi @ phi @ phi
    p = np.exp(-np.asarray(omegas, dtype=float) * dt)[:, None]
    K = r3 - 3.0 * p * r2 + 3.0 * p**2 * r1 - p**3 * r0  # (N, 3): kp, kd, ki_p
    return np.stack([K[:, 0], K[:, 2], K[:, 1]], axis=1)


def design_gains(lin: Linearisation, dt: float, omega: Sequence[float]) -> PIGains:
    """Decentralised gains for per-joint bandwidths omega (rad/s) on the joints' locked-others models.

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (its D_jj and G_jj are used).
    dt : float
        Sample period, s.
    omega : sequence of 3 float
        Bandwidth per joint, rad/s.

    Returns
    -------
    PIGains
        ki_v = 0.

    Raises
    ------
    OverflowError
        G_jj < 0 and sqrt(-G_jj / D_jj) dt too large for cosh (a period far too long).
    """
    kp, ki, kd = zip(*(joint_gains(lin.inertia[j, j], lin.gravity_gradient[j, j], dt, omega[j]) for j in range(3)),
                     strict=True)
    return PIGains(kp=kp, ki_p=ki, ki_v=(0.0, 0.0, 0.0), kd=kd)  # type: ignore[arg-type]


_ROT = np.exp(1j * math.radians(PHASE_MARGIN_DEG))
_SCREEN = [(j, k) for j in range(3) for k in (GAIN_MARGIN, 1 / GAIN_MARGIN, math.sqrt(GAIN_MARGIN),
                                              1 / math.sqrt(GAIN_MARGIN), _ROT)]


def _screen(ab, kp: np.ndarray, ki_p: np.ndarray, ki_v: np.ndarray, kd: np.ndarray, dt: float,
            coupling: str) -> np.ndarray:
    """Cheap screen of N candidates (their stability at every payload is known): is the believed loop stable at
    the margin corners of every loop, gain x 2, x 1/2, x sqrt 2, x 1/sqrt 2 and a 30 deg phase lag, one loop at
    a time? The full check (exact margins) decides; this only spares it hopeless candidates."""
    n, m = kp.shape[0], len(_SCREEN)
    scale = np.ones((n * m, 3), dtype=complex)
    for row, (j, k) in enumerate(_SCREEN):
        scale[row::m, j] = k
    M = batch_matrices(*ab, *(np.repeat(a, m, axis=0) for a in (kp, ki_p, ki_v, kd)), dt, coupling, scale)
    return np.all((batch_rho(M) < 1.0).reshape(n, m), axis=1)


# ---- the box -----------------------------------------------------------------------------------------------

def hand_off_box(arm: Puma600, q_target: Sequence[float], sample_period: float,
                 u_bound: Sequence[float] | None = None) -> tuple[Vec3, Vec3]:
    """(b_p, b_v) of the box rule before it is fitted to the gains: rad and rad/s per joint (module docstring).

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (its payload is the believed payload).
    q_target : sequence of 3 float
        Target angles, rad.
    sample_period : float
        s.
    u_bound : sequence of 3 float, optional
        Torque magnitude per joint, N m (default ``arm.u_max``).

    Returns
    -------
    b_p : tuple of 3 float
        rad.
    b_v : tuple of 3 float
        rad/s.
    """
    lin = linearise(dynamics.ArmModel.from_params(arm), tuple(float(v) for v in q_target))
    return _rule_box(lin, arm.u_max if u_bound is None else u_bound, float(sample_period))


def requested_box(arm: Puma600, q_target: Vec3, sample_period: float, b_p: Sequence[float] | None,
                  b_v: Sequence[float] | None) -> tuple[Vec3, Vec3]:
    """The box a design starts from: b_p, b_v as given, the box rule's where None (computed only then).

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (its payload is the believed payload).
    q_target : tuple of 3 float
        Target angles, rad.
    sample_period : float
        s.
    b_p, b_v : sequence of 3 float or None
        The requested box, rad and rad/s.

    Returns
    -------
    b_p : tuple of 3 float
        rad.
    b_v : tuple of 3 float
        rad/s.
    """
    rule = hand_off_box(arm, q_target, sample_period) if b_p is None or b_v is None else (None, None)
    return (tuple(float(v) for v in b_p) if b_p is not None else rule[0],  # type: ignore[return-value]
            tuple(float(v) for v in b_v) if b_v is not None else rule[1])


def _rule_box(lin: Linearisation, u_bound: Sequence[float], dt: float) -> tuple[Vec3, Vec3]:
    a = max_acceleration(lin, u_bound)
    return _floats(np.maximum(B_P_MIN, BOX_P * a * dt * dt)), _floats(np.maximum(B_V_MIN, BOX_V * a * dt))


# ---- design + check --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Design:
    """A designed (or, with ok False, the best refused) gain set, its box and the check."""

    q_target: Vec3
    sample_period: float
    coupling: str
    believed_payload: float
    omega: Vec3  # rad/s per joint
    omega_cap: float  # rad/s: min(OMEGA_MAX, SAMPLING_RULE / dT)
    gains: PIGains
    b_p: Vec3
    b_v: Vec3
    b_p_requested: Vec3
    b_v_requested: Vec3
    check: Check
    notes: tuple[str, ...] = field(default=())
    refusal_hint: str = ""  # refused: the sample period that works instead (:func:`largest_working_period`)
    verification: Any = None  # an independent check of this design (``.ok``, ``.problems``, ``.as_dict()``):
    # orchestrator.design attaches python-control's; None where none was run (inside the FMU)
    counts: Vec3 = (0.0, 0.0, 0.0)  # rad: the encoder counts it was designed for (0: exact sensing)
    quiet: bool = True  # its D term keeps one count of velocity noise below rest speed (always, without counts)

    @property
    def ok(self) -> bool:
        """The check passed, and the independent verification too where one was attached.

        Returns
        -------
        bool
            True where the gains and the box may be used.
        """
        return self.check.ok and self.quiet and (self.verification is None or self.verification.ok)

    @property
    def problems(self) -> tuple[str, ...]:
        """Why the design is refused: the check's problems, then the verification's.

        Returns
        -------
        tuple of str
            Empty where it passes.
        """
        noisy = () if self.quiet else (
            f"no candidate's D term keeps one count of velocity noise (encoder counts {list(self.counts)} rad) below "
            f"{QUIET_SPEED:g} rad/s: kd r / D_jj is too large even at the slowest bandwidth",)
        return self.check.problems + noisy + (() if self.verification is None else tuple(self.verification.problems))

    def verdict(self) -> str:
        """The design in one sentence: STABLE with its margins, or NO STABLE DECENTRALISED PI DESIGN and why.

        Returns
        -------
        str
            For a log, a report or a refusal's message.
        """
        if self.ok:
            c = self.check.believed
            return (f"STABLE: the sampled coupled loop ({self.coupling}, dT = {self.sample_period:g} s) has spectral "
                    f"radius {c.spectral_radius:.4f}, min damping {c.min_damping:.2f}, every loop's gain margin "
                    f">= {GAIN_MARGIN:g} both ways and phase margin >= {PHASE_MARGIN_DEG:g} deg; stable with no "
                    f"payload and with the full load; no saturation in the hand-off box")
        return ("NO STABLE DECENTRALISED PI DESIGN at q_target = "
                f"{[round(math.degrees(v), 3) for v in self.q_target]} deg, dT = {self.sample_period:g} s, "
                f"{self.coupling}: " + "; ".join(self.problems)
                + f" (best candidate tried: omega = {', '.join(f'{w:.3g}' for w in self.omega)} rad/s)"
                + (f"; {self.refusal_hint}" if self.refusal_hint else ""))

    def fmu_parameters(self) -> dict[str, float]:
        """The controller FMU's parameters for these gains and this box (``kp[1]`` ... ``b_v[3]``).

        Returns
        -------
        dict of str to float
            Gains in N m/rad, N m/(rad s), N m/rad and N m s/rad; b_p in rad, b_v in rad/s.
        """
        out = {}
        for name, values in self.parameter_lists().items():
            out.update({f"{name}[{j + 1}]": float(v) for j, v in enumerate(values)})
        return out

    def parameter_lists(self) -> dict[str, list[float]]:
        """The gains and the box per name, three values each (joints 1-3).

        Returns
        -------
        dict of str to list of 3 float
            kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad), b_p (rad), b_v (rad/s).
        """
        g = self.gains
        return {"kp": list(g.kp), "ki_p": list(g.ki_p), "ki_v": list(g.ki_v), "kd": list(g.kd),
                "b_p": list(self.b_p), "b_v": list(self.b_v)}

    def as_dict(self) -> dict:
        """The design, its rules and its check as plain data (JSON-ready; angles in deg where the key says so).

        Returns
        -------
        dict
            Plain values only: lists, floats, strings, None.
        """
        return {
            "ok": self.ok, "verdict": self.verdict(),
            "q_target_deg": [math.degrees(v) for v in self.q_target], "sample_period": self.sample_period,
            "coupling": self.coupling, "believed_payload_kg": self.believed_payload,
            "method": ("per-joint triple pole at z = exp(-omega dT) by control.acker on the ZOH-sampled, "
                       "integral-augmented joint model D_jj e'' + G_jj e = u; ki_v = 0"),
            "bandwidth_rule": (f"largest common omega <= min({OMEGA_MAX:g} rad/s, {SAMPLING_RULE:g} / dT) passing "
                               f"the check; b_p shrunk so the box torque and the transient peak <= {TORQUE_USE:g} "
                               f"u_max, b_p >= {BOX_SAMPLES:g} b_v dT and >= {REACH_P:g} a_max dT^2"),
            "encoder_counts_rad": list(self.counts),
            "encoder_rule": (f"kd_j r_j / D_jj <= {QUIET_SPEED:g} rad/s for every joint with an encoder "
                             "count r_j > 0" if any(c > 0.0 for c in self.counts) else "none: exact sensing"),
            "box_rule": (f"b_p = max({B_P_MIN:g} rad, {BOX_P:g} a_max dT^2), b_v = max({B_V_MIN:g} rad/s, "
                         f"{BOX_V:g} a_max dT), a_max = (D^-1)_jj (u_max + |g_j(q_f)|)"),
            "omega_rad_s": list(self.omega), "omega_cap_rad_s": self.omega_cap,
            "parameters": self.parameter_lists(),
            "box_requested": {"b_p": list(self.b_p_requested), "b_v": list(self.b_v_requested)},
            "notes": list(self.notes), "refusal_hint": self.refusal_hint,
            "check": self.check.as_dict(),
            "verification": None if self.verification is None else self.verification.as_dict(),
        }


def _fit_box(lin: Linearisation, gains: PIGains, b_p0: Vec3, b_v0: Vec3, u_max: Vec3, dt: float,
             coupling: str) -> tuple[Vec3, bool]:
    """b_p per joint: as requested where the torque fits, else shrunk until both the hand-off torque and the
    transient peak are within TORQUE_USE u_max; False if that needs b_p below its floor (the end game's reach
    and 3 b_v dT)."""
    holding = np.abs(lin.holding_torque)
    room = TORQUE_USE * np.array(u_max) - holding
    per_rad = np.abs(gains.kp) + np.abs(gains.ki_v)
    b = np.minimum(np.array(b_p0), np.maximum(room - np.abs(gains.kd) * np.array(b_v0), 0.0) / per_rad)
    reach = REACH_P * max_acceleration(lin, u_max) * dt * dt
    floor = np.minimum(np.array(b_p0), np.maximum(BOX_SAMPLES * np.array(b_v0) * dt, reach))
    if np.any(b < floor):
        return _floats(b), False
    if not TRANSIENT_BOX:
        return _floats(b), True
    M = loop_matrix(lin, gains, dt, coupling)
    if pi.spectral_radius(M) >= 1.0:
        return _floats(b), False
    resp = peak_responses(M, gains)
    for _ in range(60):
        peak = (resp @ np.concatenate([b, b_v0])).max(axis=0)
        over = peak > room * (1.0 + 1e-9)
        if not over.any():
            return _floats(b), True
        b = np.where(over, b * np.clip(room / peak, 0.5, 0.999), b)
        if np.any(b < floor):
            return _floats(b), False
    return _floats(b), False


def design_pi(arm: Puma600, q_target: Sequence[float], sample_period: float, coupling: str = "gauss-seidel",
              b_p: Sequence[float] | None = None, b_v: Sequence[float] | None = None,
              counts: Sequence[float] | None = None, u_bound: Sequence[float] | None = None) -> Design:
    """Design and check the PI stage for the controller's believed arm: the one gain rule.

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (its payload is the believed payload).
    q_target : sequence of 3 float
        Target angles, rad.
    sample_period : float
        The controller's sample period dT, s.
    coupling : str
        ``"gauss-seidel"`` (the torque reaches the plant in the same sample) or ``"jacobi"`` (one sample late).
    b_p, b_v : sequence of 3 float, optional
        The requested hand-off box, rad and rad/s (default: :func:`hand_off_box`, the box rule); b_p may be
        shrunk so the PI does not saturate in it.
    counts : sequence of 3 float, optional
        The encoder resolution per joint the controller is told, rad (default none: exact sensing); a joint with
        a count > 0 gets a kd with kd r / D_jj <= ``QUIET_SPEED`` (module docstring).
    u_bound : sequence of 3 float, optional
        Torque magnitude the PI may use per joint, N m (default ``arm.u_max``).

    Returns
    -------
    Design
        The design; ``ok`` False (see ``verdict()``) when no candidate passes, with the best one tried.
        Remembered per process: equal arguments return the same object.

    Raises
    ------
    ValueError
        An unknown ``coupling``, or a sample period at which the sampled joint model overflows.
    """
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
    if u_bound is not None:
        arm = replace(arm, u_max=tuple(float(u) for u in u_bound))
    qf, dt = tuple(float(v) for v in q_target), float(sample_period)
    told = _counts(counts)
    try:
        d = _design(arm, qf, dt, coupling, *requested_box(arm, qf, dt, b_p, b_v), told)
    except OverflowError:  # cosh(w dT) of the sampled joint model: a period far beyond any design
        raise ValueError(f"sample_period = {dt!r} s: the joints' sampled model overflows at this period (no PI "
                         "design can hold the arm sampled this slowly); try one of a few ms") from None
    if d.ok:
        return d
    works = largest_working_period(arm, qf, dt, coupling, b_p, b_v, told)
    hint = (f"a sample_period of {works:.3g} s works here" if works else
            f"no sample_period down to {dt / 2.0**PERIOD_HALVINGS:.3g} s works here with this box and these bounds")
    return replace(d, refusal_hint=hint)


def largest_working_period(arm: Puma600, q_target: Vec3, sample_period: float, coupling: str,
                           b_p: Sequence[float] | None, b_v: Sequence[float] | None,
                           counts: Sequence[float] | None = None) -> float | None:
    """The longest sample period below ``sample_period`` (within 5 %) at which the rule finds a design for this
    target and box (None: the box rule's at each period), or None if none down to sample_period / 2^8. For the
    refusal: the sample period to ask for instead.

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (its payload is the believed payload).
    q_target : tuple of 3 float
        Target angles, rad.
    sample_period : float
        The refused sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    b_p, b_v : sequence of 3 float or None
        The requested box, rad and rad/s.
    counts : sequence of 3 float, optional
        The encoder resolution per joint, rad (default none: exact sensing).

    Returns
    -------
    float or None
        s.

    Raises
    ------
    OverflowError
        Half of ``sample_period`` is already a period at which the sampled joint model overflows.
    """
    told = _counts(counts)

    def ok(dt: float) -> bool:
        return _design(arm, q_target, dt, coupling, *requested_box(arm, q_target, dt, b_p, b_v), told).ok

    hi = sample_period
    for _ in range(PERIOD_HALVINGS):
        lo = hi / 2.0
        if ok(lo):
            break
        hi = lo
    else:
        return None
    while hi / lo > 1.05:  # ok at lo, refused at hi
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _floats(row: np.ndarray) -> Vec3:
    return float(row[0]), float(row[1]), float(row[2])


def _counts(counts: Sequence[float] | None) -> Vec3:
    return (0.0, 0.0, 0.0) if counts is None else _floats(np.asarray(counts, dtype=float))


def torque_bound(u_min: Sequence[float], u_max: Sequence[float]) -> Vec3:
    """The torque magnitude available both ways per joint, min(-u_min, u_max), N m.

    Parameters
    ----------
    u_min, u_max : sequence of 3 float
        Torque bounds, N m.

    Returns
    -------
    tuple of 3 float
        N m.

    Raises
    ------
    ValueError
        u_min and u_max differ in length.
    """
    return tuple(min(-lo, hi) for lo, hi in zip(u_min, u_max, strict=True))  # type: ignore[return-value]


@functools.lru_cache(maxsize=64)
def _design(arm: Puma600, qf: Vec3, dt: float, coupling: str, b_p0: Vec3, b_v0: Vec3,
            counts: Vec3 = (0.0, 0.0, 0.0)) -> Design:
    """:func:`design_pi` on normalised arguments, remembered per process: a design is a pure function of
    them, and the points of a lambda sweep (or the repeated runs of one scenario) all need the same one
    (about 90 ms each here)."""
    lin = linearise(dynamics.ArmModel.from_params(arm), qf)
    ab = [sampled_plant(lin, dt)] + [sampled_plant(linearise(m, qf), dt) for _, m in payload_models(arm)]
    cap = min(OMEGA_MAX, SAMPLING_RULE / dt)
    grid = np.geomspace(cap, cap * OMEGA_MIN_RATIO, OMEGA_GRID)
    # every candidate: omega_j = r_j omega; gains per joint for every distinct omega_j in one go
    pool = sorted({tuple(float(w * r) for r in ratios) for w in grid for ratios in RATIOS})
    table = np.array(pool)  # (N, 3)
    per_joint = [_joint_gains_batch(lin.inertia[j, j], lin.gravity_gradient[j, j], dt, table[:, j]) for j in range(3)]
    kp, ki, kd = (np.stack([per_joint[j][:, c] for j in range(3)], axis=1) for c in range(3))
    kiv = np.zeros_like(kp)
    quiet = np.ones(len(pool), dtype=bool)  # one count of velocity noise moves no joint faster than rest
    for j in range(3):
        if counts[j] > 0.0:
            quiet &= kd[:, j] * counts[j] <= QUIET_SPEED * lin.inertia[j, j]

    def gains_at(i: int) -> PIGains:
        return PIGains(kp=_floats(kp[i]), ki_p=_floats(ki[i]), ki_v=(0.0, 0.0, 0.0), kd=_floats(kd[i]))  # type: ignore[arg-type]

    def make(i: int, box_p: Vec3) -> Design:
        gains = gains_at(i)
        check = check_gains(arm, qf, gains, dt, coupling, box_p, b_v0)
        notes = [f"joint {j + 1}: b_p shrunk from {b_p0[j]:.4g} to {box_p[j]:.4g} rad so the PI does not saturate "
                 "in the hand-off box" for j in range(3) if box_p[j] < b_p0[j]]
        return Design(qf, dt, coupling, arm.payload.mass, pool[i], cap, gains, box_p, b_v0, b_p0,  # type: ignore[arg-type]
                      b_v0, check, tuple(notes), counts=counts, quiet=bool(quiet[i]))  # type: ignore[arg-type]

    def rho(idx, A, B) -> np.ndarray:
        ones = np.ones((len(idx), 3))
        return batch_rho(batch_matrices(A, B, kp[idx], ki[idx], kiv[idx], kd[idx], dt, coupling, ones))

    # every candidate's spectral radius for the believed payload; tried fastest slowest mode first
    rhos = rho(np.arange(len(pool)), *ab[0])
    ranked = []
    for i, omegas in enumerate(pool):
        if rhos[i] < 1.0 and quiet[i]:
            decay = -math.log(max(float(rhos[i]), 1e-300)) / dt  # rad/s, of the slowest mode
            ranked.append((-round(math.log(decay) / math.log(1.0 + RATE_BIN)), -math.prod(omegas), i))
    ranked.sort()
    order = [i for *_, i in ranked]
    if np.any(np.array(b_p0) < end_game_reach(lin, arm.u_max, dt)):
        order = []  # a box the end game may never enter: no gains can help (the check below says so)
    for start in range(0, len(order), SCREEN_CHUNK):
        chunk = order[start:start + SCREEN_CHUNK]
        chunk = [i for i, r in zip(chunk, np.max([rho(chunk, A, B) for A, B in ab[1:]], axis=0), strict=True)
                 if r < 1.0]  # stable at the other payloads too
        if not chunk:
            continue
        passed = _screen(ab[0], kp[chunk], ki[chunk], kiv[chunk], kd[chunk], dt, coupling)
        for i in (i for i, ok in zip(chunk, passed, strict=True) if ok):
            box_p, fits = _fit_box(lin, gains_at(i), b_p0, b_v0, arm.u_max, dt, coupling)
            if not fits:
                continue
            d = make(i, box_p)
            if d.ok:
                return d
    # refused: report the candidate whose worst spectral radius over the payloads is smallest
    every = np.flatnonzero(quiet) if quiet.any() else np.arange(len(pool))
    i = int(every[np.argmin(np.max([rhos[every], *(rho(every, A, B) for A, B in ab[1:])], axis=0))])
    box_p, _ = _fit_box(lin, gains_at(i), b_p0, b_v0, arm.u_max, dt, coupling)
    d = make(i, tuple(max(b, 1e-6) for b in box_p))  # type: ignore[arg-type]
    if d.ok:  # passed after all (it failed only the quick screen's corners, which the full check does not use)
        return d
    return replace(d, notes=(*d.notes, f"none of {len(pool)} candidate bandwidth sets (omega_j <= {cap:.3g} "
                                       "rad/s) passed"))
