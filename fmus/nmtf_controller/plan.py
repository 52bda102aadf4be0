"""The coupled time-fuel problem of the whole arm, solved for NMTF+ (needs CasADi, imported lazily).

From the state x0 = (q, q') reach exactly (q_f, 0) at a free duration T, with u_min <= u <= u_max and the joint
ranges respected, minimising J = int_0^T (lambda + sum_j |u_j|) dt. Multiple shooting on ``N`` intervals of
length T / N, one RK4 step of ``puma_plant.dynamics.rk4_step`` per interval (the plant's own code, re-bound to
CasADi symbols by ``puma_plant.rebound``), the input piecewise constant and split u = u_hi p - |u_lo| m with
0 <= p, m <= 1 so that |u| is smooth. The stages are ordered [x_0, u_0, x_1, u_1, ...] with T carried as a
constant state, so that fatrop (CasADi's structure-exploiting interior-point solver) sees an optimal control
problem.

Everything that changes between solves is a parameter of the one compiled problem: the arm model's 16 lumped
constants (so a payload, believed or estimated, never means a new compile), lambda, x0, q_f and the bounds.
The problem's functions are generated as C and compiled once per machine, and found, by ``nmtf_controller.library``;
the :class:`Solver` takes the library it is given (checked again as CasADi loads it: one that fails is refused with
the reason), or none, and then solves the uncompiled problem (the same solutions within the solver's tolerance,
several times slower). NMTF+ takes CasADi from 3.7 on (:data:`MIN_CASADI`).

A model that knows a real arm's drives (``PlusConfig.model_drive``: viscous and Coulomb friction, motor inertia)
is planned by a second problem, the same transcription on ``puma_plant.drive.smooth_rk4_step`` (the rigid-link code
with the armature on D's diagonal and the Coulomb sign smoothed to tanh(q' / 0.01 rad/s)) with the drive's 9 values
as its last parameters; it has its own compiled library, so the rigid arm's plans are unchanged.
"""

from __future__ import annotations

import itertools
import math
import time
import types
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from puma_plant import drive as drives
from puma_plant import dynamics
from puma_plant.rebound import casadi_dynamics

from .manifest import built_with

N = 20  # shooting intervals (30 gave J 0.1-0.3 % lower for 1.5 x the time per iteration)
N_PARAM = 16 + 1 + 6 + 3 + 3 + 3  # model constants, lambda, x0, q_f, u_hi, |u_lo|
N_DRIVE = 9  # the drive variant's further parameters: viscous, Coulomb friction and armature per joint
T_BOUNDS = (1e-2, 5.0)  # s: the durations a plan may have
MODEL_FIELDS = tuple(f.name for f in fields(dynamics.ArmModel))
MIN_CASADI = (3, 7)  # PyPI's casadi has fatrop from 3.6.6 on, but 3.6.6 and 3.6.7's writes nlp_hess_l.casadi into the
# working folder whenever a solver is made, and fails in a read-only one (a sandboxed host's)

Vec3 = tuple[float, float, float]


class SolverUnavailable(RuntimeError):
    """NMTF+ cannot run here: CasADi (or its fatrop plugin) is missing."""


class LibraryRefused(RuntimeError):
    """A compiled problem that this CasADi cannot load, or whose functions are not this problem's (the message
    says which and why); the uncompiled problem runs instead."""


