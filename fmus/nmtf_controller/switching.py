"""The per-joint minimum time-fuel law of Kim & Shin (1985), Section II-A, derived afresh.

Joint model ``x'' = alpha u + beta`` with constants alpha > 0 and beta, bounds u_min < 0 < u_max, cost
``J = int_0^T (lam + |u|) dt`` with free final time, target (0, 0) in error coordinates
(z_p, z_v) = (x - x_f, x' - x_f'). Writing the thrust s = alpha u turns the cost into
``int (alpha lam + |s|) dt / alpha``, so the switching curves depend on Lambda = alpha lam, compared
with |beta| in consistent units (rad/s^2):

- case A, Lambda > |beta|: bang-off-bang, curves of Fig. 1 (eqs. 14-15);
- case B, beta >= Lambda: the drift does the work, Fig. 2 (eq. 16-17, re-derived: the OCR is garbled);
- case C, -beta >= Lambda: the mirror image of B.

The paper prints lam where alpha lam belongs, which is exactly optimal for ``int (lam + alpha |u|) dt``;
``variant="paper"`` gives that law. Every function works on a canonical problem with beta >= 0 and
mirrors (z -> -z, u -> -u, bounds swapped) when beta < 0.

Curves used below, with accelerations g+ = alpha u_max + beta > 0, g- = alpha u_min + beta < 0:
c-(v) = v^2 / (2 g-) (final u_min arc, v >= 0), c+(v) = v^2 / (2 g+) (final u_max arc, v <= 0),
d(v) = v^2 / (2 beta) (coast into the target, case B, v < 0), and the u_max -> 0 and u_min -> 0
switching curves delta- c-(v) and delta+ c+(v).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

_DELTA_CAP = 1e100  # delta- is infinite at beta = Lambda exactly; a huge finite value keeps 0 * delta = 0


class JointProblem(NamedTuple):
    """One joint's constant-parameter problem (an immutable tuple: built three times per sample).

    alpha: rad/s^2 per N m (> 0); beta: rad/s^2; u_min < 0 < u_max: N m; lam: N m (> 0), weight of time
    in ``int (lam + |u|) dt``; variant: "stated" (optimal for that cost) or "paper" (the printed law).
    """

    alpha: float
    beta: float
    u_min: float
    u_max: float
    lam: float
    variant: str = "stated"


@dataclass(frozen=True, slots=True)
class Arc:
    """A constant-torque piece of a plan: torque u (N m) for ``duration`` s."""

    u: float
    duration: float


@dataclass(frozen=True, slots=True)
class Plan:
    """The exact constant-parameter optimal trajectory from a state: arcs, final time (s), stated cost."""

    arcs: tuple[Arc, ...]
    final_time: float
    cost: float


class NoAuthorityError(ValueError):
    """The drift beats the joint's bound on the side that must oppose it: the target cannot be held."""


def authority_ok(p: JointProblem) -> bool:
    """True when both alpha u_max + beta > 0 and alpha u_min + beta < 0.

    Parameters
    ----------
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.

    Returns
    -------
    bool
        Both bounds beat the drift (the law then raises no :class:`NoAuthorityError`).
    """
    return p.alpha * p.u_max + p.beta > 0.0 > p.alpha * p.u_min + p.beta


def time_weight(p: JointProblem) -> float:
    """Lambda in rad/s^2: alpha lam for the stated cost, lam for the paper-literal law.

    Parameters
    ----------
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.

    Returns
    -------
    float
        Lambda, rad/s^2 (the paper variant takes lam's value in N m as printed).

    Raises
    ------
    ValueError
        ``p.variant`` is neither "stated" nor "paper".
    """
    if p.variant == "stated":
        return p.alpha * p.lam
    if p.variant == "paper":
        return p.lam
    raise ValueError(f"variant must be 'stated' or 'paper', got {p.variant!r}")


def case(p: JointProblem) -> str:
    """'A' when Lambda > |beta| (Fig. 1), 'B' when beta >= Lambda (Fig. 2: the drift wins), 'C' when
    -beta >= Lambda (case B mirrored). The law decides by this very function (:func:`_canon`).

    Parameters
    ----------
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.

    Returns
    -------
    str
        "A", "B" or "C".

    Raises
    ------
    ValueError
        An unknown variant.
    """
    return _case(p.beta, time_weight(p))


