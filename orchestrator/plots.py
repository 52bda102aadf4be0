"""Figures in the style of the paper: Fig. 7/8 (angles and torques against time) and Figs. 1-3 (phase plane).

Degrees are used on the axes (an edge); the data passed in is SI. matplotlib is imported where a figure is
drawn: a :class:`Renderer` started before a run imports it in a process of its own, while the run goes on.
"""

from __future__ import annotations

import math
import os
import pickle
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from nmtf_controller import switching

if TYPE_CHECKING:
    from matplotlib.figure import Figure

COLORS = ("tab:blue", "tab:orange", "tab:green")
Job = tuple[Path, Callable[[], Path]]  # a figure's file and the call that draws it there


def _can_fork() -> bool:
    return hasattr(os, "fork") and threading.active_count() == 1


class Renderer:
    """Draws a run's figures in a process forked before the run (POSIX, a single-threaded process), so that
    importing matplotlib (0.3 s) overlaps the co-simulation and the figures are drawn side by side (:func:`draw`).
    Elsewhere, or if that process fails, :meth:`finish` draws them here. Use it as a context manager."""

    def __init__(self) -> None:
        self._pid, self._pipe = 0, -1
        if _can_fork():
            read, write = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(write)
                _serve(read)  # never returns
            os.close(read)
            self._pid, self._pipe = pid, write

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.finish([])

    def finish(self, jobs: Sequence[Job]) -> list[Path]:
        """Draw ``jobs`` and wait for them; return their files."""
        if self._pid == 0:
            return draw(jobs)
        pid, pipe, self._pid, self._pipe = self._pid, self._pipe, 0, -1
        try:
            with os.fdopen(pipe, "wb") as f:
                pickle.dump(list(jobs), f, protocol=pickle.HIGHEST_PROTOCOL)
        except (OSError, pickle.PicklingError, TypeError, AttributeError):
            os.waitpid(pid, 0)
            return draw(jobs)
        _, status = os.waitpid(pid, 0)
        return [path for path, _ in jobs] if status == 0 else draw(jobs)


def _serve(pipe: int) -> None:
    """The renderer process: import matplotlib, then draw what arrives on ``pipe`` (nothing at EOF), and leave
    without running the parent's exit handlers; exit status 0 only if every figure was drawn."""
    code = 1
    try:
        _agg()  # matplotlib imported once, before the first figure arrives
        with os.fdopen(pipe, "rb") as f:
            data = f.read()
        draw(pickle.loads(data) if data else [])
        code = 0
    finally:
        os._exit(code)


def draw(jobs: Sequence[Job]) -> list[Path]:
    """Draw every figure; where this process can fork (POSIX, one thread), all but the first in child processes
    at the same time (each costs 0.1-0.3 s of matplotlib). A child that fails is drawn again here, so its error
    is raised where it can be read."""
    if len(jobs) < 2 or not _can_fork():
        return [draw_one() for _, draw_one in jobs]
    children = []
    for _, draw_one in jobs[1:]:
        pid = os.fork()
        if pid == 0:  # the child draws one figure and leaves without running the parent's exit handlers
            code = 1
            try:
                draw_one()
                code = 0
            finally:
                os._exit(code)
        children.append(pid)
    out = [jobs[0][1]()]
    for pid, (path, draw_one) in zip(children, jobs[1:], strict=True):
        _, status = os.waitpid(pid, 0)
        out.append(path if status == 0 else draw_one())
    return out


def shown_until(t: np.ndarray, rest: float, handoff: Sequence[float]) -> float:
    """Where a figure's time axis ends: at rest (or the last hand-off) plus a margin; the CSV has the rest."""
    last = rest if math.isfinite(rest) else max((h for h in handoff if math.isfinite(h)), default=math.nan)
    if not math.isfinite(last):
        return float(t[-1])
    return float(min(t[-1], last * 1.25 + 0.05))


