"""Pictures of worlds and trajectories (matplotlib, imported lazily)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .sim.sonar import SonarModel
from .sim.world import World

__all__ = ["draw_world", "draw_trajectory", "render_png"]


def draw_world(ax, world: World, start_poses: bool = True) -> None:
    """Walls (solid ones filled), and the start poses as numbered arrows."""
    for wall in world.walls:
        pts = np.vstack([wall.points, wall.points[:1]]) if wall.closed else wall.points
        if wall.solid:
            ax.fill(wall.points[:, 0], wall.points[:, 1], color="0.75", zorder=1)
        ax.plot(pts[:, 0], pts[:, 1], color="black", lw=2, zorder=2)
    if start_poses:
        for i, (x, y, h) in enumerate(world.start_poses):
            ax.arrow(x, y, 0.35 * math.cos(h), 0.35 * math.sin(h), width=0.03, color="tab:blue", zorder=5)
            ax.text(x, y, f" {i}", color="tab:blue", fontsize=8, zorder=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_trajectory(ax, traj: dict[str, np.ndarray], sonar: SonarModel | None = None, n_rays: int = 3,
                    label: str | None = None) -> None:
    """The path of one robot coloured by reward (green r = 0, red r < 0), failures as crosses, and
    the sonar readings drawn as rays at ``n_rays`` evenly spaced steps."""
    from matplotlib.collections import LineCollection

    start, end, reward = traj["pose"][..., :2], traj["next_pose"][..., :2], traj["reward"]
    segs = np.stack([start, end], axis=1)
    colours = np.where(reward[:, None] < 0, [[0.85, 0.1, 0.1, 1.0]], [[0.1, 0.6, 0.2, 1.0]])
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=1.5, zorder=3, label=label))
    if "failure" in traj and traj["failure"].any():
        f = traj["failure"].astype(bool)
        ax.plot(end[f, 0], end[f, 1], "x", color="darkred", ms=6, zorder=4, label="failure")
    if sonar is not None and "sonar" in traj and n_rays > 0:
        steps = np.linspace(0, len(start) - 1, n_rays).astype(int)
        for t in steps:
            x, y, h = traj["pose"][t]
            for i, reading in enumerate(traj["sonar"][t]):
                if reading >= sonar.max_range:  # no echo
                    continue
                a = h + sonar.sensor_angles[i]
                ox, oy = x + sonar.mount_radius * math.cos(a), y + sonar.mount_radius * math.sin(a)
                ax.plot([ox, ox + reading * math.cos(a)], [oy, oy + reading * math.sin(a)],
                        color="tab:purple", lw=0.5, alpha=0.6, zorder=2)
            ax.add_patch(_circle(x, y))


def _circle(x, y, r=0.265):
    from matplotlib.patches import Circle

    return Circle((x, y), r, fill=False, color="tab:purple", lw=0.8, zorder=4)


def render_png(out: str | Path, world: World, trajectories: list[dict[str, np.ndarray]] = (),
               title: str | None = None, sonar: SonarModel | None = None) -> Path:
    """Draw ``world`` and ``trajectories`` into a PNG file."""
    from .plots import pyplot, save_figure

    plt = pyplot()
    xmin, ymin, xmax, ymax = world.bounds
    fig, ax = plt.subplots(figsize=(1.0 + 0.9 * (xmax - xmin), 0.9 * (ymax - ymin) + 1.0))
    draw_world(ax, world)
    for traj in trajectories:
        draw_trajectory(ax, traj, sonar=sonar)
    ax.set_xlim(xmin - 0.5, xmax + 0.5)
    ax.set_ylim(ymin - 0.5, ymax + 0.5)
    ax.set_title(title or world.name)
    return save_figure(fig, out)
