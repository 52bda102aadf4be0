"""Computed-torque tracking of a planned reference on our plant, sampled like the NMTF loop.

At t_k = k dt the controller reads q, q' and holds over [t_k, t_k + dt] the torque

    u = sat( D(q) (a_ff + Kp (q_d - q) + Kd (q_d' - q')) + h(q, q') + g(q) ),

with q_d, q_d' the reference at t_k and a_ff = (q_d'(t_k + dt) - q_d'(t_k)) / dt the reference's mean
acceleration over the coming sample (exact for a double integrator under a zero-order hold; the reference is
known in advance). D, h and g come from ``puma_plant.dynamics`` with the payload the controller believes (the
scenario's ``model_payload_*``, as for NMTF), the torque is saturated at the actuator bounds, and the plant is
integrated with ``dynamics.integrate`` (RK4, ``max_step``) and its end stops, exactly as in
``orchestrator.cosim.inprocess.run_inprocess``. After the reference ends the same law holds the target.

Gains (the same for every joint, documented here and in docs/benchmarks.md): Kp = omega^2, Kd = 2 zeta omega
with omega = 40 rad/s and zeta = 1 (critically damped error dynamics e'' + Kd e' + Kp e = 0, 2 % settling
about 5.8 / omega = 0.15 s after a disturbance; omega dt = 0.04 at 1 ms, far inside the sampled loop's
stability limit).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from puma_plant import dynamics, time_grid
from puma_plant.params import Puma600

from .planners import Reference

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Gains:
    omega: float = 40.0  # rad/s, bandwidth of the linearised error dynamics
    zeta: float = 1.0

    @property
    def kp(self) -> float:
        return self.omega * self.omega

    @property
    def kd(self) -> float:
        return 2.0 * self.zeta * self.omega


@dataclass(frozen=True)
class TrackRecord:
    """Samples at t_k like ``inprocess.Record``: q, q' at t_k, u held over [t_k, t_k + dt]."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    saturated: np.ndarray  # bool (n, 3): the law asked for more than the bound


def computed_torque(model: dynamics.ArmModel, q: Vec3, qd: Vec3, q_d, qd_d, a_ff, gains: Gains,
                    u_max: Vec3) -> tuple[Vec3, tuple[bool, bool, bool]]:
    """One sample of the computed-torque law: the saturated torque and which joints saturated."""
    (d11, d12, d13, d22, d23, d33), f = dynamics.mass_and_bias(model, q, qd)
    kp, kd = gains.kp, gains.kd
    v = [a_ff[j] + kp * (q_d[j] - q[j]) + kd * (qd_d[j] - qd[j]) for j in range(3)]
    raw = (d11 * v[0] + d12 * v[1] + d13 * v[2] + f[0], d12 * v[0] + d22 * v[1] + d23 * v[2] + f[1],
           d13 * v[0] + d23 * v[1] + d33 * v[2] + f[2])
    u = tuple(min(max(r, -m), m) for r, m in zip(raw, u_max, strict=True))
    return u, tuple(abs(r) > m for r, m in zip(raw, u_max, strict=True))  # type: ignore[return-value]


def track(plant: Puma600, believed: Puma600, ref: Reference, q0: Vec3, qd0: Vec3, sample_period: float,
          t_end: float, gains: Gains = Gains(), max_step: float = 1e-3) -> TrackRecord:
    """Simulate computed-torque tracking of ``ref`` to t_end."""
    plant_model = dynamics.ArmModel.from_params(plant)
    ctrl_model = dynamics.ArmModel.from_params(believed)
    dt = sample_period
    n = time_grid.samples(t_end, dt)
    t = np.arange(n) * dt
    q, qd, u = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    sat = np.zeros((n, 3), dtype=bool)
    x = (*q0, *qd0)
    nxt = ref.sample(0.0)
    for k in range(n):
        now, nxt = nxt, ref.sample((k + 1) * dt)
        a_ff = (nxt[1] - now[1]) / dt
        uk, sk = computed_torque(ctrl_model, x[:3], x[3:], now[0], now[1], a_ff, gains, believed.u_max)
        q[k], qd[k], u[k], sat[k] = x[:3], x[3:], uk, sk
        x = dynamics.integrate(plant_model, x, uk, dt, max_step)
        x, _ = dynamics.clamp_to_range(x, plant.q_min, plant.q_max)
    return TrackRecord(t, q, qd, u, sat)


def step_seconds(believed: Puma600, rec: TrackRecord, ref: Reference, sample_period: float,
                 gains: Gains = Gains()) -> tuple[list[float], list[float]]:
    """Wall time per sample of (reference evaluation, computed-torque law), replayed on a recorded run."""
    model = dynamics.ArmModel.from_params(believed)
    t_ref, t_law = [], []
    for k in range(rec.t.size):
        t0 = time.perf_counter()
        now = ref.sample(rec.t[k])
        t1 = time.perf_counter()
        computed_torque(model, tuple(rec.q[k]), tuple(rec.qd[k]), now[0], now[1], now[2], gains, believed.u_max)
        t2 = time.perf_counter()
        t_ref.append(t1 - t0)
        t_law.append(t2 - t1)
    return t_ref, t_law
