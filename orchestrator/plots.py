"""Figures in the style of the paper: Fig. 7/8 (angles and torques against time) and Figs. 1-3 (phase plane).

Degrees are used on the axes (an edge); the data passed in is SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from nmtf_controller import switching

COLORS = ("tab:blue", "tab:orange", "tab:green")


def response_figure(
    path: Path,
    t: np.ndarray,
    q: np.ndarray,
    u: np.ndarray,
    q_target: Sequence[float],
    handoff: Sequence[float],
    title: str,
) -> Path:
    """Joint angles (deg) and torques (N m) against time, the hand-off to PI marked per joint."""
    fig, (ax_q, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5))
    for j in range(3):
        ax_q.plot(t, np.degrees(q[:, j]), color=COLORS[j], label=f"joint {j + 1}")
        ax_q.axhline(math.degrees(q_target[j]), color=COLORS[j], lw=0.6, ls=":")
        ax_u.step(t, u[:, j], where="post", color=COLORS[j], lw=0.9, label=f"u[{j + 1}]")
        if math.isfinite(handoff[j]):
            for ax in (ax_q, ax_u):
                ax.axvline(handoff[j], color=COLORS[j], lw=0.8, ls="--")
    ax_q.set_ylabel("joint angle (deg)")
    ax_q.set_title(f"{title}\n(a) responses; dashed: hand-off to PI")
    ax_q.legend(loc="best", fontsize=8)
    ax_u.set_ylabel("torque (N m)")
    ax_u.set_xlabel("time (s)")
    ax_u.set_title("(b) control input")
    ax_u.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def phase_plane_figure(
    path: Path,
    problems: Sequence[switching.JointProblem],
    z_p: np.ndarray,
    z_v: np.ndarray,
    title: str,
) -> Path:
    """Per joint: the regions of the law (u_max, 0, u_min) at the first sample, their boundaries being the
    switching curves of Figs. 1-3, and the trajectory (q - q_f, q') over them."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    cmap = ListedColormap(["#f4b6b6", "#f2f2f2", "#b6c8f4"])  # u_min, coast, u_max
    for j, ax in enumerate(axes):
        p = problems[j]
        zp, zv = z_p[:, j], z_v[:, j]
        span_p = max(abs(zp).max(), 1e-3) * 1.3
        span_v = max(abs(zv).max(), 1e-3) * 1.3
        gp, gv = np.linspace(-span_p, span_p, 241), np.linspace(-span_v, span_v, 241)
        region = np.zeros((gv.size, gp.size))
        for a, v in enumerate(gv):
            for b, z in enumerate(gp):
                try:
                    u = switching.control(z, v, p)
                except switching.NoAuthorityError:
                    u = 0.0
                region[a, b] = np.sign(u)
        ax.pcolormesh(np.degrees(gp), np.degrees(gv), region, cmap=cmap, vmin=-1, vmax=1, shading="auto")
        ax.contour(np.degrees(gp), np.degrees(gv), region, levels=[-0.5, 0.5], colors="k", linewidths=0.7)
        ax.plot(np.degrees(zp), np.degrees(zv), color=COLORS[j], lw=1.2)
        ax.plot(np.degrees(zp[0]), np.degrees(zv[0]), "o", color=COLORS[j])
        ax.axhline(0, color="grey", lw=0.5)
        ax.axvline(0, color="grey", lw=0.5)
        ax.set_xlabel(f"q{j + 1} - q{j + 1},f (deg)")
        ax.set_ylabel(f"dq{j + 1}/dt (deg/s)")
        ax.set_title(f"joint {j + 1}: case {switching.case(p)}, lambda_j = {p.lam:.3g} N m", fontsize=9)
    fig.suptitle(f"{title}: switching curves at the first sample (red u_min, grey coast, blue u_max)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
