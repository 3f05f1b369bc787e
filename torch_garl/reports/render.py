"""Pictures of worlds and trajectories (matplotlib, imported lazily)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..sim.sonar import RayCaster, SonarModel
from ..sim.world import ROBOT_RADIUS, World
from . import plots

__all__ = ["draw_world", "draw_trajectory", "render_png", "sonar_echo_distances"]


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


PATH_OK, PATH_BAD = (0.1, 0.6, 0.2, 1.0), (0.85, 0.1, 0.1, 1.0)  # path colours: r = 0, r < 0
RAY_COLOUR, START_COLOUR, FAILURE_COLOUR = "tab:purple", "tab:blue", "darkred"


def sonar_echo_distances(world: World, poses: np.ndarray, readings: np.ndarray, sonar: SonarModel) -> np.ndarray:
    """The length [B, count] to draw each sonar's reading along its beam axis, from poses [B, 3] and
    readings [B, count] (m): the reading, clipped where the axis meets its first wall. A reading is the
    nearest echo of the whole 25° cone, so an echo from the cone's edge (or past a wall the axis meets
    at a grazing, lost angle) is longer than the free path along the axis: drawn unclipped it would cross
    walls. Readings at max range (no echo) give 0."""
    axis = RayCaster(  # one ray per transducer, along its axis
        sonar.mount_radius * np.stack([np.cos(sonar.sensor_angles), np.sin(sonar.sensor_angles)], -1),
        sonar.sensor_angles[:, None], world.segments, dtype=np.float64)
    free = axis.cast(np.asarray(poses, dtype=np.float64))[..., 0]  # [B, count]
    readings = np.asarray(readings, dtype=np.float64)
    return np.where(readings >= sonar.max_range, 0.0, np.minimum(readings, free))


def draw_trajectory(ax, traj: dict[str, np.ndarray], sonar: SonarModel | None = None, n_rays: int = 3,
                    label: str | None = None, world: World | None = None) -> None:
    """The path of one robot coloured by reward (green r = 0, red r < 0), failures as crosses, and
    the sonar readings drawn as rays at ``n_rays`` evenly spaced steps (with ``world``, each ray ends at
    the first wall on its axis when the reading is longer; see :func:`sonar_echo_distances`)."""
    from matplotlib.collections import LineCollection

    start, end, reward = traj["pose"][..., :2], traj["next_pose"][..., :2], traj["reward"]
    segs = np.stack([start, end], axis=1)
    colours = np.where(reward[:, None] < 0, [PATH_BAD], [PATH_OK])
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=1.5, zorder=3, label=label))
    if "failure" in traj and traj["failure"].any():
        f = traj["failure"].astype(bool)
        ax.plot(end[f, 0], end[f, 1], "x", color=FAILURE_COLOUR, ms=6, zorder=4)
    if sonar is not None and "sonar" in traj and n_rays > 0:
        steps = np.unique(np.linspace(0, len(start) - 1, n_rays).astype(int))
        poses, readings = traj["pose"][steps], traj["sonar"][steps]
        if world is not None:
            lengths = sonar_echo_distances(world, poses, readings, sonar)
        else:
            lengths = np.where(readings >= sonar.max_range, 0.0, readings)
        rays = []
        for (x, y, h), row in zip(poses, lengths):
            for i, length in enumerate(row):
                if length <= 0:  # no echo
                    continue
                a = h + sonar.sensor_angles[i]
                ox, oy = x + sonar.mount_radius * math.cos(a), y + sonar.mount_radius * math.sin(a)
                rays.append([(ox, oy), (ox + length * math.cos(a), oy + length * math.sin(a))])
            ax.add_patch(_circle(x, y))
        ax.add_collection(LineCollection(rays, colors=RAY_COLOUR, linewidths=0.5, alpha=0.6, zorder=2))


def _circle(x, y, r=ROBOT_RADIUS):
    from matplotlib.patches import Circle

    return Circle((x, y), r, fill=False, color=RAY_COLOUR, lw=0.8, zorder=4)


def _legend(ax, trajectories, sonar) -> None:
    """One legend entry per kind of mark, whatever the number of trajectories."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=START_COLOUR, marker=">", lw=0, ms=7, label="start pose (numbered)")]
    if trajectories:
        handles += [Line2D([], [], color=PATH_OK, lw=2, label="path, r = 0"),
                    Line2D([], [], color=PATH_BAD, lw=2, label="path, r = −1")]
        if any("failure" in t and t["failure"].any() for t in trajectories):
            handles.append(Line2D([], [], color=FAILURE_COLOUR, marker="x", lw=0, ms=7, label="failure"))
        if sonar is not None and any("sonar" in t for t in trajectories):
            handles += [Line2D([], [], color=RAY_COLOUR, marker="o", mfc="none", lw=0, ms=8, label="robot (sampled)"),
                        Line2D([], [], color=RAY_COLOUR, lw=0.8, label="sonar reading, to its echo")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def render_png(out: str | Path, world: World, trajectories: list[dict[str, np.ndarray]] = (),
               title: str | None = None, sonar: SonarModel | None = None) -> Path:
    """Draw ``world`` and ``trajectories`` into a PNG file, with a legend."""
    plt = plots.pyplot()
    xmin, ymin, xmax, ymax = world.bounds
    fig, ax = plt.subplots(figsize=(3.0 + 0.9 * (xmax - xmin), 0.9 * (ymax - ymin) + 1.0))
    draw_world(ax, world)
    for traj in trajectories:
        draw_trajectory(ax, traj, sonar=sonar, world=world)
    ax.set_xlim(xmin - 0.5, xmax + 0.5)
    ax.set_ylim(ymin - 0.5, ymax + 0.5)
    _legend(ax, list(trajectories), sonar)
    ax.set_title(title or world.name)
    return plots.save_figure(fig, out)
