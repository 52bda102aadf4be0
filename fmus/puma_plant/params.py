"""PUMA 600 parameters loaded from ``puma600.toml``, and a real drive's (:class:`Drive`, presets such as
``puma560_like.toml``): the only place model numbers live. ``drive`` holds what a drive does with them.

An FMU carries ``puma600.json`` beside it too, written from the TOML when the FMU is built (``export.build``):
a host Python without ``tomllib`` (3.10) reads that copy.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the FMU's build wrote the same data as JSON
    tomllib = None

DATA_FILE = Path(__file__).with_name("puma600.toml")

# The closed-form dynamics are derived for this DH structure (alpha in degrees; d1, a1, d3, a3 zero).
_EXPECTED_ALPHA_DEG = (-90.0, 0.0, 90.0)


@dataclass(frozen=True)
class Link:
    """One link in standard DH: lengths in m, angles in rad, inertial data in its own frame."""

    d: float
    a: float
    alpha: float
    q_min: float
    q_max: float
    mass: float
    com: tuple[float, float, float]
    second_moments: tuple[float, float, float]  # (int x^2 dm, int y^2 dm, int z^2 dm) about the origin


@dataclass(frozen=True)
class Payload:
    """A point mass (kg) on the forearm axis z3, ``offset`` m from the frame-3 origin."""

    mass: float
    offset: float


@dataclass(frozen=True)
class Puma600:
    """Everything the dynamics need, plus the actuator limits and the paper's full load."""

    links: tuple[Link, Link, Link]
    gravity: float
    payload: Payload
    full_load_mass: float
    payload_mass_max: float  # kg: the largest payload accepted
    payload_offset_range: tuple[float, float]  # m: accepted positions along z3
    u_max: tuple[float, float, float]
    start: tuple[float, float, float]  # rad: the FMUs' default start pose ([fmu_defaults], case II)
    target: tuple[float, float, float]  # rad: the controller FMU's default target

    @property
    def q_min(self) -> tuple[float, float, float]:
        """The lower joint limits.

        Returns
        -------
        tuple of 3 float
            rad.
        """
        return tuple(link.q_min for link in self.links)  # type: ignore[return-value]

    @property
    def q_max(self) -> tuple[float, float, float]:
        """The upper joint limits.

        Returns
        -------
        tuple of 3 float
            rad.
        """
        return tuple(link.q_max for link in self.links)  # type: ignore[return-value]

    def with_payload(self, mass: float, offset: float | None = None) -> Puma600:
        """The same arm carrying another payload (kg, m).

        Parameters
        ----------
        mass : float
            The payload's mass, kg, in [0, ``payload_mass_max``].
        offset : float, optional
            Its position along z3 from the frame-3 origin, m, within ``payload_offset_range``; default: the current one.

        Returns
        -------
        Puma600
            A copy with the new payload.

        Raises
        ------
        ValueError
            A mass or an offset that is not finite or outside its range.
        """
        if not (math.isfinite(mass) and 0.0 <= mass <= self.payload_mass_max):
            raise ValueError(f"payload mass must be in [0, {self.payload_mass_max}] kg, got {mass!r}")
        off = self.payload.offset if offset is None else offset
        lo, hi = self.payload_offset_range
        if not (math.isfinite(off) and lo <= off <= hi):
            raise ValueError(f"payload offset must be in [{lo}, {hi}] m, got {off!r}")
        return replace(self, payload=Payload(mass=float(mass), offset=float(off)))


def _triple(values: list, name: str) -> tuple[float, float, float]:
    if len(values) != 3:
        raise ValueError(f"{name} must have 3 entries, got {len(values)}")
    return tuple(float(v) for v in values)  # type: ignore[return-value]


def load_puma600(path: Path | str | None = None) -> Puma600:
    """Read the TOML data file into frozen dataclasses (SI, radians); default: the shipped ``puma600.toml``.

    The shipped file is read once, when this module is imported, and the same frozen object is returned after:
    pythonfmu re-runs an FMU's script for every instance, and by then the folder this module was imported
    from may be gone (a deleted unpacked FMU).

    Parameters
    ----------
    path : Path or str, optional
        A data file of the same layout (on Python 3.10: its ``.json`` copy beside it).

    Returns
    -------
    Puma600
        SI, angles in rad.

    Raises
    ------
    ValueError
        A file the closed-form dynamics do not fit: not 3 links, another DH structure (alpha, or d, a of links 1
        and 3), or a vector without 3 entries.
    """
    if path is None:
        return _SHIPPED
    return _read(Path(path))


