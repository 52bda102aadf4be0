"""The independent verdict on a design, as data: what python-control (:mod:`.control_check`) and the nonlinear
corner runs (:mod:`.corners`) find, kept without importing python-control (a design read back from the disk
cache carries it)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PlantVerdict:
    """python-control's loop on one plant: its spectral radius and how far its poles are from the rule's."""

    payload: float  # kg
    spectral_radius: float
    pole_distance: float

    def as_dict(self) -> dict:
        return {"payload_kg": self.payload, "spectral_radius": self.spectral_radius,
                "pole_distance": self.pole_distance}


@dataclass(frozen=True)
class ControlVerification:
    """python-control's verdict on a design (attached as ``Design.verification``)."""

    by: str  # "python-control <version>"
    plants: tuple[PlantVerdict, ...]
    problems: tuple[str, ...]
    corners: dict | None = None  # the nonlinear arm from the box's 64 corners (``CornerRun.as_dict``)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {"by": self.by, "ok": self.ok, "problems": list(self.problems),
                "plants": [p.as_dict() for p in self.plants], "box_corners_nonlinear": self.corners}
