"""A scenario as data: the move, the controller's, plant's and run's settings, a fault, a disturbance, a sweep and
random moves, frozen; and the points of a study. Everything here is SI (degrees stay at the file's edge)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from nmtf_controller.choices import NMTF, SAMPLE_PERIOD
from puma_plant.actuator import NO_FAULT, NO_PULSE, ActuatorFault, TorquePulse
from puma_plant.params import load_puma600

from .. import random_moves
from ..random_moves import RandomMoves

Vec3 = tuple[float, float, float]


ARM = load_puma600()  # the defaults below that are model numbers come from puma600.toml


RECORDS = ("loop", "all")  # run.record: what the master records every sample


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Move:
    q0: Vec3  # rad
    q_target: Vec3  # rad
    qd0: Vec3 = (0.0, 0.0, 0.0)  # rad/s


@dataclass(frozen=True)
class ControllerSettings:
    lam: float = 100.0  # N m
    eta: float = 0.5
    sample_period: float = SAMPLE_PERIOD  # s
    sync: bool = True
    sync_every: int = 0
    variant: str = "stated"
    end_game: bool = True  # stop each joint within the sample its plan ends in; all hand off together
    b_p: Vec3 | None = None  # rad; None: the box rule's
    b_v: Vec3 | None = None  # rad/s
    model_payload_mass: float = 0.0  # kg: what the controller believes
    model_payload_offset: float = ARM.payload.offset  # m
    law: str = NMTF  # or NMTF_PLUS (choices.LAWS)
    replan_period: float = 0.02  # s, NMTF+ only
    plan_starts: int = 1  # NMTF+ only: starts of the first plan
    plan_max_iter: int = 15  # NMTF+ only: a re-plan's iteration budget
    estimate_payload: bool = True  # NMTF+ only
    model_preset: str = "ideal"  # NMTF+ only: the drives its model knows, "ideal" or a plant preset's friction,
    model_viscous: Vec3 | None = None  # armature and lag; N m s/rad, None: the model preset's (likewise below)
    model_coulomb: Vec3 | None = None  # N m
    model_armature: Vec3 | None = None  # kg m^2
    model_time_constant: Vec3 | None = None  # s: the actuators' lag
    model_encoder_resolution: Vec3 | None = None  # rad, the paper's law only: the encoder counts it is told (None
    # or 0: exact angles and velocities; the plant's own are plant.encoder_resolution)


@dataclass(frozen=True)
class PlantSettings:
    payload_mass: float = 0.0  # kg: what the arm really carries
    payload_offset: float = ARM.payload.offset  # m
    max_step: float = 1e-3  # s, the integrator's largest internal step
    preset: str = "ideal"  # the drives: "ideal" (the paper's arm) or "puma560_like" (puma_plant/puma560_like.toml)
    viscous: Vec3 | None = None  # N m s/rad; None: the preset's (likewise below)
    coulomb: Vec3 | None = None  # N m
    armature: Vec3 | None = None  # kg m^2
    actuator_time_constant: Vec3 | None = None  # s
    encoder_resolution: Vec3 | None = None  # rad
    velocity_output: str | None = None  # "exact" | "difference"


@dataclass(frozen=True)
class RunSettings:
    end_time: float = 1.0  # s
    coupling: str = "gauss-seidel"
    plant_steps_per_sample: int = 1
    rest_hold: float = 0.0  # s; > 0: stop once at rest for this long
    record: str = "loop"  # "loop": the connected signals, mode and sync; "all": every output of both FMUs
    initial_inputs: str = "propagate"  # or "start-values": a host that leaves the controller's inputs at their start
    # values until the first step


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    move: Move
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = PlantSettings()
    run: RunSettings = RunSettings()
    fault: ActuatorFault = NO_FAULT  # [fault]: the plant's actuator fault (fault.* of the plant FMU)
    disturbance: TorquePulse = NO_PULSE  # [disturbance]: an external torque the master feeds into tau_ext
    sweep: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    source: str = ""
    random: RandomMoves | None = None  # [random]: every point of the sweep at each of these moves

    def identity(self) -> Scenario:
        """What decides a run's results: the scenario without its description and source (which say how it was
        reached: a point of a study grown by ``--set random.moves=...`` is the same point)."""
        return replace(self, description="", source="")

    @property
    def disturbed(self) -> bool:
        """A fault or an external torque acts: the run is judged against the hindsight bound."""
        return self.fault.declared or (self.disturbance.joint != 0 and self.disturbance.duration > 0
                                       and self.disturbance.torque != 0)

    @property
    def disturbance_end(self) -> float:
        """s: when the last declared disturbance ends (0 for none)."""
        ends = [self.fault.end] if self.fault.declared else []
        if self.disturbance.joint != 0:
            ends.append(self.disturbance.start + self.disturbance.duration)
        return max(ends, default=0.0)

    @property
    def is_study(self) -> bool:
        """More than one point: a sweep, random moves, or both (``nmtf sweep`` runs it)."""
        return bool(self.sweep) or self.random is not None

    def n_points(self) -> int:
        """How many points :meth:`iter_points` yields, without making them."""
        combos = math.prod(len(v) for v in self.sweep.values()) if self.sweep else 1
        return combos * (self.random.moves if self.random else 1)

    def iter_points(self) -> Iterator[tuple[dict[str, Any], Scenario]]:
        """Every point, lazily, as (assignment, scenario without sweep or random moves): at each random move
        (``random.move`` = its index) if there are random moves, each combination of the sweep values; [self] if
        neither. The order is fixed: point i is always the same point, and the moves are the outer loop, so a
        study grown by more moves keeps its points' numbers and only the new moves' points are new."""
        base = replace(self, sweep={}, random=None)
        keys = list(self.sweep)
        combos = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(self.sweep[k] for k in keys))]
        if self.random is None:
            for assignment in combos:
                yield assignment, assign(base, assignment)
            return
        for m in random_moves.moves(self.random, ARM.q_min, ARM.q_max):
            for assignment in combos:
                yield {**assignment, "random.move": m.index}, _with_move(assign(base, assignment), m)

    def points(self) -> list[tuple[dict[str, Any], Scenario]]:
        """:meth:`iter_points` as a list (for studies small enough to hold)."""
        return list(self.iter_points())


RANDOM_KEYS = ("move.q0_deg", "move.q_target_deg", "plant.payload_mass", "controller.model_payload_mass")  # what
# each random move sets (_with_move): a study's [random] owns these keys


def _with_move(s: Scenario, m: random_moves.DrawnMove) -> Scenario:
    """``s`` moving as random move ``m``: its start, target and payload (carried, and known to the controller)."""
    return replace(s, move=Move(q0=m.q0, q_target=m.q_target),
                   plant=replace(s.plant, payload_mass=m.payload_mass),
                   controller=replace(s.controller, model_payload_mass=m.payload_mass))


def point_label(assignment: dict[str, Any]) -> str:
    """A sweep point's settings as one line: ``controller.lam=100, plant.payload_mass=2.25`` ("" for none)."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in assignment.items())


def assign(base: Scenario, assignment: dict[str, Any]) -> Scenario:
    s = base
    for key, value in assignment.items():
        table, _, name = key.partition(".")
        s = replace(s, **{table: replace(getattr(s, table), **{name: value})})
    return s
