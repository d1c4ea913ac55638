"""Figures with matplotlib: trajectories coloured by role, speed curves, an animation.

Every figure is a :class:`matplotlib.figure.Figure` on its own Agg canvas (:func:`figure`), never
pyplot's: drawing here leaves the caller's backend and open figures as they were.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from .. import interrupts
from .._arguments import integer
from ._output import atomic_write_bytes


def figure(**kwargs) -> Figure:
    """A figure on its own Agg canvas (``kwargs`` as :class:`~matplotlib.figure.Figure` takes)."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def agent_colors(n: int) -> np.ndarray:
    """(n, 4) RGBA colours, one per agent (tab10, repeating)."""
    return matplotlib.colormaps["tab10"](np.arange(n) % 10)


def save_figure(fig, path, dpi: int = 120) -> Path:
    """``fig`` as a PNG at ``path``, written atomically (whole or not at all)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def _obstacles(ax, mission):
    if mission is None:
        return
    env = mission.environment
    for c in env.cylinders:
        ax.add_patch(Circle(c[:2], c[2], color="0.6", alpha=0.6))
    for s in env.spheres:
        ax.add_patch(Circle(s[:2], s[-1], color="0.6", alpha=0.6))
    d = mission.d
    for b in env.boxes:
        ang = np.degrees(b[2 * d])
        corner = b[:2] - b[d : d + 2]
        ax.add_patch(
            Rectangle(corner, 2 * b[d], 2 * b[d + 1], angle=ang, rotation_point="center", color="0.6", alpha=0.6)
        )
    for h in env.hoops:
        normal = np.array([np.cos(h[d]), np.sin(h[d])])
        side = np.array([-normal[1], normal[0]])
        for sgn in (-1, 1):
            ax.add_patch(Circle(h[:2] + sgn * h[d + 1] * side, h[d + 2], color="tab:red"))
    for m in mission.maps:  # at most 20000 points each, evenly subsampled (seeded: the same figure)
        pts = m.points
        if len(pts) > 20_000:
            pts = pts[np.random.default_rng(0).choice(len(pts), 20_000, replace=False)]
        ax.scatter(pts[:, 0], pts[:, 1], s=1, color="0.35", alpha=0.5, linewidths=0, label=None, rasterized=True)
    w = mission.waypoints
    ax.plot(w[:, 0], w[:, 1], "k*", ms=10, label="waypoints")


def plot_run(data: dict, out: Path, mission=None, switch_times=()) -> list[Path]:
    """trajectories.png (paths coloured by agent, leader stretches bold, switch points marked)
    and speeds.png (speed of every drone against time, as the paper's Fig. 7). The world drawn is
    the one flown: obstacles found in flight and moved waypoints included (``mission.truth``)."""
    t, pos, vel, lead = data["t"], data["positions"], data["velocities"], data["leader"]
    mission = None if mission is None else mission.truth
    n = pos.shape[1]
    colors = agent_colors(n)
    fig = figure(figsize=(7, 6))
    ax = fig.subplots()
    _obstacles(ax, mission)
    for i in range(n):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=colors[i], lw=0.8, label=f"drone {i}")
        lp = np.where(lead[:, i, None], pos[:, i, :2], np.nan)
        ax.plot(lp[:, 0], lp[:, 1], color=colors[i], lw=2.5)
    for s in switch_times:
        k = int(np.argmin(np.abs(t - s)))
        ax.plot(pos[k, :, 0], pos[k, :, 1], "ko", ms=4)
        ax.annotate(f"switch {s:.1f}s", pos[k, :, :2].mean(0), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("trajectories (bold: leading)")
    ax.legend(fontsize=7, loc="best")
    files = [out / "trajectories.png"]
    save_figure(fig, files[0])
    fig = figure(figsize=(7, 3.5))
    ax = fig.subplots()
    speed = np.linalg.norm(vel, axis=-1)
    for i in range(n):
        ax.plot(t, speed[:, i], color=colors[i], lw=1, label=f"drone {i}")
    for s in switch_times:
        ax.axvline(s, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=7, ncol=min(n, 5))
    files.append(out / "speeds.png")
    save_figure(fig, files[1])
    return files


def animate_run(data: dict, out: Path, mission=None, frames: int = 80) -> Path:
    """animation.gif: the formation flying, leaders as triangles."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    integer("frames", frames, 2)
    t, pos, lead = data["t"], data["positions"], data["leader"]
    idx = np.linspace(0, len(t) - 1, frames).astype(int)
    fig = figure(figsize=(5, 5))
    ax = fig.subplots()
    _obstacles(ax, mission)
    lo, hi = pos[..., :2].min((0, 1)) - 1, pos[..., :2].max((0, 1)) + 1
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    followers = ax.scatter([], [], c="tab:blue", s=30)
    leaders = ax.scatter([], [], c="tab:red", marker="^", s=50)
    title = ax.set_title("")

    def draw(k):
        j = idx[k]
        leaders.set_offsets(pos[j, lead[j], :2])
        followers.set_offsets(pos[j, ~lead[j], :2])
        title.set_text(f"t = {t[j]:.1f} s")
        return leaders, followers, title

    interrupts.check()  # before the animation exists: one deleted unrendered warns
    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    path = Path(out) / "animation.gif"
    # written beside its place, then renamed: a stop between frames leaves no half GIF
    fd, tmp = tempfile.mkstemp(prefix=".animation.", suffix=".gif", dir=path.parent)
    os.close(fd)
    try:
        try:
            anim.save(tmp, writer=PillowWriter(fps=12), progress_callback=lambda i, n: interrupts.check())
        except IndexError:
            # PillowWriter.finish() on no frames, when a stop came before the first: report the stop
            interrupts.check()
            raise
        atomic_write_bytes(path, Path(tmp).read_bytes())
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path


def recovery_histogram(times: dict, path: Path, kind: str) -> Path:
    """Histogram of recovery times per method (runs that recovered)."""
    fig = figure(figsize=(6, 3.5))
    ax = fig.subplots()
    for method, values in times.items():
        if values:
            ax.hist(values, bins=30, alpha=0.6, label=f"{method} ({len(values)} recovered)")
    ax.set_xlabel("recovery time (s)")
    ax.set_ylabel("runs")
    ax.set_title(f"single {kind} failure")
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return path