@dataclass(frozen=True, slots=True)
class Plan:
    """A solved plan: from ``t0`` (absolute, s) over ``T`` s, node states and interval torques (flat tuples)."""

    t0: float
    T: float
    x: tuple[float, ...]  # (N + 1) * 6: q, qd at the nodes
    u: tuple[float, ...]  # N * 3, N m
    J: float  # predicted cost to go, N m s
    iterations: int
    costate: tuple[float, ...] = ()  # (N + 1) * 6: dJ/dx at the nodes (the solver's multipliers), N m s per unit

    def state_at(self, model: dynamics.ArmModel, t: float, step=dynamics.rk4_step) -> tuple[float, ...]:
        """The state the plan predicts at absolute time t in [t0, t_end]: from the node before t, one RK4 step
        (``step(model, x, u, h)``: the rigid arm's, or the drive's) of the model under that interval's torque (the
        plan's own transcription, cut short).

        Parameters
        ----------
        model : dynamics.ArmModel
            The model the plan was made on.
        t : float
            Absolute time in [t0, t_end], s (before t0: the first node; past t_end: the last interval continued).
        step : callable
            ``step(model, x, u, h)``, default ``dynamics.rk4_step``.

        Returns
        -------
        tuple of 6 float
            (q, q'), rad and rad/s.
        """
        h = self.T / N
        i = min(max(int((t - self.t0) / h), 0), N - 1)
        node = tuple(self.x[6 * i:6 * i + 6])
        rest = t - (self.t0 + i * h)
        return node if rest <= 0.0 else step(model, node, self.torque(i), rest)

    def sensitivity_at(self, t: float) -> tuple[float, ...]:
        """dJ/dx of the cost to go at time t: the costate of the node before t (zeros where none was solved).

        Parameters
        ----------
        t : float
            Absolute time, s (clamped to the plan's nodes).

        Returns
        -------
        tuple of 6 float
            N m s per rad (q) and per rad/s (q').
        """
        if not self.costate:
            return (0.0,) * 6
        i = min(max(int((t - self.t0) / (self.T / N)), 0), N)
        return self.costate[6 * i:6 * i + 6]

    @property
    def t_end(self) -> float:
        """The plan's end, t0 + T.

        Returns
        -------
        float
            Absolute time, s.
        """
        return self.t0 + self.T

    def torque(self, i: int) -> Vec3:
        """The torque held over interval i.

        Parameters
        ----------
        i : int
            Interval, 0 to N - 1.

        Returns
        -------
        tuple of 3 float
            N m.
        """
        return self.u[3 * i], self.u[3 * i + 1], self.u[3 * i + 2]

    def mean_torque(self, t_a: float, t_b: float, after: Vec3) -> Vec3:
        """The plan's torque averaged over [t_a, t_b] (absolute): before t0 its first interval's, past its end
        ``after`` (the holding torque at the target).

        Parameters
        ----------
        t_a, t_b : float
            Absolute times, s, t_a < t_b.
        after : tuple of 3 float
            Torque past the plan's end, N m.

        Returns
        -------
        tuple of 3 float
            N m.
        """
        h = self.T / N
        acc = [0.0, 0.0, 0.0]
        end = self.t_end
        for i in range(min(max(int((t_a - self.t0) / h), 0), N - 1), N):
            lo = t_a if i == 0 else max(t_a, self.t0 + i * h)
            hi = min(t_b, end) if i == N - 1 else min(t_b, self.t0 + (i + 1) * h)
            if hi > lo:
                w = hi - lo
                acc[0] += w * self.u[3 * i]
                acc[1] += w * self.u[3 * i + 1]
                acc[2] += w * self.u[3 * i + 2]
            if hi >= t_b:
                break
        if t_b > end:
            w = t_b - max(t_a, end)
            acc[0] += w * after[0]
            acc[1] += w * after[1]
            acc[2] += w * after[2]
        span = t_b - t_a
        return acc[0] / span, acc[1] / span, acc[2] / span


def casadi_module():
    """CasADi (:data:`MIN_CASADI` or newer) with its fatrop plugin, or SolverUnavailable naming what is missing.

    Returns
    -------
    module
        ``casadi``.

    Raises
    ------
    SolverUnavailable
        CasADi cannot be imported, is older than :data:`MIN_CASADI`, or has no fatrop plugin.
    """
    try:
        import casadi  # here, not at the top: the paper's law runs without it, and it takes 0.3 s to import
    except ImportError as exc:
        raise SolverUnavailable("NMTF+ (law = 1) needs the Python package 'casadi' (pip install casadi) in the "
                                f"host's Python: {exc}") from exc
    if _release(casadi.__version__) < MIN_CASADI:
        raise SolverUnavailable(f"NMTF+ (law = 1) needs casadi >= {'.'.join(map(str, MIN_CASADI))} in the host's "
                                f"Python; this one is casadi {casadi.__version__}, "
                                + ("whose fatrop writes nlp_hess_l.casadi into the working folder at each solver's "
                                   "construction, and fails where that folder cannot be written"
                                   if casadi.has_nlpsol("fatrop") else "which has no fatrop solver plugin"))
    if not casadi.has_nlpsol("fatrop"):
        raise SolverUnavailable(f"NMTF+ (law = 1) needs CasADi's fatrop solver plugin, which this casadi "
                                f"{casadi.__version__} lacks")
    return casadi


