"""The hand-off PI loop linearised at the target, sampled as it runs, and its check (Section II-D).

What the gain rule (:mod:`.pi_design`) designs against and what decides whether a gain set passes. numpy only
(the controller FMU runs it when a host sets no gains, and a host's Python needs nothing else).

**Linearisation.** The plant x = (q, q'), x' = (q', D(q)^-1 (u - h(q, q') - g(q))) at the target
(q_f, 0, u = g(q_f)) is A = [[0, I], [-D^-1 G, 0]], B = [[0], [D^-1]] with the full coupled inertia D(q_f)
and the gravity gradient G = dg/dq(q_f) (the Coriolis terms are quadratic in q' and u - g(q_f) = 0, so nothing
else survives). Everything is linearised for the payload the controller believes in; the check also applies
the same gains to the plant with no payload and with the full load.

**Check** (:func:`check_gains`). The loop that runs: the plant linearised at the target, ZOH-sampled at dT,
under the discrete PI of ``nmtf_controller.pi`` with every joint closed; with ``coupling = "jacobi"`` the plant
holds the torque one sample late (a delay state per joint). Reported: closed-loop poles, spectral radius,
damping of every pole (z = exp(s dT)), and per loop, with the other two closed: the gain margins (the factors
by which that joint's gains may be scaled down and up before the coupled loop goes unstable, found from the
closed-loop eigenvalues by bisection: exact) and the phase margin (from the loop's frequency response on the
unit circle, crossings refined). It passes when, for the believed payload, the loop is stable with every gain
margin at least 2 (6 dB) upwards and downwards and every phase margin at least 30 deg; the same gains keep the
loop stable with no payload and with the full load; b_p is outside the end game's reach (``end_game_reach``: a
smaller box may never be entered); the box torque is within u_max for every joint; and so is
the worst torque over the linear transient from anywhere in the box with all joints in PI at once (the joints
hand off together), which can exceed the hand-off torque (``TRANSIENT_BOX``; False only reports it).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from puma_plant import dynamics
from puma_plant.params import Puma600

from . import pi
from .choices import check_coupling
from .pi import PIGains

Vec3 = tuple[float, float, float]

GAIN_MARGIN = 2.0  # required per loop, both ways (6 dB)
PHASE_MARGIN_DEG = 30.0  # required per loop
TRANSIENT_BOX = True  # also require the linear transient's peak from the box within u_max


# ---- the linearised plant ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Linearisation:
    """The plant linearised at (q_f, 0, g(q_f)): x = (dq, dq'), u = torque deviation from g(q_f)."""

    q_target: Vec3
    inertia: np.ndarray  # D(q_f), kg m^2
    gravity_gradient: np.ndarray  # G = dg/dq(q_f), N m/rad
    holding_torque: np.ndarray  # g(q_f), N m
    A: np.ndarray  # 6 x 6
    B: np.ndarray  # 6 x 3


def linearise(model: dynamics.ArmModel, q_target: Sequence[float]) -> Linearisation:
    """The analytic Jacobian of the dynamics at the target at rest under its holding torque (``pi.linearised``).

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants, payload included.
    q_target : sequence of 3 float
        Target angles q_f, rad.

    Returns
    -------
    Linearisation
        D (kg m^2), G (N m/rad), g(q_f) (N m) and (A, B) at q_f.
    """
    q = tuple(float(v) for v in q_target)
    D, G, A, B = pi.linearised(model, q)  # type: ignore[arg-type]
    return Linearisation(q, D, G, np.array(dynamics.gravity(model, q)), A, B)  # type: ignore[arg-type]


# ---- the loop that runs -----------------------------------------------------------------------------------

def sampled_plant(lin: Linearisation, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd): the linearised plant under a zero-order hold at dt (exact, by the matrix exponential).

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    dt : float
        Sample period, s.

    Returns
    -------
    Ad : numpy.ndarray
        (6, 6).
    Bd : numpy.ndarray
        (6, 3), rad and rad/s per N m.
    """
    return _sampled_cached(lin.A.tobytes(), lin.B.tobytes(), float(dt))


@functools.lru_cache(maxsize=256)
def _sampled_cached(a: bytes, b: bytes, dt: float) -> tuple[np.ndarray, np.ndarray]:
    A, B = np.frombuffer(a).reshape(6, 6), np.frombuffer(b).reshape(6, 3)
    M = expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    return M[:6, :6].copy(), M[:6, 6:].copy()


_PADE6 = (1.0, 1.0 / 2.0, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665280.0)


def expm(M: np.ndarray) -> np.ndarray:
    """exp(M) by scaling and squaring with the diagonal [6/6] Pade approximant (Golub & Van Loan, Alg. 11.3.1):
    M is scaled by 2^-s to a 1-norm <= 1/2, where the approximant's relative error is below 1e-17, then squared
    s times. The tests hold it to scipy.linalg.expm; here so that the FMU does not need scipy.

    Parameters
    ----------
    M : numpy.ndarray
        A square matrix.

    Returns
    -------
    numpy.ndarray
        exp(M), same shape; inf or nan where the squaring overflows (no warning).
    """
    norm = float(np.linalg.norm(M, 1))
    s = math.ceil(math.log2(norm / 0.5)) if norm > 0.5 else 0
    X = M / 2.0**s
    eye = np.eye(M.shape[0])
    power, N, D = eye, _PADE6[0] * eye, _PADE6[0] * eye
    for k, c in enumerate(_PADE6[1:], start=1):
        power = power @ X
        N += c * power
        D += (-c if k % 2 else c) * power
    E = np.linalg.solve(D, N)
    with np.errstate(over="ignore", invalid="ignore"):  # a sample period far too long overflows to inf/nan, which
        for _ in range(s):  # the design then refuses with its reason
            E = E @ E
    return E


def loop_matrix(lin: Linearisation, gains: PIGains, dt: float, coupling: str = "gauss-seidel",
                scale: Sequence[complex] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """``pi.loop_matrix`` of the plant sampled at dt; joint j's output multiplied by scale[j].

    States (dq, dq', I) and, for jacobi, the torque deviation the plant holds (the output of the last sample).

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    scale : sequence of 3 float or complex
        Factor on each joint's controller output.

    Returns
    -------
    numpy.ndarray
        (9, 9) for gauss-seidel, (12, 12) for jacobi; complex where ``scale`` is.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    Ad, Bd = sampled_plant(lin, dt)
    return pi.loop_matrix(Ad, Bd, gains, dt, coupling, scale)


def loop_transfer(Ad: np.ndarray, Bd: np.ndarray, gains: PIGains, dt: float, coupling: str,
                  j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """L_j(z) as discrete (A, B, C, D): broken at joint j's torque, the other loops closed; the loop closes as
    1 + L_j = 0.

    Parameters
    ----------
    Ad, Bd : numpy.ndarray
        The plant sampled at dt, (6, 6) and (6, 3) (:func:`sampled_plant`).
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    j : int
        Joint, 0-based.

    Returns
    -------
    tuple of 4 numpy.ndarray
        A (n, n), B (n, 1), C (1, n), D (1, 1), n = 9 (gauss-seidel) or 12; L_j is dimensionless (N m per N m).

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    check_coupling(coupling)
    open_j = [1.0, 1.0, 1.0]
    open_j[j] = 0.0
    A = pi.loop_matrix(Ad, Bd, gains, dt, coupling, open_j)
    K = np.hstack([np.diag(gains.kp), np.diag(gains.kd)])
    e = np.eye(3)[:, [j]]
    if coupling == "gauss-seidel":
        B = np.vstack([Bd @ e, np.zeros((3, 1))])
        C = np.hstack([-K[[j], :], e.T])
    else:
        B = np.vstack([np.zeros((9, 1)), e])
        C = np.hstack([-K[[j], :], e.T, np.zeros((1, 3))])
    return A, B, -C, np.zeros((1, 1))


@dataclass(frozen=True)
class LoopMargins:
    """Joint j's loop with the other two closed (gain factors: the loop is stable strictly between them)."""

    gain_down: float  # largest factor < 1 at which the coupled loop is unstable (0: none)
    gain_up: float  # smallest factor > 1 at which it is unstable (inf: none up to 1e3)
    phase_deg: float  # phase margin, deg (inf: |L| never crosses 1)
    crossover: float  # rad/s of the crossing that sets the phase margin (nan if none)

    def as_dict(self) -> dict:
        """The margins as plain data, the gain margins also in dB.

        Returns
        -------
        dict
            Gain factors (and dB), the phase margin (deg) and its crossover (rad/s).
        """
        return {"gain_margin_down": self.gain_down, "gain_margin_up": self.gain_up,
                "gain_margin_down_dB": 20 * math.log10(self.gain_down) if self.gain_down > 0 else -math.inf,
                "gain_margin_up_dB": 20 * math.log10(self.gain_up) if math.isfinite(self.gain_up) else math.inf,
                "phase_margin_deg": self.phase_deg, "crossover_rad_s": self.crossover}


def _gain_margin(stable, up: bool) -> float:
    """Smallest factor > 1 (up) or largest < 1 (down) at which ``stable`` (vectorised over factors) fails: scan on
    a geometric grid, then refine the bracket 16-fold per round (relative precision ~1e-9)."""
    grid = np.geomspace(1.0, 1e3 if up else 1e-3, 32)
    ok = stable(grid[1:])
    if ok.all():
        return math.inf if up else 0.0
    i = int(np.argmin(ok)) + 1  # first unstable factor in grid
    lo, hi = math.log(grid[i - 1]), math.log(grid[i])  # stable at lo, unstable at hi
    for _ in range(8):
        pts = np.linspace(lo, hi, 18)[1:-1]
        ok = stable(np.exp(pts))
        bad = np.flatnonzero(~ok)
        k = int(bad[0]) if bad.size else pts.size
        lo, hi = (pts[k - 1] if k > 0 else lo), (pts[k] if k < pts.size else hi)
    return float(np.exp(hi))


def frequency_response(L: tuple[np.ndarray, ...], w: np.ndarray, dt: float) -> np.ndarray:
    """L(exp(j w dt)) for a SISO discrete state-space system (A, B, C, D), batched.

    Parameters
    ----------
    L : tuple of 4 numpy.ndarray
        (A, B, C, D), as :func:`loop_transfer` gives.
    w : numpy.ndarray
        Frequencies, rad/s.
    dt : float
        Sample period, s.

    Returns
    -------
    numpy.ndarray
        Complex, one value per frequency.
    """
    A, B, C, D = L
    z = np.exp(1j * np.asarray(w, dtype=float) * dt)
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size, *B.shape)))
    return (C @ x)[:, 0, 0] + D[0, 0]


