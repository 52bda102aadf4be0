"""The benchmark's symbolic and vectorised dynamics are puma_plant.dynamics itself, evaluated on other types."""

from __future__ import annotations

import math

import numpy as np
import pytest
from puma_plant import dynamics
from puma_plant.params import load_puma600
from puma_plant.rebound import numpy_dynamics, rebound

ARM = load_puma600()
MODELS = [dynamics.ArmModel.from_params(ARM), dynamics.ArmModel.from_params(ARM.with_payload(ARM.full_load_mass))]


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(ARM.q_min), np.array(ARM.q_max)
    q = rng.uniform(lo, hi, (n, 3))
    qd = rng.uniform(-6.0, 6.0, (n, 3))
    u = rng.uniform(-1.0, 1.0, (n, 3)) * np.array(ARM.u_max)
    return q, qd, u


def test_rebinding_leaves_the_dynamics_module_alone():
    rebound(np.sin, np.cos)
    assert dynamics.math is math and dynamics._terms.__globals__ is vars(dynamics)


def test_other_math_functions_fail_loudly():
    ns = rebound(np.sin, np.cos)
    with pytest.raises(AttributeError, match="only sin and cos"):
        ns._terms.__globals__["math"].sqrt(2.0)


@pytest.mark.parametrize("model", MODELS, ids=["no load", "full load"])
def test_numpy_terms_equal_the_float_terms(model):
    q, qd, _ = _states(300, 1)
    vec = numpy_dynamics()._terms(model, q[:, 1], q[:, 2], qd[:, 0], qd[:, 1], qd[:, 2])
    for k in range(300):
        ref = dynamics._terms(model, q[k, 1], q[k, 2], *qd[k])
        got = [float(np.broadcast_to(v, (300,))[k]) for v in vec]
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=["no load", "full load"])
def test_casadi_rk4_step_and_accelerations_equal_the_plants(model):
    ca = pytest.importorskip("casadi", reason="the 'optimal' extra (CasADi) is not installed: pip install .[optimal]")
    from puma_plant.rebound import casadi_dynamics

    sym = casadi_dynamics()
    x, u, h = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("h")
    xs, us = tuple(x[i] for i in range(6)), tuple(u[i] for i in range(3))
    step = ca.Function("step", [x, u, h], [ca.vertcat(*sym.rk4_step(model, xs, us, h))])
    acc = ca.Function("acc", [x, u], [ca.vertcat(*sym.forward_dynamics(model, xs[:3], xs[3:], us))])
    q, qd, uu = _states(300, 2)
    for k in range(300):
        xk = (*q[k], *qd[k])
        np.testing.assert_allclose(np.array(step(xk, uu[k], 1e-3)).ravel(),
                                   dynamics.rk4_step(model, xk, tuple(uu[k]), 1e-3), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.array(acc(xk, uu[k])).ravel(),
                                   dynamics.forward_dynamics(model, tuple(q[k]), tuple(qd[k]), tuple(uu[k])),
                                   rtol=1e-12, atol=1e-9)
