"""The closed-form minimum time-fuel law (``nmtf_controller.switching``) against an independent numerical optimum.

The oracle (``optimum_1d``) is an LP over piecewise-constant controls with exact double-integrator kinematics,
searched over the free final time and polished in continuous time; it uses no switching curve.  The first block
of tests establishes the oracle on its own (textbook beta = 0 results, convergence in the grid size); the rest
compares the lead's law with it, table-driven over cases A, B, C (symmetric and asymmetric bounds, beta = 0),
and initial states in every quadrant, on and next to the switching curves, at rest and moving away.

Units: alpha rad/s^2 per N m, beta rad/s^2, u and lam N m, z_p rad, z_v rad/s.

The curve formulas used below only *place* test states on or next to the switching curves; they come from a
Pontryagin derivation done for this file (u_max -> 0 switch at z_p = delta- z_v^2/(2 g-), u_min -> 0 at
delta+ z_v^2/(2 g+), delta-+ = 1 -+ 4 L alpha u_-+ / (L -+ beta)^2, L = alpha*lam), never to judge a result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from nmtf_controller.switching import JointProblem, _canon, case, control, plan, sampled_control
from optimum_1d import arc_cost, integrate_arcs, lp_fixed_time, optimum

# --------------------------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Prob:
    name: str
    alpha: float
    beta: float
    u_min: float
    u_max: float
    lam: float
    expected_case: str  # for the stated cost: A |beta| < alpha lam, B beta > alpha lam, C -beta > alpha lam

    def joint(self, variant: str = "stated") -> JointProblem:
        return JointProblem(self.alpha, self.beta, self.u_min, self.u_max, self.lam, variant)

    @property
    def g_plus(self) -> float:
        return self.alpha * self.u_max + self.beta

    @property
    def g_minus(self) -> float:
        return self.alpha * self.u_min + self.beta


PROBLEMS = [
    Prob("A_sym", 0.5, 20.0, -300.0, 300.0, 100.0, "A"),  # L = 50
    Prob("A_asym", 1.0, -10.0, -150.0, 400.0, 30.0, "A"),  # L = 30
    Prob("A_beta0", 2.0, 0.0, -300.0, 300.0, 10.0, "A"),  # L = 20, the textbook problem
    Prob("A_timeopt", 0.1, 5.0, -300.0, 300.0, 1000.0, "A"),  # L = 100, close to time-optimal
    Prob("B_sym", 0.5, 120.0, -300.0, 300.0, 100.0, "B"),  # L = 50, g- = -30
    Prob("B_asym", 1.0, 100.0, -150.0, 400.0, 30.0, "B"),  # L = 30, g- = -50
    Prob("B_weak", 1.0, 130.0, -150.0, 400.0, 20.0, "B"),  # the weak side opposes the drift: g- = -20
    Prob("B_lowalpha", 0.1, 20.0, -300.0, 300.0, 100.0, "B"),  # L = 10 (stated), but lam = 100 > beta (paper)
    Prob("C_sym", 0.5, -120.0, -300.0, 300.0, 100.0, "C"),
    Prob("C_asym", 1.0, -100.0, -150.0, 400.0, 30.0, "C"),  # g+ = 300, g- = -250
    Prob("C_strong", 1.5, -140.0, -150.0, 400.0, 50.0, "C"),  # L = 75
]
PROB = {p.name: p for p in PROBLEMS}

V0 = 3.0  # rad/s: speed at which states are put on the curves


def _delta_minus(p: Prob) -> float:
    lam_t = p.alpha * p.lam
    return 1.0 - 4.0 * lam_t * p.alpha * p.u_min / (lam_t - p.beta) ** 2


def _delta_plus(p: Prob) -> float:
    lam_t = p.alpha * p.lam
    return 1.0 + 4.0 * lam_t * p.alpha * p.u_max / (lam_t + p.beta) ** 2


def _curve_states(p: Prob) -> list[tuple[str, float, float]]:
    """States on and 2 % either side of the switching curves of problem p."""
    v = V0
    on: list[tuple[str, float, float]] = [
        ("land+", v * v / (2 * p.g_plus), -v),  # final u_max arc into the target
        ("land-", v * v / (2 * p.g_minus), v),  # final u_min arc into the target
    ]
    if p.expected_case == "A":
        on += [
            ("dplus", _delta_plus(p) * v * v / (2 * p.g_plus), -v),  # u_min -> coast
            ("dminus", _delta_minus(p) * v * v / (2 * p.g_minus), v),  # u_max -> coast
        ]
    elif p.expected_case == "B":
        on += [
            ("drift", v * v / (2 * p.beta), -v),  # coast on the drift into the target
            ("dminus", _delta_minus(p) * v * v / (2 * p.g_minus), -v),  # u_max -> coast (v < 0 in case B)
        ]
    else:
        on += [
            ("drift", v * v / (2 * p.beta), v),
            ("dplus", _delta_plus(p) * v * v / (2 * p.g_plus), v),  # u_min -> coast (v > 0 in case C)
        ]
    out = []
    for name, zp, zv in on:
        out.append((f"on_{name}", zp, zv))
        out.append((f"in_{name}", zp * 0.98, zv))
        if not name.startswith("land"):
            out.append((f"out_{name}", zp * 1.02, zv))
    return out


GENERIC = [
    ("rest+", 1.0, 0.0),
    ("rest-", -1.0, 0.0),
    ("toward+", 1.0, -3.0),
    ("toward-", -1.0, 3.0),
    ("away+", 0.8, 2.0),
    ("away-", -0.8, -2.0),
    ("vel+", 0.0, 4.0),
    ("overshoot+", 0.1, -6.0),
    ("overshoot-", -0.1, 6.0),
    ("small", 0.02, 0.1),
]


def _cases():
    for p in PROBLEMS:
        for sname, zp, zv in [*GENERIC, *_curve_states(p)]:
            yield pytest.param(p.name, zp, zv, id=f"{p.name}-{sname}")


CASES = list(_cases())


def _oracle(p: Prob, zp: float, zv: float, fuel_weight: float = 1.0):
    return optimum(zp, zv, p.alpha, p.beta, p.u_min, p.u_max, p.lam, fuel_weight=fuel_weight)


def _rel(a: float, b: float) -> float:
    return (a - b) / abs(b)


# --------------------------------------------------------------------------------------------------------------
# the oracle on its own
# --------------------------------------------------------------------------------------------------------------


def _textbook_rest_to_rest(D: float, alpha: float, u_bar: float, lam: float):
    """beta = 0, |u| <= u_bar, from rest at D: bang (t1), coast (tc), bang (t1) (derived by hand).

    Costate p2 linear, switches at alpha p2 = +-1, H = 0: the coast starts at v1 = -L tc / 2 with L = alpha lam,
    i.e. tc = 2 a t1 / L with a = alpha u_bar; the distance a t1^2 + a t1 tc = |D| fixes t1.
    """
    a, L = alpha * u_bar, alpha * lam
    t1 = math.sqrt(abs(D) / (a * (1.0 + 2.0 * a / L)))
    tc = 2.0 * a * t1 / L
    return lam * (2 * t1 + tc) + 2 * u_bar * t1, 2 * t1 + tc, t1, tc


@pytest.mark.parametrize(
    ("D", "alpha", "u_bar", "lam"),
    [(1.3, 0.7, 300.0, 37.0), (-0.8, 1.9, 300.0, 1000.0), (2.0, 0.13, 300.0, 10.0), (0.5, 2.0, 150.0, 10.0)],
)
def test_oracle_textbook_beta0(D, alpha, u_bar, lam):
    J, T, t1, tc = _textbook_rest_to_rest(D, alpha, u_bar, lam)
    o = optimum(D, 0.0, alpha, 0.0, -u_bar, u_bar, lam)
    assert abs(_rel(o.J, J)) < 1e-9
    assert abs(_rel(o.T, T)) < 1e-7
    assert [u for u, _ in o.arcs] == ([-u_bar, 0.0, u_bar] if D > 0 else [u_bar, 0.0, -u_bar])
    assert np.allclose([d for _, d in o.arcs], [t1, tc, t1], rtol=1e-7)
    # the known coast ratio tc / t1 = 2 alpha u_bar / (alpha lam) = 2 u_bar / lam
    assert abs(o.arcs[1][1] / o.arcs[0][1] - 2.0 * u_bar / lam) < 1e-6 * u_bar / lam


def test_oracle_api():
    """Unpacks as (J, T, arcs); cost_lam replaces lam; polish=False gives the bare LP (an upper bound)."""
    j_opt, t_opt, arcs = optimum(1.0, 0.0, 0.5, 20.0, -300.0, 300.0, 100.0)
    assert j_opt == pytest.approx(arc_cost(arcs, 100.0))
    assert t_opt == pytest.approx(sum(d for _, d in arcs))
    assert j_opt == optimum(1.0, 0.0, 0.5, 20.0, -300.0, 300.0, 1.0, cost_lam=100.0).J
    j_lp = optimum(1.0, 0.0, 0.5, 20.0, -300.0, 300.0, 100.0, polish=False).J
    assert j_lp >= j_opt * (1 - 1e-12)
    assert j_lp == pytest.approx(j_opt, rel=1e-4)
    # the paper cost weighs fuel by alpha: same problem, cheaper fuel, longer bangs and a shorter coast
    j_paper, _, arcs_p = optimum(1.0, 0.0, 0.5, 20.0, -300.0, 300.0, 100.0, fuel_weight=0.5)
    assert j_paper == pytest.approx(arc_cost(arcs_p, 100.0, 0.5))
    assert j_paper < j_opt
    assert arcs_p[1][1] < arcs[1][1]


def test_oracle_time_optimal_limit():
    """lam -> infinity: the final time tends to the bang-bang minimum time 2 sqrt(D / a)."""
    D, alpha, u_bar = 1.0, 0.5, 300.0
    t_min = 2.0 * math.sqrt(D / (alpha * u_bar))
    for lam, tol in [(1e4, 2e-3), (1e6, 2e-5), (1e8, 2e-7)]:
        o = optimum(D, 0.0, alpha, 0.0, -u_bar, u_bar, lam)
        assert 0.0 <= _rel(o.T, t_min) < tol


@pytest.mark.parametrize(
    ("name", "zp", "zv"),
    [("A_sym", 1.0, 0.0), ("A_asym", -0.8, -2.0), ("B_sym", -1.0, 3.0), ("B_weak", 0.8, 2.0), ("C_asym", 0.1, -6.0)],
)
def test_oracle_convergence(name, zp, zv, record_property):
    """The LP bound converges to the polished optimum as N grows, and two LP resolutions give the same optimum."""
    p = PROB[name]
    o200 = _oracle(p, zp, zv)
    o400 = optimum(zp, zv, p.alpha, p.beta, p.u_min, p.u_max, p.lam, N=400)
    assert abs(_rel(o400.J, o200.J)) < 1e-9  # search grid N = 200 vs 400: same polished optimum
    assert abs(_rel(o400.T, o200.T)) < 1e-6
    gaps = []
    for n in (400, 4000):
        lp = lp_fixed_time(zp, zv, p.alpha, p.beta, p.u_min, p.u_max, p.lam, o200.T, n)
        gaps.append(_rel(lp.cost, o200.J))
    record_property("lp_gap_N400_N4000", gaps)
    # the LP is an upper bound (to solver tolerance), its excess shrinks at least ~ 1/N, and at N = 4000 it is
    # already below 1e-5: the polished value is the optimum to well below 1e-5 relative
    assert gaps[0] > -1e-9 and gaps[1] > -1e-9
    assert gaps[1] < 1e-5
    assert gaps[1] < 0.2 * gaps[0] + 1e-9
    # and no final time does better on a fine LP grid than the polished plan
    for f in (0.9, 0.97, 1.03, 1.1):
        lp = lp_fixed_time(zp, zv, p.alpha, p.beta, p.u_min, p.u_max, p.lam, o200.T * f, 1000)
        assert lp.cost > o200.J * (1 - 1e-9)


def test_problem_table_is_well_posed():
    for p in PROBLEMS:
        assert p.g_minus < 0.0 < p.g_plus, p.name
        lam_t = p.alpha * p.lam
        exp = "A" if abs(p.beta) < lam_t else "B" if p.beta > lam_t else "C"
        assert exp == p.expected_case, p.name


# --------------------------------------------------------------------------------------------------------------
# the lead's law
# --------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [p.name for p in PROBLEMS])
def test_case_classification(name):
    """The case the plot titles name is the one the law runs: canonical drift wins exactly in cases B and C."""
    p = PROB[name]
    assert case(p.joint()) == p.expected_case
    canon = _canon(p.joint())
    assert canon.drift_wins == (p.expected_case != "A") and (p.expected_case != "C" or canon.sign == -1.0)


@pytest.mark.parametrize(("name", "zp", "zv"), CASES)
def test_plan_cost_is_optimal(name, zp, zv, record_property):
    """(a) the stated-variant plan's cost equals the numerical optimum of int (lam + |u|) dt to 1e-4."""
    p = PROB[name]
    pl = plan(zp, zv, p.joint())
    o = _oracle(p, zp, zv)
    gap = _rel(pl.cost, o.J)
    record_property("rel_gap", gap)
    assert len(o.arcs) == 1 or o.certificate > -1e-7, f"oracle not first-order optimal ({o.certificate:.2e})"
    assert gap > -1e-8, f"plan beats the oracle: {pl.cost!r} < {o.J!r} (oracle arcs {o.arcs})"
    assert gap < 1e-4, f"plan {pl.arcs} cost {pl.cost!r}, optimum {o.J!r} with arcs {o.arcs}"