def response_figure(
    path: Path,
    t: np.ndarray,
    q: np.ndarray,
    u: np.ndarray,
    q_target: Sequence[float],
    handoff: Sequence[float],
    title: str,
    u_max: Sequence[float] = (math.inf,) * 3,
    rest: float = math.nan,
    reversals: Sequence[int] | None = None,
) -> Path:
    """Joint angles (deg) and torques (N m) against time until the arm is at rest (plus a margin): the targets,
    the torque bounds, each joint's hand-off to PI (dashed) and the time to rest (black)."""
    fig = _figure((8, 6.5))
    ax_q, ax_u = fig.subplots(2, 1, sharex=True)
    end = shown_until(t, rest, handoff)
    shown = t <= end + 1e-12
    for j in range(3):
        label = f"joint {j + 1}"
        ax_q.plot(t[shown], np.degrees(q[shown, j]), color=COLORS[j], label=label)
        ax_q.axhline(math.degrees(q_target[j]), color=COLORS[j], lw=0.6, ls=":")
        ax_u.step(t[shown], u[shown, j], where="post", color=COLORS[j], lw=0.9, label=label)
        if math.isfinite(u_max[j]):
            for sign in (1.0, -1.0):
                ax_u.axhline(sign * u_max[j], color=COLORS[j], lw=0.6, ls=(0, (6, 3)), alpha=0.7)
        if math.isfinite(handoff[j]):
            for ax in (ax_q, ax_u):
                ax.axvline(handoff[j], color=COLORS[j], lw=0.8, ls="--")
    if math.isfinite(rest):
        for ax in (ax_q, ax_u):
            ax.axvline(rest, color="k", lw=0.9, ls="-.")
    marks = "dashed: hand-off to PI" + (f"; dash-dot: at rest ({rest:.3g} s)" if math.isfinite(rest) else "")
    chatter = "" if reversals is None else "; torque reversals " + " / ".join(str(v) for v in reversals)
    ax_q.set_title(f"{title}\n(a) joint angles, dotted: targets; {marks}", fontsize=10)
    ax_q.set_ylabel("joint angle (deg)")
    ax_q.legend(loc="upper right", fontsize=8)
    ax_u.set_title(f"(b) torques, thin dashed: ±u_max{chatter}", fontsize=10)
    ax_u.set_ylabel("torque (N m)")
    ax_u.set_xlabel("time (s)")
    ax_u.set_xlim(float(t[0]), end)
    ax_u.legend(loc="upper right", fontsize=8)
    fig.subplots_adjust(left=0.1, right=0.97, top=0.9, bottom=0.08, hspace=0.3)  # fixed: no layout pass
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def phase_plane_figure(
    path: Path,
    problems: Sequence[switching.JointProblem],
    z_p: np.ndarray,
    z_v: np.ndarray,
    title: str,
    mode: np.ndarray | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Path:
    """Per joint: the regions of the law (u_max, 0, u_min) for the parameters of the first sample, their
    boundaries being the switching curves of Figs. 1-3, and the trajectory (q - q_f, q') over them: the NMTF part
    solid, the PI part dotted, the start (o), the hand-off (square) and the end (x); an inset shows the hand-off
    box (b_p, b_v) to scale with the trajectory's end game."""
    fig = _figure((14, 4.8))
    axes = fig.subplots(1, 3)
    from matplotlib.colors import ListedColormap  # here: as in _agg (matplotlib is loaded by now)
    from matplotlib.patches import Rectangle  # here: as in _agg

    cmap = ListedColormap(["#f4b6b6", "#f2f2f2", "#b6c8f4"])  # u_min, coast, u_max
    for j, ax in enumerate(axes):
        p = problems[j]
        zp, zv = np.degrees(z_p[:, j]), np.degrees(z_v[:, j])
        span_p = max(abs(zp).max(), 0.06) * 1.3
        span_v = max(abs(zv).max(), 0.06) * 1.3
        gp, gv = np.linspace(-span_p, span_p, 241), np.linspace(-span_v, span_v, 241)
        region = np.array(switching.region_map(p, np.radians(gp).tolist(), np.radians(gv).tolist()), dtype=float)
        ax.imshow(region, cmap=cmap, vmin=-1, vmax=1, origin="lower", extent=(-span_p, span_p, -span_v, span_v),
                  aspect="auto", interpolation="nearest")
        ax.contour(gp, gv, region, levels=[-0.5, 0.5], colors="k", linewidths=0.7)
        pi_from = len(zp)
        if mode is not None and np.any(mode[:, j] > 0):
            pi_from = int(np.flatnonzero(mode[:, j] > 0)[0])
        ax.plot(zp[:pi_from + 1], zv[:pi_from + 1], color=COLORS[j], lw=1.2, label="NMTF")
        if pi_from < len(zp):
            ax.plot(zp[pi_from:], zv[pi_from:], color=COLORS[j], lw=1.2, ls=":", label="PI")
            ax.plot(zp[pi_from], zv[pi_from], "s", color=COLORS[j], ms=5, mfc="white", label="hand-off")
        ax.plot(zp[0], zv[0], "o", color=COLORS[j], label="start")
        ax.plot(zp[-1], zv[-1], "x", color="k", ms=6, label="end")
        ax.axhline(0, color="grey", lw=0.5)
        ax.axvline(0, color="grey", lw=0.5)
        ax.set_xlabel(f"q{j + 1} - q{j + 1},f (deg)")
        ax.set_ylabel(f"dq{j + 1}/dt (deg/s)")
        ax.set_title(f"joint {j + 1}: case {switching.case(p)}, lambda_j = {p.lam:.3g} N m", fontsize=9)
        if j == 0:
            fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=5, fontsize=8, frameon=False)
        if box is not None:
            bp, bv = math.degrees(box[0][j]), math.degrees(box[1][j])
            inset = ax.inset_axes((0.63, 0.6, 0.35, 0.35))
            inset.add_patch(Rectangle((-bp, -bv), 2 * bp, 2 * bv, fill=False, ec="k", lw=0.8))
            inset.plot(zp, zv, color=COLORS[j], lw=0.8)
            inset.plot(zp[-1], zv[-1], "x", color="k", ms=4)
            inset.set_xlim(-3 * bp, 3 * bp)
            inset.set_ylim(-3 * bv, 3 * bv)
            inset.set_xticks([])
            inset.set_yticks([])
            inset.set_xlabel(f"box ±{bp:.2g}°, ±{bv:.2g}°/s; view ±3 boxes", fontsize=6, labelpad=1)
    fig.suptitle(f"{title}: the switching curves for the first sample's parameters (red u_min, grey coast, blue "
                 "u_max); the law recomputes them at every sample, so the trajectory may cross them", fontsize=10)
    fig.subplots_adjust(left=0.05, right=0.99, top=0.84, bottom=0.17, wspace=0.28)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def pareto_front(points: Sequence[tuple[float, float]]) -> list[bool]:
    """For each (time, fuel): True if no other point is at least as good in both and better in one."""
    return [not any(t2 <= t and f2 <= f and (t2 < t or f2 < f) for t2, f2 in points) for t, f in points]