def _release(version: str) -> tuple[int, ...]:
    """``"3.7.2"`` -> (3, 7, 2); the leading numbers of a version string."""
    parts = []
    for part in version.split("."):
        digits = "".join(itertools.takewhile(str.isdigit, part))
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def model_vector(model: dynamics.ArmModel) -> list[float]:
    """The arm model's lumped constants in the order the compiled problem takes them.

    Parameters
    ----------
    model : dynamics.ArmModel
        The arm's lumped constants, payload included.

    Returns
    -------
    list of 16 float
        ``MODEL_FIELDS`` order: kg m^2 (inertial) and N m (gravity).
    """
    return [getattr(model, name) for name in MODEL_FIELDS]


def n_param(drive: bool = False) -> int:
    """The compiled problem's parameter count: the rigid arm's, or with the drive's friction and armature.

    Parameters
    ----------
    drive : bool
        The variant with the drive's friction and armature, else the rigid arm's.

    Returns
    -------
    int
        N_PARAM, plus N_DRIVE with ``drive``.
    """
    return N_PARAM + (N_DRIVE if drive else 0)


def _stage_dynamics(x, u, par, drive: bool):
    """The next (q, q') from x = (q, q', T) under the torque u over T / N: one RK4 step of the plant's dynamics,
    ``drive``: of the arm with the drive's friction and armature (``puma_plant.drive.smooth_rk4_step``, the Coulomb
    sign smoothed as the benchmark's optimum smooths it), their 9 values the last parameters."""
    ca = casadi_module()
    sym = casadi_dynamics()
    model = types.SimpleNamespace(**{name: par[i] for i, name in enumerate(MODEL_FIELDS)})
    if drive:
        d = types.SimpleNamespace(viscous=tuple(par[32 + j] for j in range(3)),
                                  coulomb=tuple(par[35 + j] for j in range(3)),
                                  armature=tuple(par[38 + j] for j in range(3)))
        return drives.smooth_rk4_step(model, d, tuple(x[i] for i in range(6)), u, x[6] / N, ca.tanh,
                                      sym.mass_and_bias)
    return sym.rk4_step(model, tuple(x[i] for i in range(6)), u, x[6] / N)


def _stage_function(drive: bool = False):
    """x_{k+1} = F(x_k, w_k, p) and the stage's cost: :func:`_stage_dynamics` of u = u_hi p - |u_lo| m, with
    x = (q, qd, T) and w = (p, m)."""
    ca = casadi_module()
    x, w, par = ca.SX.sym("x", 7), ca.SX.sym("w", 6), ca.SX.sym("p", n_param(drive))
    hi, lo = par[26:29], par[29:32]
    u = tuple(hi[j] * w[j] - lo[j] * w[3 + j] for j in range(3))
    nxt = _stage_dynamics(x, u, par, drive)
    fuel = sum(hi[j] * w[j] + lo[j] * w[3 + j] for j in range(3))
    stage_cost = x[6] / N * (par[16] + fuel)
    return ca.Function("F", [x, w, par], [ca.vertcat(*nxt, x[6]), stage_cost])


def _torque_map(par):
    """A = [diag(u_hi), -diag(|u_lo|)], 3 x 6: u = A w, the (p, m) split's torque (the parameters' bounds)."""
    ca = casadi_module()
    return ca.horzcat(ca.diag(par[26:29]), -ca.diag(par[29:32]))