# edges: beta = +-alpha lam exactly (the case boundaries) and a drift that almost beats one bound
EDGE = [
    Prob("AB_edge", 1.0, 30.0, -150.0, 400.0, 30.0, "A|B"),
    Prob("AC_edge", 1.0, -30.0, -150.0, 400.0, 30.0, "A|C"),
    Prob("C_weakplus", 1.0, -399.0, -150.0, 400.0, 20.0, "C"),  # g+ = 1 rad/s^2: a 6 ms arc in a 1.7 s plan
    Prob("B_weakminus", 1.0, 149.0, -150.0, 400.0, 20.0, "B"),  # g- = -1 rad/s^2
]


def _edge_cases():
    rng = np.random.default_rng(20240611)
    for p in EDGE:
        for k in range(8):
            zp, zv = float(rng.uniform(-2.0, 2.0)), float(rng.uniform(-6.0, 6.0))
            yield pytest.param(p, zp, zv, id=f"{p.name}-{k}")


@pytest.mark.parametrize(("p", "zp", "zv"), list(_edge_cases()))
def test_plan_cost_is_optimal_at_the_edges(p, zp, zv, record_property):
    """(a) and (b) on the case boundaries and with nearly lost authority (random states, fixed seed)."""
    assert case(p.joint()) in p.expected_case.split("|")
    pl = plan(zp, zv, p.joint())
    o = _oracle(p, zp, zv)
    gap = _rel(pl.cost, o.J)
    record_property("rel_gap", gap)
    assert len(o.arcs) == 1 or o.certificate > -1e-7
    assert -1e-8 < gap < 1e-4, f"plan {pl.arcs} cost {pl.cost!r}, optimum {o.J!r} with arcs {o.arcs}"
    pe, ve = integrate_arcs(zp, zv, p.alpha, p.beta, [(a.u, a.duration) for a in pl.arcs])
    assert abs(pe) < 1e-9 and abs(ve) < 1e-9


