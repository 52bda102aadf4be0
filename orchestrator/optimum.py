"""The true optimum of the coupled three-joint problem by direct transcription (CasADi + IPOPT).

Problem (the paper's, for the whole arm rather than one averaged joint at a time): from (q0, q0') at t = 0
reach exactly (qf, 0) at a free final time T, with u_min <= u <= u_max and the joint ranges respected,
minimising ``J = int_0^T (lam + sum_j |u_j|) dt``; ``lam=None`` gives the pure minimum-time problem
(minimise T). The arm is the plant as it really is (the scenario's payload).

Transcription (multiple shooting): T is a variable and h = T / N; the input is piecewise constant on the N
intervals, as a sampled controller's is, and |u| is made smooth by the split u = u_max (p - m) with
0 <= p, m <= 1 (fuel h sum u_max (p + m); at an optimum with lam > 0 never both positive). The state at every
node is a variable and the continuity constraints x_{k+1} = Phi(x_k, u_k, h) use ``dynamics.rk4_step`` itself,
``substeps`` RK4 steps per interval (ceil(h / 1 ms) at the warm start), evaluated on CasADi symbols through
``puma_plant.rebound`` (the same code objects as the plant's, so exact derivatives and no second implementation).
IPOPT (bundled with CasADi) solves it with its exact Hessian.

Warm start: the NMTF closed loop's trajectory to rest, resampled onto the grid (states at the nodes, the
mean torque over each interval). The minimum-time problem starts from the time-fuel optimum on the same grid.
Evidence that it is the optimum and not an artefact (reported by ``nmtf bench``): IPOPT's status, the same
problem on grids N and 2N (both warm-started from NMTF), a second start far from NMTF (the global-bound
trapezoid's inverse-dynamics torques) at N, and the optimal input replayed open loop on our plant
(``dynamics.integrate`` with the plant's 1 ms maximum step, and with 10 us steps) reaching the target.
It is a local method: agreement of the starts is evidence, not a proof, of a global optimum.

A plant with real drives (``Problem.drive``: friction and motor inertia) is transcribed with
``puma_plant.drive.smooth_rk4_step``, the same rigid-link code (``mass_and_bias`` re-bound) with the armature on
D's diagonal, viscous friction, and the Coulomb sign smoothed to tanh(q' / 0.01 rad/s), since the plant's
stick-slip switching has no derivatives. Above 0.01 rad/s, the speed under which the metrics call a joint at rest,
that is the plant's slipping motion; below it the Coulomb torque fades to 0, so the optimum is, if anything,
slightly optimistic. The actuator lag (1 ms in ``puma560_like``) is not modelled: it delays every torque by about
a millisecond, which costs about lambda x 1 ms. The replay runs on the plant's own stick-slip drive.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from puma_plant import actuator, dynamics, time_grid
from puma_plant import drive as drives
from puma_plant.params import IDEAL, Drive, Puma600
from puma_plant.rebound import casadi_dynamics

Vec3 = tuple[float, float, float]
PLANT_MAX_STEP = 1e-3  # s, the plant FMU's default integrator step (and run_inprocess's)
FINE_STEP = 1e-5  # s, the replay that stands for the continuous-time plant
IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10,
                 "ipopt.max_iter": 3000, "ipopt.bound_relax_factor": 0.0}  # torques never past the bounds


@dataclass(frozen=True)
class Problem:
    arm: Puma600
    q0: Vec3
    qf: Vec3
    lam: float | None  # None: minimum time
    qd0: Vec3 = (0.0, 0.0, 0.0)
    drive: Drive = IDEAL  # the plant's friction and armature (its lag and encoders are not modelled)


@dataclass(frozen=True)
class Guess:
    """Initial values: T (s), node states (N + 1, 6), interval torques (N, 3), N.m."""

    T: float
    x: np.ndarray
    u: np.ndarray


@dataclass(frozen=True)
class Solution:
    problem: Problem
    N: int
    substeps: int
    T: float
    objective: float  # the NLP's objective: J (N m s), or T (s) for minimum time
    x: np.ndarray  # (N + 1, 6) node states
    u: np.ndarray  # (N, 3) torques, N m
    status: str
    success: bool
    iterations: int
    seconds: float

    @property
    def h(self) -> float:
        return self.T / self.N

    def cost(self, lam: float) -> float:
        """int (lam + sum |u|) dt of this input over [0, T]."""
        return lam * self.T + self.h * float(np.abs(self.u).sum())


def guess_from_samples(t: np.ndarray, q: np.ndarray, qd: np.ndarray, u: np.ndarray, T: float, N: int) -> Guess:
    """Resample a recorded trajectory (u held over [t_k, t_k+1]) on [0, T] onto N intervals."""
    nodes = np.linspace(0.0, T, N + 1)
    x = np.column_stack([np.interp(nodes, t, s[:, j]) for s in (q, qd) for j in range(3)])
    uu = np.zeros((N, 3))
    fine = np.linspace(0.0, T, 20 * N + 1)
    held = u[np.clip(np.searchsorted(t, fine, side="right") - 1, 0, len(t) - 1)]
    for k in range(N):
        uu[k] = held[20 * k:20 * (k + 1)].mean(axis=0)
    return Guess(float(T), x, uu)


def guess_from_solution(sol: Solution) -> Guess:
    return Guess(sol.T, sol.x.copy(), sol.u.copy())


def _transcription(problem: Problem, N: int, substeps: int):
    import casadi as ca  # here: the optimal extra, needed to solve, not to import this module

    sym = casadi_dynamics()
    model = dynamics.ArmModel.from_params(problem.arm)
    u_max = np.array(problem.arm.u_max)
    xs, us, hs = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("h")
    x_next = tuple(xs[i] for i in range(6))
    tau = tuple(us[i] for i in range(3))
    for _ in range(substeps):
        if problem.drive.rigid:
            x_next = sym.rk4_step(model, x_next, tau, hs / substeps)
        else:
            x_next = drives.smooth_rk4_step(model, problem.drive, x_next, tau, hs / substeps, ca.tanh,
                                            sym.mass_and_bias)
    phi = ca.Function("phi", [xs, us, hs], [ca.vertcat(*x_next)])
    # the interval map is one SX function, called N times from an MX graph: the NLP's derivatives (exact
    # Hessian included) are built once for one interval instead of N times
    T = ca.MX.sym("T")
    X = ca.MX.sym("X", 6, N + 1)
    P = ca.MX.sym("P", 3, N)
    M = ca.MX.sym("M", 3, N)
    scale = ca.DM(u_max)
    U = (P - M) * ca.repmat(scale, 1, N)
    ends = phi.map(N)(X[:, :-1], U, ca.repmat(T / N, 1, N))
    g = ca.vec(ends - X[:, 1:])
    fuel = (T / N) * ca.sum1(ca.vec(ca.repmat(scale, 1, N) * (P + M)))
    f = T if problem.lam is None else problem.lam * T + fuel
    w = ca.vertcat(T, ca.vec(X), ca.vec(P), ca.vec(M))
    solver = ca.nlpsol("opt", "ipopt", {"x": w, "f": f, "g": g}, IPOPT_OPTIONS)
    lbx = np.full((6, N + 1), -np.inf)
    ubx = np.full((6, N + 1), np.inf)
    lbx[:3], ubx[:3] = np.array(problem.arm.q_min)[:, None], np.array(problem.arm.q_max)[:, None]
    lbx[:, 0] = ubx[:, 0] = [*problem.q0, *problem.qd0]
    lbx[:, -1] = ubx[:, -1] = [*problem.qf, 0.0, 0.0, 0.0]
    lbw = np.concatenate([[1e-3], lbx.ravel(order="F"), np.zeros(6 * N)])
    ubw = np.concatenate([[10.0], ubx.ravel(order="F"), np.ones(6 * N)])
    return solver, lbw, ubw, u_max


def solve(problem: Problem, N: int, guess: Guess, substeps: int | None = None) -> Solution:
    """Solve the transcription on N intervals from ``guess`` (resampled if its grid differs)."""
    if guess.u.shape[0] != N:
        t = np.linspace(0.0, guess.T, guess.u.shape[0] + 1)
        guess = guess_from_samples(t, guess.x[:, :3], guess.x[:, 3:], np.vstack([guess.u, guess.u[-1:]]),
                                   guess.T, N)
    if substeps is None:
        substeps = time_grid.substeps(guess.T / N, PLANT_MAX_STEP)
    started = time.perf_counter()
    solver, lbw, ubw, u_max = _transcription(problem, N, substeps)
    scaled = np.clip(guess.u / u_max, -1.0, 1.0)
    w0 = np.concatenate([[guess.T], guess.x.T.ravel(order="F"), np.maximum(scaled, 0.0).T.ravel(order="F"),
                         np.maximum(-scaled, 0.0).T.ravel(order="F")])
    w0 = np.clip(w0, lbw, ubw)
    out = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    w = np.array(out["x"]).ravel()
    T = float(w[0])
    x = w[1:1 + 6 * (N + 1)].reshape((N + 1, 6))
    pm = w[1 + 6 * (N + 1):]
    p, m = pm[:3 * N].reshape((N, 3)), pm[3 * N:].reshape((N, 3))
    return Solution(problem, N, substeps, T, float(out["f"]), x, (p - m) * u_max, str(stats["return_status"]),
                    bool(stats["success"]), int(stats["iter_count"]), time.perf_counter() - started)


@dataclass(frozen=True)
class Replay:
    """The optimal input run open loop on the plant, recorded at every RK4 step, then held at g(qf)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    end_error_deg: float  # max |q(T) - qf| over the joints
    end_speed_deg_s: float  # max |q'(T)|


