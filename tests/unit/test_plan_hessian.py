"""NMTF+'s compiled problem carries its own Hessian of the Lagrangian and Jacobian of the constraints
(:func:`plan._hessian_of_lagrangian`, :func:`plan._jacobian_of_constraints`, differentiated in the torque instead of
its (p, m) split): each must be CasADi's own, the same sparsity and the same values to rounding, for the rigid arm's
problem and the drive variant's, at points far from any solution."""

from __future__ import annotations

import numpy as np
import pytest
from nmtf_controller import plan
from puma_plant import dynamics
from puma_plant.params import load_puma600

ca = pytest.importorskip("casadi", reason="the compiled problem needs the optimal extra (casadi)")


def _point(rng: np.random.Generator, drive: bool) -> tuple[np.ndarray, list[float]]:
    """Random nodes, T and (p, m) in their ranges, and the problem's parameters (the drive's puma560_like-sized)."""
    x = rng.normal(size=13 * plan.N + 7)
    x[6::13] = rng.uniform(0.1, 0.8)  # T
    for i in range(7, 13):
        x[i:13 * plan.N:13] = rng.uniform(0, 1, size=plan.N)
    arm = load_puma600()
    par = [*plan.model_vector(dynamics.ArmModel.from_params(arm)), 100.0, *rng.normal(size=6),
           *rng.normal(size=3), *arm.u_max, *arm.u_max]
    if drive:
        par += [5.8, 9.5, 4.0, 26.0, 11.0, 6.5, 0.78, 2.33, 0.58]
    return x, par


@pytest.mark.parametrize("drive", [False, True], ids=["rigid", "drive"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_assembled_hessian_is_casadi_s_own(drive: bool, seed: int) -> None:
    nlp, n_g = plan._nlp(drive)
    solver = ca.nlpsol("gen", "fatrop", nlp, plan._options(n_g, 1))
    own, mine = solver.get_function("nlp_hess_l"), plan._hessian_of_lagrangian(solver, drive)
    assert mine.sparsity_out(1) == own.sparsity_out(1) and mine.name_in() == own.name_in()
    rng = np.random.default_rng(seed)
    x, par = _point(rng, drive)
    lam_f, lam_g = rng.uniform(0.5, 2.0), rng.normal(size=n_g)
    (g_own, h_own), (g_mine, h_mine) = own(x, par, lam_f, lam_g), mine(x, par, lam_f, lam_g)
    h_own, h_mine = h_own.full(), h_mine.full()
    assert np.array_equal(g_own.full(), g_mine.full())
    assert np.abs(h_mine - h_own).max() <= 1e-12 * np.abs(h_own).max()
    assert np.abs(h_own).max() > 1.0  # not a vacuous comparison of zeros


@pytest.mark.parametrize("drive", [False, True], ids=["rigid", "drive"])
def test_the_assembled_jacobian_is_casadi_s_own(drive: bool) -> None:
    nlp, n_g = plan._nlp(drive)
    solver = ca.nlpsol("gen", "fatrop", nlp, plan._options(n_g, 1))
    own, mine = solver.get_function("nlp_jac_g"), plan._jacobian_of_constraints(solver, drive)
    assert mine.sparsity_out(1) == own.sparsity_out(1) and mine.name_out() == own.name_out()
    x, par = _point(np.random.default_rng(7), drive)
    (g_own, j_own), (g_mine, j_mine) = own(x, par), mine(x, par)
    j_own, j_mine = j_own.full(), j_mine.full()
    assert np.array_equal(g_own.full(), g_mine.full())
    assert np.abs(j_mine - j_own).max() <= 1e-12 * np.abs(j_own).max()
    assert np.abs(j_own).max() > 1.0