def _stage_columns(x):
    """The nodes x_k (7 x N) and the splits w_k (6 x N) of the NLP's variables [x_0, w_0, x_1, w_1, ..., x_N]."""
    ca = casadi_module()
    return (ca.horzcat(*[x[13 * k:13 * k + 7] for k in range(N)]),
            ca.horzcat(*[x[13 * k + 7:13 * k + 13] for k in range(N)]))


def _stage_hessian(drive: bool = False):
    """H_k(x_k, w_k, p, mu_k, lam_f): one stage's block of the Lagrangian's Hessian, lam_f c_k - mu_k' F(x_k, w_k).

    The dynamics see w = (p, m) only through u = A w, A = [diag(u_hi), -diag(|u_lo|)], so their Hessian is
    differentiated in (x, u), 10 directions, and mapped to (x, w) as B' H B with B = diag(I, A): the same matrix as
    differentiating in the 13 of (x, w), for 58 % of the work (380 against 650 us an evaluation, compiled). The
    cost is bilinear in T and w."""
    ca = casadi_module()
    x, w, u = ca.SX.sym("x", 7), ca.SX.sym("w", 6), ca.SX.sym("u", 3)
    par, mu, lam_f = ca.SX.sym("p", n_param(drive)), ca.SX.sym("mu", 7), ca.SX.sym("lam_f")
    nxt = ca.vertcat(*_stage_dynamics(x, tuple(u[j] for j in range(3)), par, drive))
    hess_y = ca.hessian(-ca.dot(mu[:6], nxt), ca.vertcat(x, u))[0]  # mu[6] multiplies T's copy: linear
    a = _torque_map(par)
    b = ca.diagcat(ca.SX.eye(7), a)
    h = ca.substitute(b.T @ hess_y @ b, u, a @ w)
    dc = lam_f / N * ca.vertcat(par[26:29], par[29:32])  # d2 c / dT dw
    h[6, 7:13] += dc.T
    h[7:13, 6] += dc
    return ca.Function("H", [x, w, par, mu, lam_f], [h])


def _stage_jacobian(drive: bool = False):
    """-dF/d(x_k, w_k)(x_k, w_k, p), 7 x 13: one stage's block of the gap constraints' Jacobian, differentiated in
    (x, u) and mapped to w through u = A w as :func:`_stage_hessian` does (180 against 290 us an evaluation of the
    whole Jacobian, compiled)."""
    ca = casadi_module()
    x, w, u, par = ca.SX.sym("x", 7), ca.SX.sym("w", 6), ca.SX.sym("u", 3), ca.SX.sym("p", n_param(drive))
    nxt = ca.vertcat(*_stage_dynamics(x, tuple(u[j] for j in range(3)), par, drive), x[6])
    a = _torque_map(par)
    jac_y = ca.jacobian(nxt, ca.vertcat(x, u))
    return ca.Function("J", [x, w, par], [-ca.substitute(ca.horzcat(jac_y[:, :7], jac_y[:, 7:] @ a), u, a @ w)])


def _jacobian_of_constraints(solver, drive: bool = False):
    """The NLP's ``nlp_jac_g`` assembled from :func:`_stage_jacobian`: row blocks [.. -dF/d(x_k, w_k), I ..] for
    the gaps and identities for the initial and final nodes, in the order of :func:`_nlp`'s g. The same inputs,
    outputs and sparsity as CasADi's own, the same values to rounding (``tests/unit/test_plan_hessian.py``)."""
    ca = casadi_module()
    own = solver.get_function("nlp_jac_g")
    n = 13 * N + 7
    x, par = ca.MX.sym("x", n), ca.MX.sym("p", n_param(drive))
    xs, ws = _stage_columns(x)
    blocks = ca.horzsplit(_stage_jacobian(drive).map(N)(xs, ws, par), 13)
    rows = []
    for k in range(N):
        rows.append(ca.horzcat(ca.MX(7, 13 * k), blocks[k], ca.MX.eye(7), ca.MX(7, n - 13 * k - 20)))
        if k == 0:
            rows.append(ca.horzcat(ca.MX.eye(6), ca.MX(6, n - 6)))
    rows.append(ca.horzcat(ca.MX(6, 13 * N), ca.MX.eye(6), ca.MX(6, 1)))
    jac = ca.project(ca.vertcat(*rows), own.sparsity_out(1))
    g = solver.get_function("nlp_g")(x, par)
    mine = ca.Function("nlp_jac_g", [x, par], [g, jac], own.name_in(), own.name_out())
    if mine.sparsity_out(1) != own.sparsity_out(1):
        raise AssertionError("the assembled Jacobian's sparsity is not CasADi's")
    return mine