@pytest.mark.parametrize(("name", "zp", "zv"), CASES)
@pytest.mark.parametrize("variant", ["stated", "paper"])
def test_plan_is_consistent(name, zp, zv, variant):
    """(b) the arcs land exactly on the target, their stated cost and duration are the plan's."""
    p = PROB[name]
    pl = plan(zp, zv, p.joint(variant))
    arcs = [(a.u, a.duration) for a in pl.arcs]
    assert arcs, "empty plan away from the target"
    assert all(u in (p.u_min, 0.0, p.u_max) for u, _ in arcs)
    assert all(d > 0.0 for _, d in arcs)
    pe, ve = integrate_arcs(zp, zv, p.alpha, p.beta, arcs)
    assert abs(pe) < 1e-9 and abs(ve) < 1e-9, (pe, ve)
    assert pl.cost == pytest.approx(arc_cost(arcs, p.lam), rel=1e-12)
    assert pl.final_time == pytest.approx(sum(d for _, d in arcs), rel=1e-12)


@pytest.mark.parametrize(("name", "zp", "zv"), [c for c in CASES if "-on_" not in c.id])
def test_feedback_matches_first_arc(name, zp, zv):
    """control() at the initial state is the plan's first torque (off the curves, where both are unambiguous)."""
    p = PROB[name]
    jp = p.joint()
    assert control(zp, zv, jp) == plan(zp, zv, jp).arcs[0].u