def _case(beta: float, lam: float) -> str:
    if beta >= lam:
        return "B"
    if -beta >= lam:
        return "C"
    return "A"


class _Canon(NamedTuple):
    """The problem mirrored so that beta >= 0, with its accelerations and curve factors."""

    sign: float  # +1, or -1 when mirrored
    beta: float
    gp: float  # alpha u_max + beta (canonical)
    gm: float  # alpha u_min + beta (canonical)
    u_plus: float  # canonical torque bounds
    u_minus: float
    drift_wins: bool  # case B (canonical beta >= Lambda)
    dm: float  # delta-
    dp: float  # delta+


def _canon(p: JointProblem) -> _Canon:
    if p.alpha <= 0.0 or not p.u_min < 0.0 < p.u_max or p.lam <= 0.0:
        raise ValueError(f"need alpha > 0, u_min < 0 < u_max and lam > 0, got {p}")
    sign = 1.0 if p.beta >= 0.0 else -1.0
    beta = abs(p.beta)
    u_plus, u_minus = (p.u_max, p.u_min) if sign > 0 else (-p.u_min, -p.u_max)
    sp, sm = p.alpha * u_plus, p.alpha * u_minus
    lam = time_weight(p)
    gp, gm = sp + beta, sm + beta
    if gm >= 0.0:
        raise NoAuthorityError(
            f"drift {p.beta:.6g} rad/s^2 exceeds the authority alpha*u = {abs(sm):.6g} rad/s^2 opposing it"
        )
    ld = (lam - beta) ** 2
    dm = 1.0 - 4.0 * lam * sm / ld if ld > 0.0 else _DELTA_CAP
    dp = 1.0 + 4.0 * lam * sp / (lam + beta) ** 2
    drift_wins = _case(p.beta, lam) != "A"  # case B, or C mirrored into B
    return _Canon(sign, beta, gp, gm, u_plus, u_minus, drift_wins, min(dm, _DELTA_CAP), dp)


def _region_law(z: float, v: float, c: _Canon) -> int:
    """Continuous-time feedback in canonical coordinates: +1 (u_plus), 0 (coast) or -1 (u_minus)."""
    if z == 0.0 and v == 0.0:
        return 0
    v2 = v * v
    if not c.drift_wins:  # case A, Fig. 1
        if v >= 0.0:
            if z <= c.dm * v2 / (2.0 * c.gm):
                return 1
            return 0 if z < v2 / (2.0 * c.gm) else -1
        if z <= v2 / (2.0 * c.gp):
            return 1
        return 0 if z < c.dp * v2 / (2.0 * c.gp) else -1
    # case B, Fig. 2
    if v >= 0.0:
        return 0 if z < v2 / (2.0 * c.gm) else -1
    d = v2 / (2.0 * c.beta)
    if z < c.dm * v2 / (2.0 * c.gm):
        return 0
    if z < d:
        return 1
    return 0 if z == d else -1


