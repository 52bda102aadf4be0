"""``puma_plant.dynamics`` evaluated on other number types: CasADi symbols (the optimum) and numpy arrays.

``dynamics`` is plain-float code: its only non-arithmetic calls are ``math.sin`` and ``math.cos``, and its hot
functions (``_terms``, ``_accel``, ``rk4_step``) have no branches on values. So instead of a second
implementation, :func:`rebound` builds new function objects from the *same code objects* with a globals dict in
which ``math`` is a small namespace whose ``sin`` and ``cos`` are CasADi's (or numpy's). Nothing in
``dynamics`` is modified or patched (the module's own globals are untouched, so this is safe alongside any
other use of ``dynamics``). Any other ``math`` function, or a future branch on a value, fails loudly (an
AttributeError, or CasADi refusing to convert a symbol to bool) rather than silently diverging; the tests check
the re-bound functions against the float ones to 1e-12 on hundreds of random states.
"""

from __future__ import annotations

import types
from functools import cache

from . import dynamics

_FUNCTIONS = ("_terms", "_accel", "rk4_step", "forward_dynamics", "mass_and_bias", "gravity", "mass_matrix")


class _MathLike:
    """Stands in for the ``math`` module inside the re-bound functions: only sin and cos exist."""

    def __init__(self, sin, cos) -> None:
        self.sin, self.cos = sin, cos

    def __getattr__(self, name: str):
        raise AttributeError(f"math.{name} is not available to the re-bound dynamics (only sin and cos)")


def rebound(sin, cos) -> types.SimpleNamespace:
    """The dynamics functions (``_FUNCTIONS``) with ``math.sin``/``math.cos`` replaced by ``sin``/``cos``.

    Parameters
    ----------
    sin, cos : callable
        Sine and cosine of the number type (e.g. ``casadi.sin``, ``numpy.cos``).

    Returns
    -------
    types.SimpleNamespace
        One function per name of ``_FUNCTIONS``, with the signatures and units of ``dynamics``'s.
    """
    scope = dict(vars(dynamics))
    scope["math"] = _MathLike(sin, cos)
    out = {}
    for name in _FUNCTIONS:
        f = getattr(dynamics, name)
        scope[name] = out[name] = types.FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
    return types.SimpleNamespace(**out)


@cache
def casadi_dynamics() -> types.SimpleNamespace:
    """``dynamics`` on CasADi SX/MX scalars (needs the ``optimal`` extra).

    Returns
    -------
    types.SimpleNamespace
        :func:`rebound` on ``casadi.sin`` and ``casadi.cos`` (made once).
    """
    import casadi as ca  # here: the optimal extra, for the optimum and NMTF+ alone

    return rebound(ca.sin, ca.cos)


@cache
def numpy_dynamics() -> types.SimpleNamespace:
    """``dynamics`` on numpy arrays (element-wise): vectorised evaluation over grids of poses.

    Returns
    -------
    types.SimpleNamespace
        :func:`rebound` on ``numpy.sin`` and ``numpy.cos`` (made once).
    """
    import numpy as np  # here: the plant FMU runs in hosts without numpy (tests/interop/test_python_hosts.py)

    return rebound(np.sin, np.cos)