@pytest.mark.parametrize("name", [p.name for p in PROBLEMS if p.expected_case in ("B", "C")])
def test_feedback_coasts_exactly_on_the_drift_curve(name):
    """Cases B and C: a state exactly on the drift curve z_p = z_v^2 / (2 beta), heading for the target, coasts
    (the drift alone lands it), at the curve itself and not only beside it."""
    p = PROB[name]
    s = 1.0 if p.beta >= 0.0 else -1.0
    v = -2.0  # canonical: heading for the target
    zp, zv = s * (v * v / (2.0 * abs(p.beta))), s * v
    assert control(zp, zv, p.joint()) == 0.0
    arcs = plan(zp, zv, p.joint()).arcs
    assert [a.u for a in arcs] == [0.0] and arcs[0].duration == pytest.approx(-v / abs(p.beta), rel=1e-12)


@pytest.mark.parametrize(("name", "zp", "zv"), CASES)
def test_feedback_matches_plan_along_the_arcs(name, zp, zv):
    """control() at the middle of every arc but the last is that arc's torque; the last arc runs on a curve
    into the target (a landing parabola or the drift curve), which is checked geometrically instead."""
    p = PROB[name]
    jp = p.joint()
    arcs = plan(zp, zv, jp).arcs
    z, v = zp, zv
    for arc in arcs[:-1]:
        zm, vm = integrate_arcs(z, v, p.alpha, p.beta, [(arc.u, 0.5 * arc.duration)])
        assert control(zm, vm, jp) == arc.u, (arc, zm, vm)
        z, v = integrate_arcs(z, v, p.alpha, p.beta, [(arc.u, arc.duration)])
    a_last = p.alpha * arcs[-1].u + p.beta
    assert z == pytest.approx(v * v / (2.0 * a_last), rel=1e-9, abs=1e-12)
    assert v * a_last <= 0.0