def _hessian_of_lagrangian(solver, drive: bool = False):
    """The NLP's ``nlp_hess_l`` assembled from :func:`_stage_hessian` (block diagonal: the gap constraints are
    linear in x_{k+1}, the initial and final ones in their node): the same inputs, outputs and sparsity as CasADi's
    own ``solver.get_function("nlp_hess_l")``, and the same values to rounding (``tests/unit/test_plan_hessian.py``).
    """
    ca = casadi_module()
    own = solver.get_function("nlp_hess_l")
    x, par = ca.MX.sym("x", 13 * N + 7), ca.MX.sym("p", n_param(drive))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", own.size1_in(3))
    xs, ws = _stage_columns(x)
    # g: [x_1 - F(x_0) (7), x_0 - x0 (6), x_2 - F(x_1) (7), ...]: stage k's gap multipliers
    mus = ca.horzcat(lam_g[0:7], *[lam_g[13 + 7 * (k - 1):13 + 7 * k] for k in range(1, N)])
    blocks = ca.horzsplit(_stage_hessian(drive).map(N)(xs, ws, par, mus, lam_f), 13)
    hess = ca.project(ca.diagcat(*blocks, ca.MX(7, 7)), own.sparsity_out(1))
    grad = solver.get_function("nlp_grad")(x, par, lam_f, lam_g)[2]
    mine = ca.Function("nlp_hess_l", [x, par, lam_f, lam_g], [grad, hess], own.name_in(), own.name_out())
    if mine.sparsity_out(1) != own.sparsity_out(1) or mine.sparsity_out(0) != own.sparsity_out(0):
        raise AssertionError("the assembled Hessian's sparsity is not CasADi's")
    return mine


def _nlp(drive: bool = False):
    """The transcription as an NLP dict and the constraint count (all equalities)."""
    ca = casadi_module()

    F = _stage_function(drive)
    par = ca.MX.sym("p", n_param(drive))
    xs = [ca.MX.sym(f"x{k}", 7) for k in range(N + 1)]
    ws = [ca.MX.sym(f"w{k}", 6) for k in range(N)]
    var, g, cost = [], [], 0
    for k in range(N):
        var += [xs[k], ws[k]]
        nxt, c = F(xs[k], ws[k], par)
        g.append(xs[k + 1] - nxt)
        if k == 0:
            g.append(xs[0][:6] - par[17:23])
        cost += c
    var.append(xs[N])
    g.append(xs[N][:6] - ca.vertcat(par[23:26], 0, 0, 0))
    gg = ca.vertcat(*g)
    return {"x": ca.vertcat(*var), "f": cost, "g": gg, "p": par}, gg.numel()


COLD = {"fatrop.tol": 1e-5, "fatrop.mu_init": 1.0}  # a first plan from a rough start: 16 ms median, 22 worst
WARM = {"fatrop.tol": 1e-3, "fatrop.mu_init": 1e-4, "fatrop.bound_push": 1e-6, "fatrop.bound_frac": 1e-6}
# a re-plan from the shifted plan, which is close: a small barrier parameter (1e-7 missed 28 of 218 re-plans, 1e-4 5),
# the start kept at the shifted plan's active bounds (fatrop pushes it 1e-2 inside by default), and the tolerance of the
# plan a 20 ms period needs (1e-3: J within 0.15 % of 1e-5's on the paper's cases and 40 random moves, both ways).
# The three cut a re-plan's median from 12 iterations to 6 (benchmarks/bench_replan.py). The duals of the shifted plan
# would be the better warm start still, but this fatrop (CasADi 3.8) ignores lam_x0 and lam_g0.


