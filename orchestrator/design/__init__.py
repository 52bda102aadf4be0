"""The hand-off PI stage of a scenario: the one gain rule (``nmtf_controller.pi_design``, which the controller FMU
also runs when a host sets no gains), checked independently with python-control before a run.

- :mod:`.control_check`: python-control builds the sampled coupled loop itself (``c2d``, ``feedback``, ``damp``)
  and must find the rule's design stable on every plant, with the rule's own poles;
- :mod:`.linear`: python-control's linearisation of the nonlinear arm (the tests hold the rule's analytic one
  to it);
- :mod:`.report`: what ``nmtf design-pi`` prints.
"""

from __future__ import annotations

from nmtf_controller.pi_design import Design

from .control_check import design_for_scenario, design_pi

__all__ = ["Design", "design_for_scenario", "design_pi"]