def _simulate(law, zp, zv, p: Prob, dt, t_max, box_p=1e-3, box_v=0.1):
    """Fixed-step sampled feedback ``u = law(zp, zv)``, exact integration within each step.

    Stops at the first sample inside the box |z_p| <= box_p, |z_v| <= box_v around the target and returns
    (cost spent, z_p, z_v, t, number of torque changes, stopped in the box).
    """
    cost, t, n_switch, u_prev = 0.0, 0.0, 0, None
    alpha, beta, lam = p.alpha, p.beta, p.lam
    for k in range(int(t_max / dt) + 1):
        t = k * dt
        if abs(zv) <= box_v and abs(zp) <= box_p:
            return cost, zp, zv, t, n_switch, True
        u = law(zp, zv)
        n_switch += u != u_prev
        u_prev = u
        a = alpha * u + beta
        zp += zv * dt + 0.5 * a * dt * dt
        zv += a * dt
        cost += (lam + abs(u)) * dt
    return cost, zp, zv, t, n_switch, False


# (problem, z_p, z_v, the optimum ends with a coast on the drift curve)
FEEDBACK = [
    ("A_sym", 1.0, 0.0, False),
    ("A_sym", -0.8, -2.0, False),
    ("A_asym", 1.0, -3.0, False),
    ("A_asym", -1.0, 0.0, False),
    ("A_beta0", 0.8, 2.0, False),
    ("A_timeopt", -1.0, 3.0, False),
    ("B_sym", 1.0, 0.0, True),
    ("B_sym", -1.0, 0.0, False),
    ("B_asym", -0.8, -2.0, False),
    ("B_weak", 0.1, -6.0, True),
    ("B_lowalpha", 0.8, 2.0, True),
    ("C_sym", -1.0, 0.0, True),
    ("C_asym", 1.0, -3.0, False),
    ("C_strong", 0.8, 2.0, False),
]