def control(z_p: float, z_v: float, p: JointProblem) -> float:
    """The continuous-time optimal feedback u(z_p, z_v) in {u_min, 0, u_max} (N m).

    Parameters
    ----------
    z_p, z_v : float
        Position error q - q_f (rad) and velocity error q' - q_f' (rad/s).
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.

    Returns
    -------
    float
        u_min, 0 or u_max, N m.

    Raises
    ------
    NoAuthorityError
        The drift beats the bound opposing it: no plan reaches the origin.
    ValueError
        Not alpha > 0, u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    c = _canon(p)
    k = _region_law(c.sign * z_p, c.sign * z_v, c)
    return _torque(k, c)


def region_map(p: JointProblem, z_p: Sequence[float], z_v: Sequence[float]) -> list[list[int]]:
    """sign(:func:`control`) on the grid z_p x z_v (rows z_v): +1 u_max, 0 coast, -1 u_min; all 0 where the
    drift beats the opposing bound. The law is canonicalised once, not per point (a figure's worth of points).

    Parameters
    ----------
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.
    z_p : sequence of float
        Position errors of the grid's columns, rad.
    z_v : sequence of float
        Velocity errors of the grid's rows, rad/s.

    Returns
    -------
    list of list of int
        ``len(z_v)`` rows of ``len(z_p)`` values in {-1, 0, 1}.

    Raises
    ------
    ValueError
        Not alpha > 0, u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    try:
        c = _canon(p)
    except NoAuthorityError:
        return [[0] * len(z_p) for _ in z_v]
    s, law = c.sign, _region_law
    return [[int(s) * law(s * z, s * v, c) for z in z_p] for v in z_v]


def _torque(k: int, c: _Canon) -> float:
    u = c.u_plus if k > 0 else c.u_minus if k < 0 else 0.0
    return c.sign * u if u else 0.0


def _coast_time(z0: float, v0: float, z1: float, v1: float, a: float) -> float:
    """Duration of a constant-acceleration arc between two states, well conditioned for a -> 0."""
    if v0 * v1 > 0.0:
        return 2.0 * (z1 - z0) / (v0 + v1)
    return (v1 - v0) / a if a != 0.0 else 0.0


def _sqrt0(x: float) -> float:
    return math.sqrt(x) if x > 0.0 else 0.0


def _coast_to_cm(z0: float, v0: float, b: float, gm: float) -> list[tuple[int, float]]:
    """Coast onto c- (v > 0 there), then u_minus into the origin."""
    vb = _sqrt0((v0 * v0 - 2.0 * b * z0) / (1.0 - b / gm))
    zb = vb * vb / (2.0 * gm)
    return [(0, _coast_time(z0, v0, zb, vb, b)), (-1, -vb / gm)]


def _coast_to_cp(z0: float, v0: float, b: float, gp: float) -> list[tuple[int, float]]:
    """Coast onto c+ (v < 0 there), then u_plus into the origin (case A only)."""
    vb = -_sqrt0((v0 * v0 - 2.0 * b * z0) / (1.0 - b / gp))
    zb = vb * vb / (2.0 * gp)
    return [(0, _coast_time(z0, v0, zb, vb, b)), (1, -vb / gp)]


def _canonical_arcs(z: float, v: float, c: _Canon) -> list[tuple[int, float]]:
    """Arcs (direction, duration) of the optimal constant-parameter trajectory to the origin."""
    gp, gm, b = c.gp, c.gm, c.beta
    k = _region_law(z, v, c)
    if z == 0.0 and v == 0.0:
        return []

    if not c.drift_wins:  # case A
        if k > 0:  # u_plus to the delta- curve (v_A >= 0), coast, u_minus
            va = _sqrt0((v * v / (2.0 * gp) - z) / (1.0 / (2.0 * gp) - c.dm / (2.0 * gm)))
            za = c.dm * va * va / (2.0 * gm)
            return [(1, (va - v) / gp), *_coast_to_cm(za, va, b, gm)]
        if k < 0:  # u_minus to the delta+ curve (v_A <= 0), coast, u_plus
            va = -_sqrt0((z - v * v / (2.0 * gm)) / (c.dp / (2.0 * gp) - 1.0 / (2.0 * gm)))
            za = c.dp * va * va / (2.0 * gp)
            return [(-1, (va - v) / gm), *_coast_to_cp(za, va, b, gp)]
        return _coast_to_cm(z, v, b, gm) if v >= 0.0 else _coast_to_cp(z, v, b, gp)
    # case B
    if k < 0:  # u_minus onto the drift curve d (v_A < 0), coast into the origin
        va = -_sqrt0((z - v * v / (2.0 * gm)) / (1.0 / (2.0 * b) - 1.0 / (2.0 * gm)))
        return [(-1, (va - v) / gm), (0, -va / b)]
    if k == 0:
        if v < 0.0 and z >= v * v / (2.0 * gp):  # on the drift curve
            return [(0, -v / b)]
        return _coast_to_cm(z, v, b, gm)
    # k > 0, v < 0: u_plus to the delta- curve (then coast, u_minus) or to the drift curve (then coast);
    # the separator is c+, the u_plus arc straight into the origin
    if z <= v * v / (2.0 * gp):
        va = -_sqrt0((v * v / (2.0 * gp) - z) / (1.0 / (2.0 * gp) - c.dm / (2.0 * gm)))
        za = c.dm * va * va / (2.0 * gm)
        return [(1, (va - v) / gp), *_coast_to_cm(za, va, b, gm)]
    va = -_sqrt0((z - v * v / (2.0 * gp)) / (1.0 / (2.0 * b) - 1.0 / (2.0 * gp)))
    return [(1, (va - v) / gp), (0, -va / b)]


def plan(z_p: float, z_v: float, p: JointProblem) -> Plan:
    """The exact arc plan of the constant-parameter optimum (Problem 2) from (z_p, z_v) to the origin.

    Parameters
    ----------
    z_p, z_v : float
        Position error q - q_f (rad) and velocity error q' - q_f' (rad/s).
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.

    Returns
    -------
    Plan
        The arcs (torque, duration), the final time (s) and the stated cost (N m s); arcs of zero length are
        dropped.

    Raises
    ------
    NoAuthorityError
        The drift beats the bound opposing it: no plan reaches the origin.
    ValueError
        Not alpha > 0, u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    c = _canon(p)
    arcs = []
    for k, t in _canonical_arcs(c.sign * z_p, c.sign * z_v, c):
        if t > 0.0:
            arcs.append(Arc(_torque(k, c), t))
    final_time = sum(a.duration for a in arcs)
    cost = sum((p.lam + abs(a.u)) * a.duration for a in arcs)
    return Plan(tuple(arcs), final_time, cost)


def sampled_control(z_p: float, z_v: float, p: JointProblem, sample_period: float) -> float:
    """The law for a controller that can change u only every ``sample_period`` s.

    It applies the torque the exact plan prescribes at the middle of the coming sample, i.e. it moves a
    switching instant to the nearer sample; it is exact whenever no switch falls inside the sample. One
    exception, where the optimum slides along the drift curve z = v^2 / (2 beta) into the target (cases B
    and C): a correction onto that curve shorter than a whole sample is skipped and the joint coasts. The
    pure law, sampled there, flips between u_min and u_max at every sample, and even the nearer-sample rule
    can sustain a limit cycle across the curve when the correction rates on its two sides differ; coasting
    keeps the offset from the curve constant (coast trajectories are parallel to it) and below one sample's
    worth of correction. Near the target (the whole plan shorter than half a sample) the joint coasts too.

    Parameters
    ----------
    z_p, z_v : float
        Position error q - q_f (rad) and velocity error q' - q_f' (rad/s).
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.
    sample_period : float
        s.

    Returns
    -------
    float
        Torque to hold over the coming sample: u_min, 0 or u_max, N m.

    Raises
    ------
    NoAuthorityError
        The drift beats the bound opposing it: no plan reaches the origin.
    ValueError
        Not alpha > 0, u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    return sampled_step(z_p, z_v, p, sample_period)[0]


def sampled_step(z_p: float, z_v: float, p: JointProblem, sample_period: float) -> tuple[float, bool]:
    """:func:`sampled_control`, and whether the exact plan reaches the target within the coming sample.

    The controller's end game (``nmtf``) uses the second: where the plan ends inside the sample, no single
    bound torque over the whole sample follows it (the rule above rounds the last switch to a sample and leaves
    up to alpha u_max dT / 2 of velocity, the chatter near the target), so the controller holds instead the
    torque that stops the joint at the end of the sample, as the plan does.

    Parameters
    ----------
    z_p, z_v : float
        Position error q - q_f (rad) and velocity error q' - q_f' (rad/s).
    p : JointProblem
        alpha (rad/s^2 per N m), beta (rad/s^2), the torque bounds (N m), lambda (N m) and the law's variant.
    sample_period : float
        s.

    Returns
    -------
    u : float
        Torque to hold over the coming sample (:func:`sampled_control`), N m.
    ends : bool
        The exact plan reaches the target within ``sample_period`` (also True at the target).

    Raises
    ------
    NoAuthorityError
        The drift beats the bound opposing it: no plan reaches the origin.
    ValueError
        Not alpha > 0, u_min < 0 < u_max and lambda > 0, or an unknown variant.
    """
    c = _canon(p)
    arcs = [a for a in _canonical_arcs(c.sign * z_p, c.sign * z_v, c) if a[1] > 0.0]
    total = 0.0
    for a in arcs:
        total += a[1]
    ends = total <= sample_period
    if len(arcs) == 2 and arcs[0][0] != 0 and arcs[1][0] == 0 and arcs[0][1] < sample_period:
        return 0.0, ends  # a short correction onto the drift curve: coast along it instead
    half, elapsed = 0.5 * sample_period, 0.0
    for k, duration in arcs:
        elapsed += duration
        if elapsed > half:
            return _torque(k, c), ends
    return 0.0, ends