def tradeoff_figure(path: Path, groups: dict[str, Sequence[tuple[float, float, float]]], title: str,
                    optimum: Sequence[tuple[float, float, float]] = ()) -> Path:
    """The time-fuel trade-off of a lambda sweep, one curve per group (label -> (lambda, time to rest, fuel to
    rest) per point; a group per combination of the other swept keys, such as each law): each point labelled with
    its lambda, the Pareto-efficient ones (within their group) filled, the dominated ones hollow; and, when it was
    computed (``--optimum``), the coupled optimum's (T_opt, fuel) per lambda beside them."""
    fig = _figure((6.5, 4.5))
    ax = fig.subplots()
    for i, (label, points) in enumerate(groups.items()):
        color = COLORS[i % len(COLORS)] if i < 2 else f"C{i + 1}"  # COLORS[2] is the optimum's
        done = sorted((lam, t, fuel) for lam, t, fuel in points if math.isfinite(t) and math.isfinite(fuel))
        efficient = pareto_front([(t, fuel) for _, t, fuel in done])
        ax.plot([t for _, t, _ in done], [fuel for _, _, fuel in done], "-", color=color, linewidth=1, label=label)
        for (lam, t, fuel), best in zip(done, efficient, strict=True):
            ax.plot([t], [fuel], "o", color=color, markerfacecolor=color if best else "white")
            ax.annotate(f"λ = {lam:g}", (t, fuel), textcoords="offset points", xytext=(5, 5), fontsize=8)
    opt = sorted((lam, t, fuel) for lam, t, fuel in optimum if math.isfinite(t) and math.isfinite(fuel))
    if opt:
        ax.plot([t for _, t, _ in opt], [fuel for _, _, fuel in opt], "s--", color=COLORS[2], markersize=4,
                label="coupled optimum")
    ax.plot([], [], "o", color="grey", markerfacecolor="white", label="dominated (another λ is better in both)")
    ax.legend(fontsize=8)
    ax.set_xlabel("time to rest (s)")
    ax.set_ylabel("fuel to rest, ∫Σ|u| dt (N m s)")
    ax.set_title(f"{title}: time against fuel, one point per lambda", fontsize=10)
    fig.subplots_adjust(left=0.13, right=0.95, top=0.9, bottom=0.12)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def study_figure(path: Path, time_to_rest: np.ndarray, cost: np.ndarray, fuel: np.ndarray, title: str) -> Path:
    """A study's distributions: histograms of time to rest and of J (points at rest), and fuel against time to
    rest, one dot per point."""
    fig = _figure((13.0, 4.2))
    axes = fig.subplots(1, 3)
    rest = np.isfinite(time_to_rest)
    for ax, values, label in ((axes[0], time_to_rest, "time to rest (s)"), (axes[1], cost, "J to rest (N m s)")):
        finite = values[np.isfinite(values)]
        if finite.size:
            ax.hist(finite, bins=min(40, max(5, int(np.sqrt(finite.size)))), color=COLORS[0], alpha=0.8)
            ax.axvline(float(np.median(finite)), color="k", linestyle="--", linewidth=1, label="median")
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("points")
    both = rest & np.isfinite(fuel)
    axes[2].plot(time_to_rest[both], fuel[both], "o", markersize=3, color=COLORS[1], alpha=0.7)
    axes[2].set_xlabel("time to rest (s)")
    axes[2].set_ylabel("fuel to rest, ∫Σ|u| dt (N m s)")
    fig.suptitle(f"{title}; {int(rest.sum())} reached rest", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.14, wspace=0.28)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