@pytest.mark.parametrize(("name", "zp", "zv", "slides"), FEEDBACK)
def test_feedback_table_sliding_flags(name, zp, zv, slides):
    """The table's 'ends on the drift curve' flags agree with the oracle's optimum."""
    p = PROB[name]
    o = _oracle(p, zp, zv)
    assert (p.beta != 0.0 and o.arcs[-1][0] == 0.0) == slides


def _feedback_params():
    for name, zp, zv, slides in FEEDBACK:
        yield pytest.param("sampled_control", name, zp, zv, id=f"sampled_control-{name}-{zp}-{zv}")
        if not slides:  # sliding states: see test_pure_law_chatters_on_the_drift_curve
            yield pytest.param("control", name, zp, zv, id=f"control-{name}-{zp}-{zv}")


@pytest.mark.parametrize(("name", "zp", "zv"), [(n, a, b) for n, a, b, slides in FEEDBACK if slides])
def test_pure_law_chatters_on_the_drift_curve(name, zp, zv, record_property):
    """Why sampled_control exists: the continuous-time law, sampled, gives u = 0 only exactly on the drift
    curve, so it flips between u_min and u_max along it (sliding mode) and spends fuel; the sampled rule
    coasts along the curve at the plan's cost (test_feedback_simulation)."""
    p = PROB[name]
    jp = p.joint()
    pl = plan(zp, zv, jp)
    dt = 1e-5
    pure = _simulate(lambda a, b: control(a, b, jp), zp, zv, p, dt, 1.5 * pl.final_time + 0.01)
    sampled = _simulate(lambda a, b: sampled_control(a, b, jp, dt), zp, zv, p, dt, 1.5 * pl.final_time + 0.01)
    record_property("torque_changes_pure", pure[4])
    record_property("torque_changes_sampled", sampled[4])
    assert pure[4] > 100 and pure[4] > 20 * sampled[4]
    assert pure[0] > 1.01 * sampled[0]


@pytest.mark.parametrize(("law_name", "name", "zp", "zv"), list(_feedback_params()))
def test_feedback_simulation(law_name, name, zp, zv, record_property):
    """(c) the law sampled every 1e-5 s (exact integration in the step) reaches the target at the plan's cost.

    The run stops in a small box around the target, before the final landing error of the sampled switch
    (which costs O(sqrt(error)) to correct) shows; the rest of the final arc is added as
    (lam + |u_f|) |z_v| / |alpha u_f + beta| with u_f the plan's last torque. Tolerance 1e-3 relative plus
    five steps' worth of (lam + max |u|) dt (sampled switching).
    """
    p = PROB[name]
    jp = p.joint()
    pl = plan(zp, zv, jp)
    dt = 1e-5

    def law(a, b):
        return control(a, b, jp) if law_name == "control" else sampled_control(a, b, jp, dt)

    spent, zpe, zve, t, n_switch, ok = _simulate(law, zp, zv, p, dt, 1.5 * pl.final_time + 0.01)
    record_property("torque_changes", n_switch)
    assert ok, f"did not reach the target box in {t:.4f} s (plan {pl.final_time:.4f} s); stop state {zpe, zve}"
    u_f = pl.arcs[-1].u
    a_f = p.alpha * u_f + p.beta
    t_rest = abs(zve) / abs(a_f)
    total = spent + (p.lam + abs(u_f)) * t_rest
    gap = _rel(total, pl.cost)
    record_property("rel_gap", gap)
    # each sampled switch can misplace a switching instant by one step: allow a few (lam + |u|) dt on top
    slack = 5.0 * (p.lam + max(p.u_max, -p.u_min)) * dt
    assert abs(total - pl.cost) < 1e-3 * pl.cost + slack, (
        f"sampled cost {total!r} vs plan {pl.cost!r} (rel {gap:.2e}, {n_switch} torque changes)"
    )
    # the final time is not first-order insensitive to a late switch like the cost is: looser
    assert abs(t + t_rest - pl.final_time) < 3e-3 * pl.final_time + 5 * dt


