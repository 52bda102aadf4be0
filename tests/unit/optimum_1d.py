"""Test-only oracle: a numerical optimum of the 1-D minimum time-fuel problem.

Problem: ``x'' = alpha*u + beta`` with constant ``alpha > 0`` and drift ``beta``, bounds ``u_min < 0 < u_max``,
free final time ``T``; steer ``(z_p, z_v)`` to ``(0, 0)`` minimising ``J = int_0^T (lam + w*|u|) dt``.  ``w`` (the
fuel weight) is 1 for the cost stated in the paper and ``alpha`` for the cost the paper's printed law is
optimal for.

Nothing here uses a switching curve, a ``delta`` or any closed-form arc formula.  The method is:

1. **LP at fixed T.** ``N`` equal intervals, piecewise-constant ``u_k = up_k - um_k`` (``0 <= up_k <= u_max``,
   ``0 <= um_k <= -u_min``), *exact* discretisation of the double integrator under constant acceleration per
   interval, terminal state exactly zero (two linear equalities), minimise ``lam*T + w*h*sum(up_k + um_k)``
   with HiGHS.  This is a global optimum over piecewise-constant controls on that grid, hence an upper bound of
   the continuous-time optimum at that ``T``.
2. **Search over T.** Bisection on LP feasibility gives (about) the minimum time ``T_0``; the LP cost there
   gives a rigorous upper bound ``T_opt <= J(T_0)/lam``.  A scan of the bracket ``[T_0, J(T_0)/lam]`` (spacing
   geometric in ``T - T_0``) followed by a bounded Brent search around the best scan point finds the LP's
   optimal ``T``.
3. **Polish.** With grid-misaligned switching times the LP solution is bang-off-bang except in at most two
   intervals (a vertex of an LP with two equality rows).  Those intervals are split into the neighbouring
   bang/coast values and consecutive equal values are merged.  The arc *durations* of that sequence are then
   optimised in continuous time with free total time: Newton on the KKT system of ``min sum (lam + w|u_i|) d_i``
   subject to the exact terminal state (the position is quadratic in the durations, its Hessian is
   ``acc[min(i, j)]``), with a second-order check on the tangent space and SLSQP as a fallback start.  Arcs
   that are not needed (an LP artefact next to the target, or a zero-length arc on a switching curve) are
   removed greedily: each removal is re-polished and kept only if it is exactly feasible and cheaper.  The
   result is a feasible, exactly integrated arc plan whose cost is never above the LP's (checked).  In the
   tests the LP bound at N = 400 and N = 4000 (fixed at the polished T) converges to it (excess ~1e-5, then
   ~1e-7), and search grids N = 200 and N = 400 give the same polished optimum to 1e-9: the polished value is
   the optimum to well below 1e-5 relative.

``optimum(...)`` returns an :class:`Optimum` that unpacks as ``(J, T, arcs)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.optimize import linprog, minimize, minimize_scalar

__all__ = ["Optimum", "arc_cost", "integrate_arcs", "lp_fixed_time", "optimum"]


# --------------------------------------------------------------------------------------------------------------
# exact kinematics of an arc plan
# --------------------------------------------------------------------------------------------------------------
def integrate_arcs(z_p: float, z_v: float, alpha: float, beta: float, arcs) -> tuple[float, float]:
    """Exact end state of constant-``u`` arcs ``[(u, duration), ...]`` from ``(z_p, z_v)``."""
    p, v = float(z_p), float(z_v)
    for u, d in arcs:
        a = alpha * u + beta
        p += v * d + 0.5 * a * d * d
        v += a * d
    return p, v


def arc_cost(arcs, lam: float, fuel_weight: float = 1.0) -> float:
    """``int (lam + fuel_weight*|u|) dt`` of an arc plan."""
    return float(sum((lam + fuel_weight * abs(u)) * d for u, d in arcs))


# --------------------------------------------------------------------------------------------------------------
# 1. the LP at fixed final time
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _LP:
    T: float
    N: int
    cost: float  # lam*T + fuel (the LP optimum), inf when infeasible
    u: np.ndarray | None  # u_k per interval


def lp_fixed_time(z_p, z_v, alpha, beta, u_min, u_max, lam, T, N, fuel_weight=1.0) -> _LP:
    """Globally optimal piecewise-constant control on ``N`` equal intervals of ``[0, T]`` (HiGHS)."""
    T = float(T)
    if not T > 0.0:
        return _LP(T, N, math.inf, None)
    h = T / N
    a_ref = alpha * max(u_max, -u_min)
    # centre weights of each interval for the terminal position: int_{t_k}^{t_k+h} (T - t) dt = h*(T - t_k - h/2)
    c = 1.0 - (np.arange(N) + 0.5) / N
    # variables: x_k = up_k/u_max in [0, 1], y_k = um_k/(-u_min) in [0, 1]; u_k = u_max*x_k + u_min*y_k
    kx, ky = alpha * u_max / a_ref / N, alpha * u_min / a_ref / N
    a_eq = np.empty((2, 2 * N))
    a_eq[0, :N], a_eq[0, N:] = kx, ky
    a_eq[1, :N], a_eq[1, N:] = kx * c, ky * c
    b_eq = np.array(
        [
            (-z_v - beta * T) / (a_ref * T),
            (-z_p - z_v * T - 0.5 * beta * T * T) / (a_ref * T * T),
        ]
    )
    cost = np.concatenate([np.full(N, u_max), np.full(N, -u_min)]) / max(u_max, -u_min) / N
    res = linprog(
        cost,
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=(0.0, 1.0),
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status != 0:
        return _LP(T, N, math.inf, None)
    x, y = res.x[:N], res.x[N:]
    u = u_max * x + u_min * y
    fuel = fuel_weight * h * float(np.sum(u_max * x - u_min * y))
    return _LP(T, N, lam * T + fuel, u)


# --------------------------------------------------------------------------------------------------------------
# 2. search over the final time
# --------------------------------------------------------------------------------------------------------------
def _min_time(f_feasible, t_scale: float, rtol: float = 1e-2) -> float:
    """Smallest feasible T (to ``rtol``) by doubling + bisection on a monotone feasibility predicate."""
    hi = t_scale
    while not f_feasible(hi):
        hi *= 2.0
        if hi > 1e6 * t_scale:
            raise RuntimeError("no feasible final time found")
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if f_feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _search_T(z_p, z_v, alpha, beta, u_min, u_max, lam, w, N, n_scan=10):
    g_plus, g_minus = alpha * u_max + beta, alpha * u_min + beta
    if not (g_minus < 0.0 < g_plus):
        raise ValueError("uncontrollable: need alpha*u_min + beta < 0 < alpha*u_max + beta")
    a_lo = min(g_plus, -g_minus)
    t_scale = abs(z_v) / a_lo + 2.0 * math.sqrt(abs(z_p) / a_lo) + 1e-9

    cache: dict[float, _LP] = {}

    def lp(T):
        T = float(T)
        if T not in cache:
            cache[T] = lp_fixed_time(z_p, z_v, alpha, beta, u_min, u_max, lam, T, N, w)
        return cache[T]

    t0 = _min_time(lambda T: math.isfinite(lp(T).cost), t_scale)
    t_up = lp(t0).cost / lam  # J_opt <= J(t0)  and  J_opt >= lam*T_opt  =>  T_opt <= J(t0)/lam
    if t_up <= t0 * (1.0 + 1e-9):
        return lp(t0)
    ts = [t0, *(t0 + (t_up - t0) * np.geomspace(1e-4, 1.0, n_scan))]
    js = [lp(T).cost for T in ts]
    i = int(np.argmin(js))
    lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, len(ts) - 1)]
    res = minimize_scalar(
        lambda T: lp(T).cost if math.isfinite(lp(T).cost) else 1e300,
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-3 * hi},
    )
    best = min(cache.values(), key=lambda r: r.cost)
    if res.fun < best.cost:  # pragma: no cover - the cache holds res.x already
        best = lp(res.x)
    return best


# --------------------------------------------------------------------------------------------------------------
# 3. polish: arc structure from the LP, continuous-time optimisation of the durations
# --------------------------------------------------------------------------------------------------------------
def _lp_arcs(sol: _LP, u_min: float, u_max: float) -> list[tuple[float, float]]:
    """Bang/coast arc sequence read off an LP solution; fractional intervals are split between neighbours."""
    h = sol.T / sol.N
    tol = 1e-6 * max(u_max, -u_min)
    levels = (u_min, 0.0, u_max)
    cls = []
    for uk in sol.u:
        for lv in levels:
            if abs(uk - lv) <= tol:
                cls.append(lv)
                break
        else:
            cls.append(None)
    raw: list[tuple[float, float]] = []
    for k, (uk, ck) in enumerate(zip(sol.u, cls, strict=True)):
        if ck is not None:
            raw.append((ck, h))
            continue
        bang = u_max if uk > 0.0 else u_min
        theta = uk / bang  # share of the interval at the bound (same impulse and fuel)
        left = next((cls[j] for j in range(k - 1, -1, -1) if cls[j] is not None), None)
        pieces = [(bang, theta * h), (0.0, (1.0 - theta) * h)]
        if left is not None and left != bang:
            pieces.reverse()
        raw.extend(pieces)
    arcs: list[list[float]] = []
    for u, d in raw:
        if d <= 0.0:
            continue
        if arcs and arcs[-1][0] == u:
            arcs[-1][1] += d
        else:
            arcs.append([u, d])
    return [(u, d) for u, d in arcs]


def _polish_fixed(z_p, z_v, alpha, beta, lam, w, vals, d0):
    """Optimal durations (>= 0) of the arc sequence ``vals`` from the guess ``d0``; returns (durations, ok)."""
    vals = np.asarray(vals, dtype=float)
    d0 = np.asarray(d0, dtype=float)
    acc = alpha * vals + beta
    cw = lam + w * np.abs(vals)
    t_ref = float(d0.sum())
    p_ref = max(abs(z_p), abs(z_v) * t_ref, float(np.max(np.abs(acc))) * t_ref**2)
    v_ref = p_ref / t_ref

    def terminal(x):
        d = x * t_ref
        v_end = z_v + np.cumsum(acc * d)
        v_start = np.concatenate([[z_v], v_end[:-1]])
        p_end = z_p + float(np.sum(v_start * d + 0.5 * acc * d * d))
        return np.array([p_end / p_ref, v_end[-1] / v_ref])

    def terminal_jac(x):
        d = x * t_ref
        v_end = z_v + np.cumsum(acc * d)
        remaining = np.concatenate([np.cumsum(d[::-1])[::-1][1:], [0.0]])
        dp = v_end + acc * remaining
        return np.vstack([dp * t_ref / p_ref, acc * t_ref / v_ref])

    obj_scale = float(np.sum(cw * d0))

    def obj(x):
        return float(np.dot(cw, x)) * t_ref / obj_scale

    def obj_jac(x):
        return cw * t_ref / obj_scale

    def hess_p(x):  # Hessian of the scaled terminal position: d2 p / dd_i dd_j = acc[min(i, j)]
        idx = np.arange(len(x))
        return acc[np.minimum.outer(idx, idx)] * t_ref**2 / p_ref

    def gauss_newton(x):
        for _ in range(40):
            g = terminal(x)
            if np.max(np.abs(g)) < 1e-15:
                break
            x = x - np.linalg.lstsq(terminal_jac(x), g, rcond=None)[0]
        return x

    def kkt_newton(x):
        """Newton on the KKT system of min obj s.t. terminal = 0 (all arcs active); None if it fails."""
        grad = obj_jac(x)
        mu = np.linalg.lstsq(terminal_jac(x).T, -grad, rcond=None)[0]
        m = len(x)
        for _ in range(60):
            jac = terminal_jac(x)
            res = np.concatenate([grad + jac.T @ mu, terminal(x)])
            if np.max(np.abs(res)) < 1e-15:
                break
            kkt = np.zeros((m + 2, m + 2))
            kkt[:m, :m] = mu[0] * hess_p(x)
            kkt[:m, m:] = jac.T
            kkt[m:, :m] = jac
            step = np.linalg.lstsq(kkt, -res, rcond=None)[0]
            x, mu = x + step[:m], mu + step[m:]
            if not np.all(np.isfinite(x)) or np.min(x) < -0.5:
                return None
        if np.min(x) < 0.0 or np.max(np.abs(terminal(x))) > 1e-13:
            return None
        # second-order condition: the Lagrangian Hessian is positive semi-definite on the constraint tangent space
        jac = terminal_jac(x)
        _, sv, vt = np.linalg.svd(jac)
        rank = int(np.sum(sv > 1e-12 * sv[0]))
        z = vt[rank:].T
        if z.shape[1]:
            red = z.T @ (mu[0] * hess_p(x)) @ z
            if np.min(np.linalg.eigvalsh(0.5 * (red + red.T))) < -1e-9:
                return None
        return x

    x = d0 / t_ref
    if len(x) <= 2:
        x = gauss_newton(x)
    else:
        xk = kkt_newton(x)
        if xk is None:  # fall back to SLSQP for a start, then Newton again
            res = minimize(
                obj,
                x,
                jac=obj_jac,
                method="SLSQP",
                bounds=[(0.0, None)] * len(x),
                constraints=[{"type": "eq", "fun": terminal, "jac": terminal_jac}],
                options={"ftol": 1e-13, "maxiter": 200},
            )
            x = np.maximum(res.x, 0.0)
            active = x > 1e-12
            if active.all():
                xk = kkt_newton(x)
                x = gauss_newton(x) if xk is None else xk
            else:  # an arc vanished: the removal loop of _polish takes it out; here just meet the terminal state
                for _ in range(40):
                    g = terminal(x)
                    if np.max(np.abs(g)) < 1e-15:
                        break
                    x[active] = x[active] - np.linalg.lstsq(terminal_jac(x)[:, active], g, rcond=None)[0]
        else:
            x = xk
    ok = bool(np.all(np.isfinite(x)) and np.min(x) >= 0.0 and np.max(np.abs(terminal(x))) < 1e-13)
    return x * t_ref, ok


def _merge(vals, durs, t_ref):
    merged: list[list[float]] = []
    for u, d in zip(vals, durs, strict=True):
        if d <= 1e-13 * t_ref:
            continue
        if merged and merged[-1][0] == u:
            merged[-1][1] += d
        else:
            merged.append([float(u), float(d)])
    return [m[0] for m in merged], [m[1] for m in merged]


def _certificate(z_p, z_v, alpha, beta, lam, w, u_min, u_max, vals, durs):
    """First-order (needle-variation) optimality certificate of an arc plan; returns (margin, violation).

    With multipliers ``mu = (mu_p, mu_v)`` of the terminal state, replacing the control on ``[tau, tau + eps]``
    by ``u`` changes the Lagrangian by ``eps * ([w|u| + psi(tau) u] - [w|u_i| + psi(tau) u_i])`` with
    ``psi(tau) = alpha (mu_p (T - tau) + mu_v)``, and lengthening arc ``i`` by ``cw_i + mu . d(terminal)/d d_i``.
    A tiny LP looks for ``mu`` that makes every duration stationary and every needle variation non-negative
    (checked at the arc ends: the needle gain is concave in tau).  For the fixed-T problem, which is convex,
    such a ``mu`` proves global optimality at that T.  ``margin`` >= ~0 means certified; otherwise
    ``violation`` = (arc index, at its start?, better level) under the best ``mu``.
    """
    vals = np.asarray(vals, dtype=float)
    d = np.asarray(durs, dtype=float)
    acc = alpha * vals + beta
    cw = lam + w * np.abs(vals)
    T = float(d.sum())
    v_end = z_v + np.cumsum(acc * d)
    remaining = np.concatenate([np.cumsum(d[::-1])[::-1][1:], [0.0]])
    jp, jv = v_end + acc * remaining, acc  # d(p_end, v_end)/d d_i
    t_start = np.concatenate([[0.0], np.cumsum(d)[:-1]])
    scale = float(np.max(cw))
    levels = (u_min, 0.0, u_max)
    # variables (mu_p * T, mu_v, s): maximise s
    a_ub, b_ub, rows = [], [], []
    for i, ui in enumerate(vals):
        for at_start, tau in ((True, t_start[i]), (False, t_start[i] + d[i])):
            for u in levels:
                if u == ui:
                    continue
                # -( w(|u| - |ui|) + alpha (u - ui) (mu_p (T - tau) + mu_v) ) + s <= 0
                k = alpha * (u - ui)
                a_ub.append([-k * (T - tau) / T / scale, -k / scale, 1.0])
                b_ub.append(w * (abs(u) - abs(ui)) / scale)
                rows.append((i, at_start, u))
    a_eq = np.column_stack([jp / T / cw, jv / cw, np.zeros(len(vals))])
    b_eq = -np.ones(len(vals))
    res = linprog(
        [0.0, 0.0, -1.0],
        A_ub=np.array(a_ub),
        b_ub=np.array(b_ub),
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=[(None, None), (None, None), (None, 1.0)],
        method="highs",
    )
    if res.status != 0:  # stationarity itself cannot hold: fall back to least squares multipliers
        mu = np.linalg.lstsq(np.column_stack([jp / T, jv]), -cw, rcond=None)[0]
        slack = np.array(b_ub) - np.array(a_ub)[:, :2] @ mu
        k = int(np.argmin(slack))
        return float(min(slack[k], -1.0)), rows[k]
    slack = np.array(b_ub) - np.array(a_ub)[:, :2] @ res.x[:2]
    k = int(np.argmin(slack))
    return float(res.x[2]), rows[k]


def _polish(z_p, z_v, alpha, beta, lam, w, u_min, u_max, arcs0):
    """Continuous-time polish of the LP's arc sequence, greedy removal of arcs that are not needed, and
    insertion of an arc wherever the needle-variation certificate shows a gain.

    Every candidate is an exactly feasible plan; a candidate replaces the incumbent only if it is cheaper.
    Returns (arcs, certificate margin).
    """
    t_ref = sum(d for _, d in arcs0)
    vals, durs = [u for u, _ in arcs0], [d for _, d in arcs0]
    d, ok = _polish_fixed(z_p, z_v, alpha, beta, lam, w, vals, durs)
    if not ok:
        raise RuntimeError(f"polish failed on the LP arc sequence {arcs0}")
    vals, durs = _merge(vals, d, t_ref)

    def cost(vs, ds):
        return sum((lam + w * abs(u)) * di for u, di in zip(vs, ds, strict=True))

    def try_candidate(vs, ds):
        d2, ok2 = _polish_fixed(z_p, z_v, alpha, beta, lam, w, vs, ds)
        if not ok2:
            return None
        vs2, ds2 = _merge(vs, d2, t_ref)
        return (vs2, ds2) if cost(vs2, ds2) < cost(vals, durs) * (1.0 - 1e-15) else None

    def remove_arcs():
        nonlocal vals, durs
        improved = True
        while improved and len(vals) > 1:
            improved = False
            for i in sorted(range(len(vals)), key=lambda k: durs[k]):
                ds = durs[:i] + durs[i + 1 :]
                if not ds:
                    continue
                ds[min(i, len(ds) - 1)] += durs[i]  # keep the total time as a guess
                cand = try_candidate(vals[:i] + vals[i + 1 :], ds)
                if cand is not None:
                    vals, durs = cand
                    improved = True
                    break

    remove_arcs()
    margin, viol = _certificate(z_p, z_v, alpha, beta, lam, w, u_min, u_max, vals, durs)
    for _ in range(6):
        if margin > -1e-7:
            break
        i, at_start, u = viol
        eps = 1e-3 * t_ref
        pos = i if at_start else i + 1
        cand = None
        for e in (eps, 0.1 * eps, 10 * eps):
            vs = [*vals[:pos], u, *vals[pos:]]
            ds = [*durs[:pos], e, *durs[pos:]]
            cand = try_candidate(vs, ds)
            if cand is not None:
                break
        if cand is None:
            break
        vals, durs = cand
        remove_arcs()
        margin, viol = _certificate(z_p, z_v, alpha, beta, lam, w, u_min, u_max, vals, durs)
    if len(vals) == 1:
        # a single arc is the only feasible plan at its T (a time-optimal landing): the duration cannot be made
        # stationary with normal multipliers, so the certificate does not apply (the LP search over T decides)
        margin = math.nan
    return tuple((float(u), float(di)) for u, di in zip(vals, durs, strict=True)), margin


# --------------------------------------------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Optimum:
    """The optimum; unpacks as ``(J, T, arcs)``."""

    J: float  # optimal cost int (lam + fuel_weight*|u|) dt of the polished arc plan
    T: float  # optimal final time
    arcs: tuple[tuple[float, float], ...]  # (u, duration) of the polished plan
    J_lp: float = field(default=math.nan)  # LP optimum (upper bound) at the searched T on the N grid
    T_lp: float = field(default=math.nan)
    N: int = 0
    residual: float = field(default=math.nan)  # |terminal state| of the polished plan (rad, rad/s)
    certificate: float = field(default=math.nan)  # needle-variation margin (>= -1e-7: first-order optimal;
    # nan for a single-arc plan, where it does not apply)

    def __iter__(self):
        return iter((self.J, self.T, self.arcs))


@lru_cache(maxsize=4096)
def _optimum(z_p, z_v, alpha, beta, u_min, u_max, lam, w, N, polish):
    if alpha <= 0.0 or lam <= 0.0 or not (u_min < 0.0 < u_max):
        raise ValueError("need alpha > 0, lam > 0, u_min < 0 < u_max")
    if z_p == 0.0 and z_v == 0.0:
        return Optimum(0.0, 0.0, (), 0.0, 0.0, N, 0.0)
    sol = _search_T(z_p, z_v, alpha, beta, u_min, u_max, lam, w, N)
    if not polish:
        arcs = tuple(_lp_arcs(sol, u_min, u_max))
        pe, ve = integrate_arcs(z_p, z_v, alpha, beta, arcs)
        return Optimum(sol.cost, sol.T, arcs, sol.cost, sol.T, N, math.hypot(pe, ve))
    arcs, margin = _polish(z_p, z_v, alpha, beta, lam, w, u_min, u_max, _lp_arcs(sol, u_min, u_max))
    pe, ve = integrate_arcs(z_p, z_v, alpha, beta, arcs)
    J = arc_cost(arcs, lam, w)
    T = float(sum(d for _, d in arcs))
    scale = abs(z_p) + abs(z_v) * T
    if math.hypot(pe, ve * T) > 1e-9 * scale:
        raise RuntimeError(f"polish left a terminal residual ({pe:.3e}, {ve:.3e})")
    if sol.cost * (1.0 + 1e-9) < J:
        raise RuntimeError(f"polished cost {J!r} above the LP upper bound {sol.cost!r}")
    return Optimum(J, T, arcs, sol.cost, sol.T, N, math.hypot(pe, ve), margin)


def optimum(
    z_p: float,
    z_v: float,
    alpha: float,
    beta: float,
    u_min: float,
    u_max: float,
    lam: float,
    *,
    fuel_weight: float = 1.0,
    cost_lam: float | None = None,
    N: int = 200,
    polish: bool = True,
) -> Optimum:
    """Numerical optimum of ``min int_0^T (lam + fuel_weight*|u|) dt`` for ``x'' = alpha*u + beta`` to (0, 0).

    ``fuel_weight=1`` is the stated cost; ``fuel_weight=alpha`` is the "paper-literal" cost
    ``int (lam + alpha*|u|) dt``.  ``cost_lam``, when given, replaces ``lam`` as the weight of time.  ``N`` is
    the LP grid used for the search and the arc structure; ``polish=False`` returns the bare LP result (arcs
    read off the grid, cost = LP upper bound).  Returns an :class:`Optimum` that unpacks as ``(J, T, arcs)``.
    """
    lam_eff = float(lam if cost_lam is None else cost_lam)
    args = (float(z_p), float(z_v), float(alpha), float(beta), float(u_min), float(u_max), lam_eff,
            float(fuel_weight), int(N), bool(polish))
    return _remembered(args)


_SOURCE = Path(__file__).read_bytes()  # this file's own text: a change to the oracle is a new key


def _remembered(args: tuple) -> Optimum:
    """``_optimum(*args)``, kept on disk (``<cache>/oracle``, keyed by the arguments and this file's source): the
    oracle is a pure function of them and costs 0.1-0.5 s a call, while what it judges changes from run to run
    (a mutation check runs the same oracle cases against thousands of mutants of the law)."""
    import hashlib
    import json
    import os

    from nmtf_controller.library import cache_dir

    key = hashlib.sha256(_SOURCE + repr(args).encode()).hexdigest()[:32]
    path = cache_dir() / "oracle" / f"{key}.json"
    try:
        d = json.loads(path.read_text())
        return Optimum(**{**d, "arcs": tuple(tuple(a) for a in d["arcs"])})
    except (OSError, ValueError, TypeError, KeyError):
        pass
    o = _optimum(*args)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(o.__dict__))
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only cache only costs time
    return o