def replay(sol: Solution, max_step: float = PLANT_MAX_STEP, hold: float = 0.2, hold_step: float = 1e-3) -> Replay:
    """Apply the optimum's piecewise-constant torques to the plant (``dynamics.integrate``'s RK4 steps).

    Each interval of length h is cut into ceil(h / max_step) equal RK4 steps, exactly as ``dynamics.integrate``
    does, and every step is recorded (so the metrics see the motion inside the intervals). Then the holding
    torque g(qf) is applied for ``hold`` s.
    """
    p = sol.problem
    model = dynamics.ArmModel.from_params(p.arm)
    n_sub = time_grid.substeps(sol.h, max_step)
    dt = sol.h / n_sub
    x = (*p.q0, *p.qd0)
    u_a = tuple(float(v) for v in sol.u[0])  # the lag's state (a drive with a lag starts from the first torque)
    ts, xs, us = [], [], []
    for k in range(sol.N):
        uk = tuple(float(v) for v in sol.u[k])
        for i in range(n_sub):
            ts.append((k * n_sub + i) * dt)
            xs.append(x)
            us.append(uk)
            x, u_a = actuator.advance(model, x, uk, 0.0, dt, dt, drive=p.drive, u_a=u_a)
    err = max(abs(x[j] - p.qf[j]) for j in range(3))
    speed = max(abs(v) for v in x[3:])
    g_f = dynamics.gravity(model, p.qf)
    for i in range(round(hold / hold_step) + 1):
        ts.append(sol.T + i * hold_step)
        xs.append(x)
        us.append(g_f)
        x, u_a = actuator.advance(model, x, g_f, 0.0, hold_step, max_step, drive=p.drive, u_a=u_a)
    xa = np.array(xs)
    return Replay(np.array(ts), xa[:, :3], xa[:, 3:], np.array(us), math.degrees(err), math.degrees(speed))