GroupData = dict[str, dict[str, np.ndarray]]  # group label -> "J", "ratio", "time", "size", "index": one per point


def _ecdf(ax, values: np.ndarray, label: str, color: str) -> None:
    finite = np.sort(values[np.isfinite(values)])
    if finite.size:  # from 0 at the smallest value up to 1
        ax.step(np.concatenate([finite[:1], finite]), np.arange(finite.size + 1) / finite.size, where="post",
                color=color, label=label)


def cdf_figure(path: Path, groups: GroupData, title: str) -> Path:
    """Per group, the empirical CDFs of J / J_opt (of J where no optimum was solved) and of the time to rest, one
    colour and label per group (points that never came to rest are missing from the curves: the legend counts
    them)."""
    fig = _figure((12.0, 4.4))
    axes = fig.subplots(1, 2)
    with_opt = any(np.isfinite(g["ratio"]).any() for g in groups.values())
    for i, (label, g) in enumerate(groups.items()):
        color = COLORS[i % len(COLORS)]
        rest = int(np.isfinite(g["time"]).sum())
        name = f"{label} ({rest} / {g['time'].size} at rest)"
        _ecdf(axes[0], g["ratio"] if with_opt else g["J"], name, color)
        _ecdf(axes[1], g["time"], name, color)
    axes[0].set_xlabel("J / J_opt (the move's coupled optimum)" if with_opt else "J to rest (N m s)")
    axes[1].set_xlabel("time to rest (s)")
    for ax in axes:
        ax.set_ylabel("share of points")
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a curve at all (none where no point came to rest)
            ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.9, bottom=0.13, wspace=0.22)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def scatter_figure(path: Path, groups: GroupData, title: str, outliers: int = 3) -> Path:
    """Each point's J / J_opt (J without an optimum) against its move's size, one colour per group; the
    ``outliers`` worst points of each group labelled with their point number (``nmtf run STUDY --point N``)."""
    fig = _figure((8.0, 5.0))
    ax = fig.subplots()
    with_opt = any(np.isfinite(g["ratio"]).any() for g in groups.values())
    for i, (label, g) in enumerate(groups.items()):
        y = g["ratio"] if with_opt else g["J"]
        ok = np.isfinite(y) & np.isfinite(g["size"])
        color = COLORS[i % len(COLORS)]
        ax.plot(g["size"][ok], y[ok], "o", markersize=4, alpha=0.7, color=color, label=label)
        for k in np.argsort(np.where(ok, y, -np.inf))[::-1][:outliers]:
            if ok[k]:
                ax.annotate(f"#{int(g['index'][k])}", (g["size"][k], y[k]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points", color=color)
    ax.set_xlabel("move size: the largest joint change (deg)")
    ax.set_ylabel("J / J_opt" if with_opt else "J to rest (N m s)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.11)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def _agg() -> tuple[type, type]:
    """matplotlib's Figure and its Agg canvas class."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # here: matplotlib takes 0.3 s to import, and a
    from matplotlib.figure import Figure  # run without figures (a study's points) never needs it

    return Figure, FigureCanvasAgg


def _figure(size: tuple[float, float]) -> Figure:
    """A figure on the Agg canvas, without pyplot (no global figure registry, no GUI backend chosen)."""
    figure, canvas = _agg()
    fig = figure(figsize=size)
    canvas(fig)
    return fig
