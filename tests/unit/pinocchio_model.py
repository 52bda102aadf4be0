"""Test-only helper: a pinocchio model of PUMA 600 joints 1-3 built from the same ``Puma600`` data.

Pinocchio is the independent oracle for the closed-form dynamics in ``puma_plant.dynamics``; nothing in
here reuses the lumped constants of ``ArmModel``.

Standard DH: ``0T3 = Rz(q1) L1 Rz(q2) L2 Rz(q3) L3`` with the link transform ``Li = Tz(di) Tx(ai) Rx(alphai)``.
In pinocchio a revolute joint about its local z rotates *after* its placement in the parent joint frame, so
joint i sits at ``L(i-1)`` in joint i-1's frame (identity for joint 1, in the base frame 0), and body i, whose
data are given in DH frame i, is attached to joint i with the placement ``Li``.

Link inertia from Paul's pseudo-inertia diagonal (Jxx, Jyy, Jzz) = (int x^2 dm, int y^2 dm, int z^2 dm) about
the frame origin (products zero): inertia about the origin diag(Jyy + Jzz, Jxx + Jzz, Jxx + Jyy), moved to the
centre of mass c with the parallel-axis theorem, ``I_c = I_o - m (|c|^2 E - c c^T)``. The payload is a point
mass at (0, 0, offset) in frame 3, added to link 3 with pinocchio's ``Inertia`` addition.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from puma_plant.params import Link, Puma600


def dh_link_transform(link: Link) -> pin.SE3:
    """``Tz(d) Tx(a) Rx(alpha)``: rotation Rx(alpha), translation (a, 0, d)."""
    ca, sa = np.cos(link.alpha), np.sin(link.alpha)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([link.a, 0.0, link.d]))


def link_inertia(link: Link) -> pin.Inertia:
    """Spatial inertia of one link in its own DH frame, from mass, centre of mass and second moments."""
    jxx, jyy, jzz = link.second_moments
    c = np.array(link.com)
    i_origin = np.diag([jyy + jzz, jxx + jzz, jxx + jyy])
    i_com = i_origin - link.mass * (c @ c * np.eye(3) - np.outer(c, c))
    return pin.Inertia(link.mass, c, i_com)


def pseudo_inertia_matrix(link: Link) -> np.ndarray:
    """Paul's 4x4 pseudo-inertia J = int [r; 1][r; 1]^T dm of one link (products of inertia zero)."""
    m = link.mass
    mc = m * np.array(link.com)
    j = np.zeros((4, 4))
    j[:3, :3] = np.diag(link.second_moments)
    j[:3, 3] = j[3, :3] = mc
    j[3, 3] = m
    return j


def payload_inertia(p: Puma600) -> pin.Inertia:
    """The point-mass payload on z3, in frame 3."""
    return pin.Inertia(p.payload.mass, np.array([0.0, 0.0, p.payload.offset]), np.zeros((3, 3)))


def build_model(p: Puma600) -> pin.Model:
    """Pinocchio model: three revolute-z joints, DH placements, link inertias, payload on link 3."""
    model = pin.Model()
    model.name = "puma600_j123"
    parent, placement = 0, pin.SE3.Identity()
    for i, link in enumerate(p.links, start=1):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i}")
        inertia = link_inertia(link)
        if i == 3:
            inertia = inertia + payload_inertia(p)
        link_tf = dh_link_transform(link)
        model.appendBodyToJoint(jid, inertia, link_tf)
        parent, placement = jid, link_tf
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p.gravity]), np.zeros(3))
    return model


class PinocchioArm:
    """D, h, g (and energies) from pinocchio for a given ``Puma600``."""

    def __init__(self, p: Puma600) -> None:
        self.params = p
        self.model = build_model(p)
        self.data = self.model.createData()
        self._zero = np.zeros(self.model.nv)

    def mass_matrix(self, q) -> np.ndarray:
        m = pin.crba(self.model, self.data, np.asarray(q, dtype=float)).copy()
        return np.triu(m) + np.triu(m, 1).T  # crba fills the upper triangle

    def gravity(self, q) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)).copy()

    def coriolis(self, q, qd) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        rnea = pin.rnea(self.model, self.data, q, np.asarray(qd, dtype=float), self._zero).copy()
        return rnea - self.gravity(q)

    def dh_frames(self, q) -> list[np.ndarray]:
        """Homogeneous 0T1, 0T2, 0T3 (joint frame after rotation, times the link transform Li)."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return [(self.data.oMi[i] * dh_link_transform(link)).homogeneous for i, link in enumerate(self.params.links, 1)]

    def kinetic_energy(self, q, qd) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, np.asarray(q, float), np.asarray(qd, float)))

    def potential_energy(self, q) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, np.asarray(q, dtype=float)))