@dataclass(frozen=True)
class Hindsight:
    """The honest reference for a causal controller hit by a disturbance it was not told of: the cost its run
    incurred until the disturbance ended, plus the coupled optimum from the state the run was in at that
    instant (free T, the joint ranges, the same bounds)."""

    t: float  # s, when the disturbance ended (a sample instant of the run)
    incurred: float  # N m s, int (lam + sum |u|) dt of the run over [0, t)
    J_rest: float  # N m s, the optimum from the run's state at t
    T_rest: float  # s, its duration
    success: bool

    @property
    def J(self) -> float:
        return self.incurred + self.J_rest

    @property
    def T(self) -> float:
        return self.t + self.T_rest


def hindsight(arm: Puma600, qf: Vec3, lam: float, t: np.ndarray, q: np.ndarray, qd: np.ndarray, u: np.ndarray,
              t_end: float, N: int, t_rest: float = math.nan, drive: Drive = IDEAL) -> Hindsight:
    """:class:`Hindsight` of a run recorded at t (u held over [t_k, t_k+1]) whose disturbance ended at ``t_end``.

    The optimum from the run's state at the first sample at or after t_end is warm-started from the run's own
    remainder (to ``t_rest``, its time to rest, where finite) on N intervals and refined on 2 N.
    """
    k = int(np.searchsorted(t, t_end - 1e-9))
    dt = float(t[1] - t[0])
    incurred = float(dt * (lam * k + np.abs(u[:k]).sum()))
    x0 = (*map(float, q[k]), *map(float, qd[k]))
    end = t_rest if math.isfinite(t_rest) and t_rest > t[k] + 10 * dt else float(t[-1])
    problem = Problem(arm, x0[:3], qf, lam, x0[3:], drive)
    rest_t = t[k:] - t[k]
    coarse = solve(problem, N, guess_from_samples(rest_t, q[k:], qd[k:], u[k:], end - float(t[k]), N))
    fine = solve(problem, 2 * N, guess_from_solution(coarse) if coarse.success else
                 guess_from_samples(rest_t, q[k:], qd[k:], u[k:], end - float(t[k]), 2 * N))
    best = fine if fine.success or not coarse.success else coarse
    return Hindsight(float(t[k]), incurred, best.cost(lam), best.T, bool(best.success))
