"""``puma_plant.params``: the TOML data file read into SI units and radians, and what it refuses."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib

import pytest
from puma_plant.params import DATA_FILE, Payload, Puma600, load_puma600

P = load_puma600()

# Tables II and III as docs/model.md reads them (angles in degrees here): (d, a, alpha, range, mass, com, moments)
EXPECTED_LINKS = [
    (0.0, 0.0, -90.0, (-160.0, 160.0), 2.27, (0.0, 0.0, 0.075), (0.00376, 0.00376, 0.0169)),
    (0.1495, 0.432, 0.0, (-225.0, 45.0), 15.91, (-0.216, 0.0, 0.0), (0.9897, 0.1237, 0.1237)),
    (0.0, 0.0, 90.0, (-45.0, 225.0), 11.38, (0.0, 0.0, 0.218), (0.0074, 0.0074, 0.7067)),
]


@pytest.mark.parametrize(("i", "expected"), list(enumerate(EXPECTED_LINKS)), ids=["link1", "link2", "link3"])
def test_links_in_si_and_radians(i, expected):
    link = P.links[i]
    d, a, alpha_deg, (lo_deg, hi_deg), mass, com, moments = expected
    assert (link.d, link.a, link.mass) == (d, a, mass)
    assert link.alpha == pytest.approx(alpha_deg * math.pi / 180.0, rel=1e-15, abs=1e-15)
    assert (link.q_min, link.q_max) == pytest.approx((lo_deg * math.pi / 180.0, hi_deg * math.pi / 180.0), rel=1e-15)
    assert link.com == com
    assert link.second_moments == moments
    assert all(isinstance(v, float) for v in (link.d, link.a, link.alpha, link.mass, *link.com, *link.second_moments))


def test_links_match_the_toml_file():
    """Every number comes from puma600.toml; only angles are converted (degrees -> radians)."""
    with open(DATA_FILE, "rb") as f:
        raw = tomllib.load(f)
    for link, row in zip(P.links, raw["link"], strict=True):
        assert link.alpha == math.radians(row["alpha_deg"])
        assert (link.q_min, link.q_max) == tuple(math.radians(v) for v in row["range_deg"])
        assert (link.d, link.a, link.mass) == (row["d"], row["a"], row["mass"])
        assert list(link.com) == row["com"] and list(link.second_moments) == row["second_moments"]
    assert P.gravity == raw["gravity"] == 9.81
    assert P.payload == Payload(mass=raw["payload"]["mass"], offset=raw["payload"]["offset"])
    assert P.full_load_mass == raw["payload"]["full_load_mass"]
    assert list(P.u_max) == raw["actuators"]["u_max"]


def test_scalars_and_derived_ranges():
    assert P.gravity == 9.81
    assert P.payload == Payload(mass=0.0, offset=0.433)
    assert P.full_load_mass == 2.25
    assert P.u_max == (300.0, 400.0, 200.0)
    assert P.q_min == tuple(link.q_min for link in P.links)
    assert P.q_max == tuple(link.q_max for link in P.links)
    assert all(lo < hi for lo, hi in zip(P.q_min, P.q_max, strict=True))


def test_link2_second_moment_is_consistent_with_a_uniform_rod():
    """docs/model.md's check of the reading of Table III: m2 (a2^2/12 + 0.216^2) = int x^2 dm = 0.9897 kg m^2."""
    l2 = P.links[1]
    assert l2.mass * (l2.a**2 / 12 + l2.com[0] ** 2) == pytest.approx(l2.second_moments[0], abs=5e-5)


def test_every_second_moment_bounds_its_centre_of_mass_term():
    """int x^2 dm >= m xbar^2 (Cauchy-Schwarz): a pseudo-inertia must be positive semidefinite."""
    for link in P.links:
        for moment, c in zip(link.second_moments, link.com, strict=True):
            assert moment >= link.mass * c * c


# --------------------------------------------------------------------------------------------------------------
# with_payload


@pytest.mark.parametrize("mass", [-1e-9, -2.25, math.nan, math.inf, -math.inf])
def test_with_payload_rejects_bad_mass(mass):
    with pytest.raises(ValueError, match="payload mass"):
        P.with_payload(mass)