# --------------------------------------------------------------------------------------------------------------
# the paper-literal law
# --------------------------------------------------------------------------------------------------------------

PAPER = [c for c in CASES if PROB[c.values[0]].alpha != 1.0 and "-in_" not in c.id and "-out_" not in c.id]


def _paper_case(p: Prob) -> str:
    """The paper-literal law's case: |beta| against lam (not alpha lam)."""
    return "A" if abs(p.beta) < p.lam else "B" if p.beta > p.lam else "C"


@pytest.mark.parametrize(("name", "zp", "zv"), PAPER)
def test_paper_variant(name, zp, zv, record_property):
    """(d) the printed law is optimal for int (lam + alpha |u|) dt; on the stated cost it is not (alpha != 1).

    A gap on the stated cost is required where lam enters the stated optimum strongly: a coast between two
    bangs (its start depends on delta). Elsewhere (single arcs, bang -> drift coast, coast -> final bang) the
    two laws can coincide, and the gap is only recorded.
    """
    p = PROB[name]
    pl = plan(zp, zv, p.joint("paper"))
    arcs = [(a.u, a.duration) for a in pl.arcs]
    o_paper = _oracle(p, zp, zv, fuel_weight=p.alpha)
    paper_gap = _rel(arc_cost(arcs, p.lam, p.alpha), o_paper.J)
    o_stated = _oracle(p, zp, zv)
    stated_gap = _rel(pl.cost, o_stated.J)
    record_property("paper_cost_gap", paper_gap)
    record_property("stated_cost_gap", stated_gap)
    print(f"{name} ({zp:.6g}, {zv:.6g}): paper law, stated cost {100 * stated_gap:+.4f} % vs the stated optimum")
    assert -1e-8 < paper_gap < 1e-4, f"paper plan {pl.arcs} vs paper optimum {o_paper.J!r} {o_paper.arcs}"
    assert stated_gap > -1e-8
    us = [u for u, _ in o_stated.arcs]
    if len(us) == 3 and us[1] == 0.0:
        assert stated_gap > 1e-5, f"no measurable gap ({stated_gap:.2e}) for alpha = {p.alpha}"


@pytest.mark.parametrize("name", [p.name for p in PROBLEMS])
def test_paper_variant_case(name):
    p = PROB[name]
    assert case(p.joint("paper")) == _paper_case(p)


def test_paper_and_stated_coincide_at_alpha_one():
    """With alpha = 1 both costs are the same, so both variants must give the same plan."""
    p = PROB["A_asym"]
    for zp, zv in [(1.0, 0.0), (-0.8, -2.0), (0.1, -6.0)]:
        a = plan(zp, zv, p.joint("stated"))
        b = plan(zp, zv, p.joint("paper"))
        assert a.cost == pytest.approx(b.cost, rel=1e-12)
        assert np.allclose([x.duration for x in a.arcs], [x.duration for x in b.arcs], rtol=1e-12)


@pytest.mark.parametrize("beta", [0.0, 35.0, -35.0, 200.0, -200.0, 400.0, -400.0])  # A, A, A, B, C, none, none
def test_region_map_is_the_sign_of_the_law_at_every_grid_point(beta):
    """The phase-plane figure's map is the law itself, canonicalised once (cases A, B and C, and a drift that
    beats the bound: no authority, all coast), and holds only -1, 0 and +1."""
    from nmtf_controller.switching import NoAuthorityError, region_map

    p = JointProblem(alpha=1.5, beta=beta, u_min=-200.0, u_max=250.0, lam=100.0)
    zs, vs = np.linspace(-0.4, 0.4, 41).tolist(), np.linspace(-3.0, 3.0, 37).tolist()
    got = region_map(p, zs, vs)
    for a, v in enumerate(vs):
        for b, z in enumerate(zs):
            try:
                want = int(np.sign(control(z, v, p)))
            except NoAuthorityError:
                want = 0
            assert got[a][b] == want and want in (-1, 0, 1), (z, v)