def _read(path: Path) -> Puma600:
    if tomllib is None:
        raw = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
    else:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    if len(raw["link"]) != 3:
        raise ValueError(f"{path}: expected 3 links, got {len(raw['link'])}")
    links = []
    for i, (row, alpha_deg) in enumerate(zip(raw["link"], _EXPECTED_ALPHA_DEG, strict=True), start=1):
        if float(row["alpha_deg"]) != alpha_deg:
            raise ValueError(f"{path}: link {i} alpha_deg must be {alpha_deg} for the closed-form dynamics")
        if i != 2 and (row["d"] != 0.0 or row["a"] != 0.0):
            raise ValueError(f"{path}: link {i} must have d = a = 0 for the closed-form dynamics")
        lo, hi = (math.radians(v) for v in row["range_deg"])
        links.append(
            Link(
                d=float(row["d"]),
                a=float(row["a"]),
                alpha=math.radians(float(row["alpha_deg"])),
                q_min=lo,
                q_max=hi,
                mass=float(row["mass"]),
                com=_triple(row["com"], f"link {i} com"),
                second_moments=_triple(row["second_moments"], f"link {i} second_moments"),
            )
        )
    pay = raw["payload"]
    return Puma600(
        links=tuple(links),  # type: ignore[arg-type]
        gravity=float(raw["gravity"]),
        payload=Payload(mass=float(pay["mass"]), offset=float(pay["offset"])),
        full_load_mass=float(pay["full_load_mass"]),
        payload_mass_max=float(pay["max_mass"]),
        payload_offset_range=(float(pay["offset_range"][0]), float(pay["offset_range"][1])),
        u_max=_triple(raw["actuators"]["u_max"], "actuators.u_max"),
        start=_radians(raw["fmu_defaults"]["start_deg"], "fmu_defaults.start_deg"),
        target=_radians(raw["fmu_defaults"]["target_deg"], "fmu_defaults.target_deg"),
    )


def _radians(values: list, name: str) -> tuple[float, float, float]:
    return tuple(math.radians(v) for v in _triple(values, name))  # type: ignore[return-value]


_SHIPPED = _read(DATA_FILE)


Vec3 = tuple[float, float, float]
State = tuple[float, float, float, float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)
VELOCITY_OUTPUTS = ("exact", "difference")  # the plant FMU's velocity_output, codes 0 and 1


@dataclass(frozen=True, slots=True)
class Drive:
    """The drives of joints 1-3 (SI, link side); every item 0 is the ideal drive."""

    viscous: Vec3 = ZERO  # N m s/rad
    coulomb: Vec3 = ZERO  # N m, also the breakaway level
    armature: Vec3 = ZERO  # kg m^2, motor inertia reflected through the gears
    time_constant: Vec3 = ZERO  # s, first-order lag from the command to the applied torque
    resolution: Vec3 = ZERO  # rad, the encoders' count (0: exact angles)
    velocity_output: str = "exact"  # or "difference": q' reported as the backward difference of the quantised q

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb", "armature", "time_constant", "resolution"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) and v >= 0.0 for v in values):
                raise ValueError(f"{name} = {values!r} must be three finite values >= 0")
        if self.velocity_output not in VELOCITY_OUTPUTS:
            raise ValueError(f"velocity_output = {self.velocity_output!r} must be one of {', '.join(VELOCITY_OUTPUTS)}")

    @property
    def ideal_dynamics(self) -> bool:
        """No friction, armature or lag: the rigid links' own integrator applies.

        Returns
        -------
        bool
            viscous, coulomb, armature and time_constant all 0.
        """
        return self.viscous == ZERO and self.coulomb == ZERO and self.armature == ZERO and self.time_constant == ZERO

    @property
    def rigid(self) -> bool:
        """No friction and no armature: the accelerations are the rigid links' own.

        Returns
        -------
        bool
            viscous, coulomb and armature all 0.
        """
        return self.viscous == ZERO and self.coulomb == ZERO and self.armature == ZERO

    @property
    def ideal(self) -> bool:
        """Ideal in every item: ideal dynamics, exact angles and exact velocities (the paper's arm).

        Returns
        -------
        bool
        """
        return self.ideal_dynamics and self.resolution == ZERO and self.velocity_output == "exact"


IDEAL = Drive()


DRIVE_PRESETS = ("ideal", "puma560_like")  # the plant's drive presets (scenario key plant.preset)


def load_drive_preset(name: str) -> Drive:
    """The drive preset ``name`` (:data:`DRIVE_PRESETS`) as a :class:`Drive`: ``ideal`` is the paper's arm,
    ``puma560_like`` reads ``puma560_like.toml`` (friction, motor inertia, lag and encoders with provenance).
    Needs ``tomllib`` (Python 3.11+): the FMUs themselves take the drive as parameters and never call this.

    Parameters
    ----------
    name : str
        One of :data:`DRIVE_PRESETS`.

    Returns
    -------
    Drive
        :data:`IDEAL` itself for ``ideal``.

    Raises
    ------
    ValueError
        An unknown name, or a preset file whose values a :class:`Drive` refuses.
    """
    if name not in DRIVE_PRESETS:
        raise ValueError(f"unknown drive preset {name!r} (known: {', '.join(DRIVE_PRESETS)})")
    if name == "ideal":
        return IDEAL
    with open(DATA_FILE.with_name(f"{name}.toml"), "rb") as f:
        raw = tomllib.load(f)
    return Drive(viscous=_triple(raw["friction"]["viscous"], "friction.viscous"),
                 coulomb=_triple(raw["friction"]["coulomb"], "friction.coulomb"),
                 armature=_triple(raw["motor"]["armature"], "motor.armature"),
                 time_constant=_triple(raw["motor"]["time_constant"], "motor.time_constant"),
                 resolution=tuple(math.radians(1.0 / c) for c in _triple(raw["encoder"]["counts_per_degree"],
                                                                           "encoder.counts_per_degree")),
                 velocity_output=raw["encoder"]["velocity_output"])