def _options(n_g: int, max_iter: int, cold: bool = False) -> dict:
    """fatrop's options (measured on 16 random moves: a cold start wants a large initial barrier parameter)."""
    return {"structure_detection": "auto", "equality": [True] * n_g, "print_time": False, "expand": False,
            "fatrop.print_level": 0, "fatrop.max_iter": max_iter, **(COLD if cold else WARM)}


class Solver:
    """One NMTF+ problem solver with an iteration cap (the compiled library where there is one); ``cold``: tuned
    for starts far from the solution (the first plan), else for warm starts (re-plans).

    Raises LibraryRefused where CasADi cannot load the library, or the solver it makes of it does not take this
    problem's sizes (the message names the library, the CasADi that generated it and this one)."""

    def __init__(self, max_iter: int, library: Path | None, cold: bool = False, drive: bool = False) -> None:
        ca = casadi_module()
        n_g = 7 * N + 6 + 6
        self.compiled = library is not None
        self.library = library
        self.drive = drive  # the variant with friction and armature: solve() takes their values
        if library is not None:
            origin = f"generated by CasADi {built_with(library) or '(version not recorded)'}"
            try:
                self._solver = ca.nlpsol("nmtf_plus", "fatrop", str(library), _options(n_g, max_iter, cold))
            except RuntimeError as exc:
                lines = [line for line in str(exc).splitlines() if line.strip()]
                raise LibraryRefused(f"CasADi {ca.__version__} cannot load the compiled problem {library} "
                                     f"({origin}): {lines[-1] if lines else exc}") from exc
            sizes = (self._solver.size_in("x0"), self._solver.size_in("p"), self._solver.size_out("g"))
            if sizes != ((13 * N + 7, 1), (n_param(drive), 1), (n_g, 1)):
                raise LibraryRefused(f"the compiled problem {library} ({origin}) has x, p, g of shapes {sizes}, "
                                     f"not this problem's")
        else:
            nlp, n_g = _nlp(drive)
            self._solver = ca.nlpsol("nmtf_plus", "fatrop", nlp, dict(_options(n_g, max_iter, cold), expand=True))
        self.max_iter = max_iter
        self._bounds_of: dict[tuple[Vec3, Vec3], tuple[np.ndarray, np.ndarray]] = {}
        self.timings: list[tuple[int, float]] | None = None  # a benchmark sets a list: (iterations, s) per solve

    def solve(self, model: list[float], lam: float, x0: tuple[float, ...], q_f: Vec3, u_hi: Vec3, u_lo: Vec3,
              q_min: Vec3, q_max: Vec3, guess: tuple[float, list[float], list[float]], t0: float,
              drive: tuple[float, ...] = ()) -> tuple[Plan, bool]:
        """Solve from x0 (at absolute time t0) warm-started from ``guess`` = (T, node states, torques); ``drive``:
        the 9 values (viscous, Coulomb, armature per joint) of a drive-variant solver.

        Parameters
        ----------
        model : list of 16 float
            :func:`model_vector` of the arm model.
        lam : float
            lambda, N m.
        x0 : tuple of 6 float
            Start state (q, q'), rad and rad/s.
        q_f : tuple of 3 float
            Target angles, rad (reached at rest).
        u_hi, u_lo : tuple of 3 float
            Upper and lower torque bounds (u_lo < 0), N m.
        q_min, q_max : tuple of 3 float
            Joint ranges the nodes keep within, rad.
        guess : tuple
            (T in s, (N + 1) * 6 node states in rad and rad/s, N * 3 interval torques in N m).
        t0 : float
            Absolute time the plan starts at, s.
        drive : tuple of float
            Viscous (N m s/rad), Coulomb (N m) and armature (kg m^2) per joint: 9 values for a drive-variant
            solver, none otherwise.

        Returns
        -------
        plan : Plan
            Where the solver did not converge within its cap, its last iterate, not to be applied (a warm start
            for the next try).
        converged : bool
            The solver succeeded and every value is finite.

        Raises
        ------
        ValueError
            ``drive`` does not have the number of values this solver takes.
        """
        T, xg, ug = guess
        lo_abs = tuple(-v for v in u_lo)
        if len(drive) != (N_DRIVE if self.drive else 0):
            raise ValueError(f"this solver takes {N_DRIVE if self.drive else 0} drive values, got {len(drive)}")
        # the nodes [q, q', T, p, m] x N and [q, q', T]: arrays, as a re-plan's 0.6 ms of Python lists cost 0.1 here
        hi, lo = np.asarray(u_hi, dtype=float), np.asarray(lo_abs, dtype=float)
        w0 = np.empty(13 * N + 7)
        stages = w0[:13 * N].reshape(N, 13)
        stages[:, :6] = np.reshape(xg[:6 * N], (N, 6))
        stages[:, 6] = min(max(T, T_BOUNDS[0]), T_BOUNDS[1])
        u = np.reshape(ug, (N, 3))
        stages[:, 7:10] = np.clip(u / hi, 0.0, 1.0)
        stages[:, 10:13] = np.clip(-u / lo, 0.0, 1.0)
        w0[13 * N:13 * N + 6] = xg[6 * N:6 * N + 6]
        w0[13 * N + 6] = stages[0, 6]
        w0[:3] = np.clip(x0[:3], q_min, q_max)  # the initial node as measured (inside the joint ranges for the
        w0[3:6] = x0[3:6]  # interior point)
        lbw, ubw = self._bounds(q_min, q_max)
        par = [*model, lam, *x0, *q_f, *u_hi, *lo_abs, *drive]
        started = time.perf_counter()
        out = self._solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0, p=par)
        seconds = time.perf_counter() - started
        stats = self._solver.stats()
        iterations = int(stats.get("iter_count", self.max_iter))
        if self.timings is not None:
            self.timings.append((iterations, seconds))
        w = out["x"].full().ravel()
        stages = w[:13 * N].reshape(N, 13)
        pm = np.clip(stages[:, 7:13], 0.0, 1.0)  # the solver relaxes bounds by ~1e-8
        us = hi * pm[:, :3] - lo * pm[:, 3:]
        xs = np.concatenate((stages[:, :6].ravel(), w[13 * N:13 * N + 6]))
        mult = -out["lam_g"].full().ravel()  # g: [x_1 - F(x_0) (7), x_0 - x0 (6), x_2 - F(x_1) (7), ...]
        # dJ/dx0 = -(multiplier of x_0 = x0); dJ/dx_k = -(multiplier of x_k - F(x_{k-1}) = 0)
        gaps = np.concatenate((mult[:7], mult[13:13 + 7 * (N - 1)])).reshape(N, 7)
        costate = np.concatenate((mult[7:13], gaps[:, :6].ravel()))
        plan = Plan(t0, float(w[6]), tuple(xs.tolist()), tuple(us.ravel().tolist()), float(out["f"]), iterations,
                    tuple(costate.tolist()))
        return plan, bool(stats.get("success", False)) and bool(np.isfinite(w).all())

    def _bounds(self, q_min: Vec3, q_max: Vec3) -> tuple[np.ndarray, np.ndarray]:
        """The nodes' bounds for these joint ranges (the same for every solve of a run: kept)."""
        key = (tuple(q_min), tuple(q_max))
        if key not in self._bounds_of:
            lbw, ubw = np.zeros(13 * N + 7), np.ones(13 * N + 7)
            for lb, ub in ((lbw[:13 * N].reshape(N, 13), ubw[:13 * N].reshape(N, 13)), (lbw[13 * N:], ubw[13 * N:])):
                lb[..., :3], ub[..., :3] = q_min, q_max
                lb[..., 3:6], ub[..., 3:6] = -math.inf, math.inf
                lb[..., 6], ub[..., 6] = T_BOUNDS
            self._bounds_of = {key: (lbw, ubw)}
        return self._bounds_of[key]