def _phase_margin(L: tuple[np.ndarray, ...], dt: float) -> tuple[float, float]:
    """Smallest phase margin over the gain crossovers |L| = 1 on the unit circle, and its frequency (rad/s)."""
    nyquist = math.pi / dt
    w = np.concatenate([np.geomspace(1e-3, nyquist, 1000)[:-1], [nyquist]])
    mag = np.abs(frequency_response(L, w, dt)) - 1.0
    best, at = math.inf, math.nan
    for i in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        lo, hi = float(w[i]), float(w[i + 1])
        for _ in range(4):  # refine the bracket 32x per round on a fine grid
            ww = np.linspace(lo, hi, 33)
            mm = np.abs(frequency_response(L, ww, dt)) - 1.0
            k = int(np.flatnonzero(np.sign(mm[:-1]) != np.sign(mm[1:]))[0])
            lo, hi = float(ww[k]), float(ww[k + 1])
        wc = 0.5 * (lo + hi)
        pm = 180.0 - abs(math.degrees(float(np.angle(frequency_response(L, np.array([wc]), dt)[0]))))
        if pm < best:
            best, at = pm, wc
    return best, at


def loop_margins(lin: Linearisation, gains: PIGains, dt: float, coupling: str = "gauss-seidel") -> list[LoopMargins]:
    """Gain and phase margins of each joint's loop with the other loops closed.

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).

    Returns
    -------
    list of 3 LoopMargins
        One per joint, joint 1 first.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    Ad, Bd = sampled_plant(lin, dt)
    out = []
    kp, ki_p, ki_v, kd = gain_arrays([gains])
    for j in range(3):
        def stable(ks: np.ndarray, j: int = j) -> np.ndarray:
            scale = np.ones((ks.size, 3))
            scale[:, j] = ks
            rep = (np.repeat(a, ks.size, axis=0) for a in (kp, ki_p, ki_v, kd))
            return batch_rho(batch_matrices(Ad, Bd, *rep, dt, coupling, scale)) < 1.0

        pm, wc = _phase_margin(loop_transfer(Ad, Bd, gains, dt, coupling, j), dt)
        out.append(LoopMargins(_gain_margin(stable, False), _gain_margin(stable, True), pm, wc))
    return out


def box_torque(gains: PIGains, b_p: Sequence[float], b_v: Sequence[float], holding: Sequence[float]) -> list[float]:
    """The largest |u_j| the PI asks for at the hand-off from anywhere in the box (exact: see module docstring).

    Parameters
    ----------
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    b_p : sequence of 3 float
        rad.
    b_v : sequence of 3 float
        rad/s.
    holding : sequence of 3 float
        g(q_f), N m (the integrator's start).

    Returns
    -------
    list of 3 float
        N m.
    """
    return [(abs(gains.kp[j]) + abs(gains.ki_v[j])) * b_p[j] + abs(gains.kd[j]) * b_v[j] + abs(holding[j])
            for j in range(3)]


def peak_responses(M: np.ndarray, gains: PIGains) -> np.ndarray:
    """|u deviation at sample k| per unit initial (dq, dq'), stacked over k: shape (steps, 3, 6).

    Parameters
    ----------
    M : numpy.ndarray
        A stable loop matrix (spectral radius < 1: the callers check), :func:`loop_matrix`.
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).

    Returns
    -------
    numpy.ndarray
        (steps, 3, 6): N m per rad (dq columns) and per rad/s (dq' columns); steps until the slowest mode
        decays to 1e-4, at most 20000.
    """
    rho = pi.spectral_radius(M)
    K = np.hstack([np.diag(gains.kp), np.diag(gains.kd)])
    n = M.shape[0]
    Cu = np.zeros((3, n))
    Cu[:, :6], Cu[:, 6:9] = -K, np.eye(3)  # the controller's output deviation (what the plant gets, maybe later)
    steps = min(20000, math.ceil(math.log(1e-4) / math.log(max(rho, 1e-12))) + 10)
    out = np.empty((steps, 3, 6))
    P = np.eye(n)[:, :6]
    for k in range(steps):
        out[k] = np.abs(Cu @ P)
        P = M @ P
    return out


def transient_peak(lin: Linearisation, gains: PIGains, dt: float, coupling: str, b_p: Sequence[float],
                   b_v: Sequence[float]) -> list[float]:
    """Worst |u_j - g_j(q_f)| over the linear transient with every joint in PI from anywhere in the box (|dq_j| <=
    b_p, |dq'_j| <= b_v, integrators at the holding torque): exact for the linear loop; inf if it is unstable.

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    b_p : sequence of 3 float
        rad.
    b_v : sequence of 3 float
        rad/s.

    Returns
    -------
    list of 3 float
        N m.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    M = loop_matrix(lin, gains, dt, coupling)
    if pi.spectral_radius(M) >= 1.0:
        return [math.inf] * 3
    box = np.array([*b_p, *b_v])
    return [float(v) for v in (peak_responses(M, gains) @ box).max(axis=0)]


# ---- the check ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LoopCheck:
    """The sampled coupled loop for one plant (payload) under one gain set."""

    payload: float  # kg, the plant's
    poles: np.ndarray  # closed-loop eigenvalues (z plane)
    spectral_radius: float
    damping: np.ndarray  # zeta of each pole, from s = log(z) / dT
    margins: list[LoopMargins] | None  # per joint; None when not computed (or the loop is unstable)

    @property
    def stable(self) -> bool:
        """The spectral radius is below 1.

        Returns
        -------
        bool
            The sampled loop is asymptotically stable.
        """
        return self.spectral_radius < 1.0

    @property
    def min_damping(self) -> float:
        """The least damping ratio zeta over the poles.

        Returns
        -------
        float
            Dimensionless (:func:`damping`: 0 where a pole is at z = 1).
        """
        return float(np.min(self.damping))

    def as_dict(self) -> dict:
        """The loop as plain data: poles as [re, im] pairs, damping, margins.

        Returns
        -------
        dict
            Plain values only (payload in kg).
        """
        return {"payload_kg": self.payload, "stable": self.stable, "spectral_radius": self.spectral_radius,
                "min_damping": self.min_damping,
                "poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "damping": [float(z) for z in self.damping],
                "margins": None if self.margins is None else [m.as_dict() for m in self.margins]}


def damping(poles: np.ndarray, dt: float) -> np.ndarray:
    """zeta of each z-plane pole, -Re(s) / |s| with s = log(z) / dT (as ``control.damp`` computes it), except at the
    two poles where that is inf/inf or 0/0 (``control.damp`` gives nan there, and so did this):

    - z = 0, a deadbeat pole (gone after one sample): s -> -inf, and zeta -> 1 from every direction: 1;
    - z = 1, an integrator that neither decays nor grows (s = 0, marginally stable): 0, as everywhere else on the
      unit circle (there is no one limit here: it is 1 from inside along the real axis, -1 from outside).

    Parameters
    ----------
    poles : numpy.ndarray
        z-plane poles.
    dt : float
        Sample period, s.

    Returns
    -------
    numpy.ndarray
        zeta per pole, dimensionless (1 at z = 0, 0 at z = 1; never nan for finite poles).
    """
    z = np.asarray(poles, dtype=complex)
    out = np.empty(z.shape)
    deadbeat, marginal = z == 0, z == 1
    rest = ~(deadbeat | marginal)
    s = np.log(z[rest]) / dt
    out[rest] = -s.real / np.abs(s)
    out[deadbeat], out[marginal] = 1.0, 0.0
    return out


def check_loop(lin: Linearisation, gains: PIGains, dt: float, coupling: str, payload: float,
               margins: bool = True) -> LoopCheck:
    """The sampled coupled loop on one plant: its poles, spectral radius, damping and (if asked) margins.

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    payload : float
        The plant's payload, kg (reported only).
    margins : bool
        Compute each joint's margins (only where the loop is stable).

    Returns
    -------
    LoopCheck
        ``margins`` None where not asked for or the loop is unstable.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    poles = np.linalg.eigvals(loop_matrix(lin, gains, dt, coupling))
    rho = float(np.max(np.abs(poles)))
    return LoopCheck(payload, poles, rho, damping(poles, dt),
                     loop_margins(lin, gains, dt, coupling) if margins and rho < 1.0 else None)


@dataclass(frozen=True)
class Check:
    """Everything the verdict rests on, for one gain set and box."""

    sample_period: float
    coupling: str
    believed: LoopCheck
    extremes: tuple[LoopCheck, ...]  # the same gains on the plant with no payload and the full load (the ones
    # that differ from the believed payload)
    box_torque: list[float]  # N m, at the hand-off
    transient_peak: list[float]  # N m, incl. |g_j|: the worst over the linear transient (reported only)
    u_max: Vec3
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """No problem was found.

        Returns
        -------
        bool
            The gains and the box pass.
        """
        return not self.problems

    def as_dict(self) -> dict:
        """The check as plain data (torques in N m).

        Returns
        -------
        dict
            Plain values only.
        """
        return {"ok": self.ok, "problems": list(self.problems), "sample_period": self.sample_period,
                "coupling": self.coupling, "believed": self.believed.as_dict(),
                "extremes": [c.as_dict() for c in self.extremes],
                "box_torque": {"hand_off_N_m": self.box_torque, "transient_peak_N_m": self.transient_peak,
                               "u_max_N_m": list(self.u_max)}}


def max_acceleration(lin: Linearisation, u_bound: Sequence[float]) -> np.ndarray:
    """a_max,j = (D^-1)_jj (u_bound_j + |g_j(q_f)|), rad/s^2: the joint's largest acceleration at the target
    (alpha_j u_max,j + |beta_j| of eq. 12 there, the other joints holding).

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    u_bound : sequence of 3 float
        Torque magnitude per joint, N m.

    Returns
    -------
    numpy.ndarray
        (3,), rad/s^2.
    """
    return np.diag(np.linalg.inv(lin.inertia)) * (np.asarray(u_bound, dtype=float) + np.abs(lin.holding_torque))


def end_game_reach(lin: Linearisation, u_bound: Sequence[float], dt: float) -> np.ndarray:
    """rad per joint: the position error the end game may leave at rest (a velocity-exact stop from a plan that
    ends inside the sample leaves at most a_max dT^2 / 8); a box with a smaller b_p may never be entered.

    Parameters
    ----------
    lin : Linearisation
        The plant at the target (:func:`linearise`).
    u_bound : sequence of 3 float
        Torque magnitude per joint, N m.
    dt : float
        Sample period, s.

    Returns
    -------
    numpy.ndarray
        (3,), rad.
    """
    return max_acceleration(lin, u_bound) * dt * dt / 8.0


def payload_models(arm: Puma600) -> list[tuple[float, dynamics.ArmModel]]:
    """(mass, model) of the plants the check also closes the loop on: no payload and the full load.

    Parameters
    ----------
    arm : Puma600
        The arm (its payload offset is kept).

    Returns
    -------
    list of 2 tuple of (float, dynamics.ArmModel)
        Mass in kg and the arm model carrying it.
    """
    return [(m, dynamics.ArmModel.from_params(arm.with_payload(m))) for m in (0.0, arm.full_load_mass)]


def check_gains(arm: Puma600, q_target: Sequence[float], gains: PIGains, dt: float, coupling: str,
                b_p: Sequence[float], b_v: Sequence[float]) -> Check:
    """Check a gain set and the hand-off box (b_p, b_v, rad and rad/s) for the controller's believed arm ``arm``
    (its payload) at q_target.

    Parameters
    ----------
    arm : Puma600
        The arm as the controller believes it (its payload is the believed payload).
    q_target : sequence of 3 float
        Target angles, rad.
    gains : PIGains
        kp (N m/rad), ki_p (N m/(rad s)), ki_v (N m/rad), kd (N m s/rad).
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    b_p : sequence of 3 float
        rad.
    b_v : sequence of 3 float
        rad/s.

    Returns
    -------
    Check
        ``ok`` where ``problems`` is empty.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    lin = linearise(dynamics.ArmModel.from_params(arm), q_target)
    believed = check_loop(lin, gains, dt, coupling, arm.payload.mass)
    extremes = tuple(check_loop(linearise(m, q_target), gains, dt, coupling, mass)
                     for mass, m in payload_models(arm) if m != dynamics.ArmModel.from_params(arm))
    need = box_torque(gains, b_p, b_v, lin.holding_torque)
    peak = [p + abs(g) for p, g in zip(transient_peak(lin, gains, dt, coupling, b_p, b_v), lin.holding_torque,
                                       strict=True)]
    problems = []
    if not believed.stable:
        problems.append(f"the sampled coupled loop is unstable for the believed payload ({arm.payload.mass:g} kg): "
                        f"spectral radius {believed.spectral_radius:.5f}")
    else:
        for j, m in enumerate(believed.margins or ()):
            if m.gain_up < GAIN_MARGIN or m.gain_down > 1.0 / GAIN_MARGIN:
                problems.append(f"joint {j + 1}: gain margin {m.gain_down:.3g} .. {m.gain_up:.3g}, "
                                f"needs {1 / GAIN_MARGIN:g} .. {GAIN_MARGIN:g}")
            if m.phase_deg < PHASE_MARGIN_DEG:
                problems.append(f"joint {j + 1}: phase margin {m.phase_deg:.1f} deg, needs {PHASE_MARGIN_DEG:g}")
    for c in extremes:
        if not c.stable:
            problems.append(f"unstable on the plant with payload {c.payload:g} kg: spectral radius "
                            f"{c.spectral_radius:.5f}")
    reach = end_game_reach(lin, arm.u_max, dt)
    for j in range(3):
        if b_p[j] < reach[j]:
            problems.append(f"joint {j + 1}: b_p {b_p[j]:.3g} rad is inside the end game's reach ({reach[j]:.3g} rad "
                            f"at dT = {dt:g} s): the joint may stop outside its box and never hand off")
        if need[j] > arm.u_max[j]:
            problems.append(f"joint {j + 1}: the PI asks for up to {need[j]:.1f} N m in the hand-off box "
                            f"(b_p {b_p[j]:.3g} rad, b_v {b_v[j]:.3g} rad/s), more than u_max {arm.u_max[j]:g} N m")
        elif TRANSIENT_BOX and peak[j] > arm.u_max[j]:
            problems.append(f"joint {j + 1}: from inside the hand-off box the linear transient needs up to "
                            f"{peak[j]:.1f} N m, more than u_max {arm.u_max[j]:g} N m (b_p {b_p[j]:.3g} rad)")
    return Check(dt, coupling, believed, extremes, need, peak, arm.u_max, tuple(problems))


def batch_matrices(Ad: np.ndarray, Bd: np.ndarray, kp: np.ndarray, ki_p: np.ndarray, ki_v: np.ndarray,
                    kd: np.ndarray, dt: float, coupling: str, scale: np.ndarray) -> np.ndarray:
    """:func:`loop_matrix` for N gain sets and scales at once (arrays of shape (N, 3)): shape (N, n, n).

    Parameters
    ----------
    Ad, Bd : numpy.ndarray
        The plant sampled at dt, (6, 6) and (6, 3) (:func:`sampled_plant`).
    kp, ki_p, ki_v, kd : numpy.ndarray
        (N, 3): N m/rad, N m/(rad s), N m/rad, N m s/rad.
    dt : float
        Sample period, s.
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"`` (the torque one sample late) (``choices.COUPLINGS``).
    scale : numpy.ndarray
        (N, 3) factors on each joint's controller output, float or complex.

    Returns
    -------
    numpy.ndarray
        (N, 9, 9) for gauss-seidel, (N, 12, 12) for jacobi.

    Raises
    ------
    ValueError
        ``coupling`` is not one of ``choices.COUPLINGS``.
    """
    N = kp.shape[0]
    n = 9 if check_coupling(coupling) == "gauss-seidel" else 12
    M = np.zeros((N, n, n), dtype=complex if np.iscomplexobj(scale) else float)
    idx = np.arange(3)
    if coupling == "gauss-seidel":
        M[:, :6, :6] = Ad
        M[:, :6, :3] -= Bd[None, :, :] * (scale * kp)[:, None, :]
        M[:, :6, 3:6] -= Bd[None, :, :] * (scale * kd)[:, None, :]
        M[:, :6, 6:9] = Bd[None, :, :] * scale[:, None, :]
    else:
        M[:, :6, :6] = Ad
        M[:, :6, 9:12] = Bd
        M[:, 9 + idx, idx] = -(scale * kp)
        M[:, 9 + idx, 3 + idx] = -(scale * kd)
        M[:, 9 + idx, 6 + idx] = scale
    M[:, 6 + idx, idx] = -dt * ki_p
    M[:, 6 + idx, 3 + idx] = -dt * ki_v
    M[:, 6 + idx, 6 + idx] = 1.0
    return M


def batch_rho(M: np.ndarray) -> np.ndarray:
    """The spectral radius of each matrix of a stack.

    Parameters
    ----------
    M : numpy.ndarray
        (N, n, n).

    Returns
    -------
    numpy.ndarray
        (N,).
    """
    return np.max(np.abs(np.linalg.eigvals(M)), axis=-1)


def gain_arrays(gains: Sequence[PIGains]) -> tuple[np.ndarray, ...]:
    """The gain sets as the arrays :func:`batch_matrices` takes.

    Parameters
    ----------
    gains : sequence of PIGains
        N gain sets.

    Returns
    -------
    tuple of 4 numpy.ndarray
        kp, ki_p, ki_v, kd, each (N, 3).
    """
    return tuple(np.array([getattr(g, name) for g in gains], dtype=float) for name in ("kp", "ki_p", "ki_v", "kd"))
