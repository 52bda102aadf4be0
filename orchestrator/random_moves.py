"""Random moves as data: a scenario's ``[random]`` table, drawn the same on every machine.

``[random]`` has ``moves`` (how many), ``seed``, ``payload_mass`` (kg values; each move draws one, carried by the
arm and known to the controller, as in case II with the full load), ``min_move_deg`` (each move's largest joint
change is at least this, default 10) and ``margin_deg`` (distance kept from the joint limits, default 5). q0 and
q_target are drawn uniformly inside the joint ranges less the margin.

The draws use Python's own Mersenne Twister (``random.Random(seed).random()``), whose sequence for a seed is fixed
across platforms and Python versions, and plain float arithmetic: the same seed gives the same moves bit for bit
everywhere. Move k is drawn from its own stream (seeded by ``seed`` and k), so a study can start at any move
without drawing the ones before it.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
MAX_DRAWS = 10_000  # per move, to meet min_move_deg: a range that cannot meet it is refused at load


@dataclass(frozen=True)
class RandomMoves:
    """The ``[random]`` table (angles in radians)."""

    moves: int
    seed: int
    payload_mass: tuple[float, ...] = (0.0,)
    min_move: float = math.radians(10.0)
    margin: float = math.radians(5.0)


@dataclass(frozen=True)
class DrawnMove:
    """One random move: its index, start and target (rad) and the payload (kg)."""

    index: int
    q0: Vec3
    q_target: Vec3
    payload_mass: float


def draw(spec: RandomMoves, index: int, q_min: Vec3, q_max: Vec3) -> DrawnMove:
    """Move ``index`` of ``spec`` inside [q_min + margin, q_max - margin] per joint."""
    rng = random.Random(f"puma-nmtf random move {spec.seed} {index}")  # str seeds hash by sha512: stable
    lo = [a + spec.margin for a in q_min]
    span = [b - spec.margin - a for a, b in zip(lo, q_max, strict=True)]
    for _ in range(MAX_DRAWS):
        q0 = tuple(a + s * rng.random() for a, s in zip(lo, span, strict=True))
        qf = tuple(a + s * rng.random() for a, s in zip(lo, span, strict=True))
        if max(abs(f - s) for f, s in zip(qf, q0, strict=True)) >= spec.min_move:
            payload = spec.payload_mass[rng.randrange(len(spec.payload_mass))]
            return DrawnMove(index, q0, qf, payload)  # type: ignore[arg-type]
    raise ValueError(f"no move of at least {math.degrees(spec.min_move):g} deg in {MAX_DRAWS} draws")


def moves(spec: RandomMoves, q_min: Vec3, q_max: Vec3, start: int = 0) -> Iterator[DrawnMove]:
    """Moves ``start`` .. ``spec.moves - 1``, one at a time (nothing is held)."""
    for k in range(start, spec.moves):
        yield draw(spec, k, q_min, q_max)