@pytest.mark.parametrize("offset", [math.nan, math.inf, -math.inf])
def test_with_payload_rejects_bad_offset(offset):
    with pytest.raises(ValueError, match="payload offset"):
        P.with_payload(2.25, offset)


@pytest.mark.parametrize(
    ("mass", "offset", "expected"),
    [
        (0.0, None, Payload(0.0, 0.433)),
        (2.25, None, Payload(2.25, 0.433)),
        (2.25, 0.3, Payload(2.25, 0.3)),
        (1, -0.05, Payload(1.0, -0.05)),
    ],
)
def test_with_payload_returns_a_new_arm(mass, offset, expected):
    q = P.with_payload(mass, offset)
    assert q.payload == expected
    assert isinstance(q.payload.mass, float)
    assert dataclasses.replace(q, payload=P.payload) == P  # nothing else changed
    assert load_puma600().payload == P.payload == Payload(0.0, 0.433)  # the original is untouched


def test_parameters_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.gravity = 0.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.links[0].mass = 0.0  # type: ignore[misc]
    assert isinstance(P, Puma600)


# --------------------------------------------------------------------------------------------------------------
# Data files the closed-form dynamics cannot represent are rejected


def _edit_link(text: str, link: int, key: str, value: str) -> str:
    """Set ``key = value`` in the ``link``-th (1-based) [[link]] table of the TOML text."""
    head, *tables = re.split(r"(?m)^(?=\[\[link\]\])", text)
    tables[link - 1], n = re.subn(rf"(?m)^{key} = [^#\n]*", f"{key} = {value} ", tables[link - 1], count=1)
    assert n == 1, (link, key)
    return head + "".join(tables)


def _drop_link(text: str, link: int) -> str:
    head, *tables = re.split(r"(?m)^(?=\[\[link\]\])", text)
    last = tables[-1]
    tail_at = last.index("\n[payload]")  # the last [[link]] table runs up to [payload]
    tables[-1], tail = last[:tail_at], last[tail_at:]
    del tables[link - 1]
    return head + "".join(tables) + tail


def test_unedited_copy_loads_identically(tmp_path):
    """Control for the rejection tests: a verbatim copy (through the editing helpers) loads as the original."""
    path = tmp_path / "copy.toml"
    path.write_text(_edit_link(DATA_FILE.read_text(), 2, "mass", "15.91"))
    assert load_puma600(path) == P


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        pytest.param(lambda t: _edit_link(t, 1, "alpha_deg", "90.0"), "link 1 alpha_deg must be -90.0", id="alpha1"),
        pytest.param(lambda t: _edit_link(t, 2, "alpha_deg", "-90.0"), "link 2 alpha_deg must be 0.0", id="alpha2"),
        pytest.param(lambda t: _edit_link(t, 3, "alpha_deg", "-90.0"), "link 3 alpha_deg must be 90.0", id="alpha3"),
        pytest.param(lambda t: _edit_link(t, 3, "alpha_deg", "90.5"), "link 3 alpha_deg", id="alpha3-off-by-half"),
        pytest.param(lambda t: _edit_link(t, 1, "d", "0.1"), "link 1 must have d = a = 0", id="d1"),
        pytest.param(lambda t: _edit_link(t, 3, "a", "0.02"), "link 3 must have d = a = 0", id="a3"),
        pytest.param(lambda t: _edit_link(t, 2, "com", "[-0.216, 0.0]"), "link 2 com must have 3", id="com-2"),
        pytest.param(lambda t: _drop_link(t, 3), "expected 3 links", id="two-links"),
    ],
)
def test_unsupported_data_file_is_rejected(tmp_path, edit, match):
    path = tmp_path / "bad.toml"
    path.write_text(edit(DATA_FILE.read_text()))
    with pytest.raises(ValueError, match=match):
        load_puma600(path)


def test_with_payload_keeps_the_data_files_offset(tmp_path):
    path = tmp_path / "offset.toml"
    text = DATA_FILE.read_text()
    assert text.count("\noffset = 0.433 ") == 1
    path.write_text(text.replace("\noffset = 0.433 ", "\noffset = 0.5 "))
    p = load_puma600(path)
    assert p.payload == Payload(0.0, 0.5)
    assert p.with_payload(2.25).payload == Payload(2.25, 0.5)
