"""Closed-loop proof before any co-simulation: the pure controller on the pure plant, 1 ms zero-order hold.

Paper, Table IV (lambda = 100, dt = 1 ms, no load), the full-load case II of Fig. 8 and case II at Table V's other
weights of time. Every case must reach rest at the target and stay there, keep every torque within its bound,
hand every joint to PI at once with no torque near a bound from then on, and (Table IV cases) settle in the 2 %
band within +-35 % of the paper's settling time. The measured figures are recorded as properties.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from nmtf_controller import nmtf
from puma_plant.params import load_puma600

from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.metrics import REST_ANGLE, REST_SPEED, move_metrics

T_END = 1.0  # s
HOLD = 0.2  # s: the arm must still be at rest over the last HOLD seconds
TABLE_V = (10.0, 1000.0, 1e5)  # N m: Table V's other weights of time (case II)

CASES = {
    # name: (q0 deg, q_target deg, payload kg, paper settling time s or None)
    "case-i": ((60.0, -80.0, 80.0), (40.0, -90.0, 90.0), 0.0, 0.11),
    "case-ii": ((45.0, -30.0, 150.0), (0.0, -60.0, 210.0), 0.0, 0.19),
    "case-iii": ((-45.0, 45.0, 60.0), (0.0, -45.0, 150.0), 0.0, 0.31),
    "case-ii-full-load": ((45.0, -30.0, 150.0), (0.0, -60.0, 210.0), 2.25, None),
}


def _rad(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(math.radians(x) for x in v)  # type: ignore[return-value]


@functools.cache
def _simulate(name: str, lam: float = 100.0):
    q0_deg, qf_deg, payload, paper_ts = CASES[name]
    arm = load_puma600().with_payload(payload)
    cfg = nmtf.default_config(arm, _rad(qf_deg), lam=lam)
    rec = run_inprocess(arm, arm, cfg, _rad(q0_deg), (0.0, 0.0, 0.0), T_END)
    m = move_metrics(rec.t, rec.q, rec.qd, rec.u, np.array(cfg.q_target), cfg.lam, np.array(arm.u_max), rec.mode)
    return name, arm, cfg, rec, m, paper_ts


@pytest.fixture(params=[*CASES, *(f"case-ii@{lam:g}" for lam in TABLE_V)])
def run(request):
    name, _, lam = request.param.partition("@")
    return _simulate(name, float(lam) if lam else 100.0)


def test_reaches_rest_and_stays(run, record_property):
    name, _, cfg, rec, m, _ = run
    for key, value in m.as_dict().items():
        record_property(key, value)
    assert not math.isnan(m.time_to_rest), f"{name}: never at rest for good"
    tail = rec.t >= T_END - HOLD
    assert np.all(np.abs(rec.q[tail] - np.array(cfg.q_target)) <= REST_ANGLE)
    assert np.all(np.abs(rec.qd[tail]) <= REST_SPEED)


def test_torque_within_bounds(run):
    _, arm, cfg, rec, _, _ = run
    assert np.all(rec.u <= np.array(cfg.u_max) + 1e-12)
    assert np.all(rec.u >= np.array(cfg.u_min) - 1e-12)
    assert np.all(np.abs(rec.u) <= np.array(arm.u_max) + 1e-12)


def test_every_joint_hands_off_to_pi(run):
    _, _, _, rec, m, _ = run
    assert not any(math.isnan(t) for t in m.handoff_time)
    # latched: once a joint is in PI it stays there
    for j in range(3):
        first = np.flatnonzero(rec.mode[:, j] == nmtf.PI)[0]
        assert np.all(rec.mode[first:, j] == nmtf.PI)


def test_every_joint_hands_off_at_once_and_the_pi_never_saturates(run):
    """The end game hands every joint to PI at the same sample; from then on no torque reaches a bound."""
    _, arm, _, rec, m, _ = run
    assert len(set(m.handoff_time)) == 1
    after = rec.mode[:, 0] == nmtf.PI
    assert np.all(np.abs(rec.u[after]) < 0.9 * np.array(arm.u_max))


@pytest.mark.parametrize("case", [name for name, c in CASES.items() if c[3] is not None])
def test_settling_time_near_the_papers(case):
    """Table IV cases only: the paper prints no settling time for the full-load case (Fig. 8)."""
    name, _, _, _, m, paper_ts = _simulate(case)
    assert abs(m.settling_time_2pct / paper_ts - 1.0) <= 0.35, (
        f"{name}: 2 % settling {m.settling_time_2pct:.3f} s against the paper's {paper_ts} s"
    )
