"""The hand-off PI stage of a scenario: the one gain rule (``nmtf_controller.pi_design``, which the controller FMU
also runs when a host sets no gains), checked independently with python-control before a run.

- :mod:`.control_check`: python-control builds the sampled coupled loop itself (``c2d``, ``feedback``, ``damp``)
  and must find the rule's design stable on every plant, with the rule's own poles;
- :mod:`.corners`: the PI loop on the nonlinear arm from every corner of the hand-off box (within u_max, at rest);
- :mod:`.linear`: python-control's linearisation of the nonlinear arm (the tests hold the rule's analytic one
  to it);
- :mod:`.report`: what ``nmtf design-pi`` prints.

A checked design is a pure function of its inputs and of the code that makes and checks it, so
:func:`design_for_scenario` keeps it on disk (``<cache>/designs``) keyed by both: a second run of the same
scenario neither designs again nor imports python-control (0.6 s of a 1 s run).
"""

from __future__ import annotations

import pickle
from functools import cache

from nmtf_controller.pi_design import Design

from .. import disk_cache
from ..mapping import design_inputs

__all__ = ["Design", "design_for_scenario", "design_pi"]


def design_pi(*args, **kwargs) -> Design:
    """:func:`.control_check.design_pi`: the rule's design with python-control's verification attached."""
    from .control_check import design_pi as checked  # here: python-control takes 0.5 s, a cached design none

    return checked(*args, **kwargs)


def design_for_scenario(s, sample_period: float | None = None) -> Design:
    """The checked design for an ``orchestrator.scenario.Scenario`` (its believed arm, box and coupling).

    Returns
    -------
    Design
        ``ok`` only if both the rule's check and python-control's pass; from the disk cache where these inputs
        were designed by this code before.
    """

    inputs = design_inputs(s, sample_period)
    path = disk_cache.entry("designs", inputs, _code_digest(), ".pickle")
    try:
        with open(path, "rb") as f:
            found = pickle.load(f)
        if isinstance(found, Design) and found.verification is not None:
            return found
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError):
        pass
    d = design_pi(*inputs)
    disk_cache.store(path, lambda f: pickle.dump(d, f, protocol=pickle.HIGHEST_PROTOCOL), binary=True)
    return d


@cache
def _code_digest() -> str:
    """Of the code a checked design comes from, and of the numerical packages it runs on."""
    return disk_cache.code_digest(("orchestrator.design.control_check",), ("control", "numpy", "scipy"))
