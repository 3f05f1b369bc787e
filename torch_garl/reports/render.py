"""Every figure of the package: worlds and trajectories, a test over a folder of worlds, and the SOM's
U-matrices and hit maps (matplotlib, imported lazily: pyplot on the Agg backend, on first use)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ..sim.sonar import RayCaster, SonarModel
from ..sim.world import ROBOT_RADIUS, World

__all__ = ["pyplot", "save_figure", "draw_world", "draw_trajectory", "render_png", "render_worlds_png",
           "sonar_echo_distances", "plot_som"]


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write (creating the folder) and close a figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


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
    plt = pyplot()
    xmin, ymin, xmax, ymax = world.bounds
    fig, ax = plt.subplots(figsize=(3.0 + 0.9 * (xmax - xmin), 0.9 * (ymax - ymin) + 1.0))
    draw_world(ax, world)
    for traj in trajectories:
        draw_trajectory(ax, traj, sonar=sonar, world=world)
    ax.set_xlim(xmin - 0.5, xmax + 0.5)
    ax.set_ylim(ymin - 0.5, ymax + 0.5)
    _legend(ax, list(trajectories), sonar)
    ax.set_title(title or world.name)
    return save_figure(fig, out)


def render_worlds_png(out: str | Path, panels: list, title: str) -> Path:
    """One small panel per world into the PNG ``out``: its walls, start poses and trajectories;
    ``panels`` are (world, [trajectory], row) with ``row["failures_per_10min"]`` for the panel's title
    (the figure of :func:`torch_garl.reports.evaluate.evaluate_worlds`)."""
    plt = pyplot()
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows + 0.4), squeeze=False)
    for ax, (world, trajectories, row) in zip(axes.flat, panels):
        draw_world(ax, world)
        for traj in trajectories:
            draw_trajectory(ax, traj)
        xmin, ymin, xmax, ymax = world.bounds
        ax.set_xlim(xmin - 0.3, xmax + 0.3)
        ax.set_ylim(ymin - 0.3, ymax + 0.3)
        ax.set_title(f"{world.name}: {row['failures_per_10min']:.1f} failures / 10 min", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("")
        ax.set_ylabel("")
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, out)


def plot_som(som, out: str | Path, sonar: torch.Tensor | None = None) -> Path:
    """Each layer's U-matrix (top row) and hit map (bottom row): hits on ``sonar`` [N, 16] when
    given, else the training hits stored in the SOM."""
    plt = pyplot()
    layers = som.maps  # [(name, KohonenMap)], layer 1 first, the state map last
    hits = {}
    if sonar is not None:
        hits = {name: units for (name, _), units in zip(layers, som.layer1(sonar))}
        hits[layers[-1][0]] = som.unit(sonar)
    fig, axes = plt.subplots(2, len(layers), figsize=(4.4 * len(layers), 7.5), squeeze=False)
    for col, (name, m) in enumerate(layers):
        im = axes[0, col].imshow(m.u_matrix().numpy(), cmap="viridis")
        axes[0, col].set_title(f"{name}: U-matrix ({m.rows}x{m.cols})")
        fig.colorbar(im, ax=axes[0, col], shrink=0.8)
        h = torch.bincount(hits[name], minlength=m.units) if name in hits else m.hits
        im = axes[1, col].imshow(h.reshape(m.rows, m.cols).float().numpy(), cmap="magma")
        dead = int((h == 0).sum())
        axes[1, col].set_title(f"{name}: hits ({dead} dead units)")
        fig.colorbar(im, ax=axes[1, col], shrink=0.8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    return save_figure(fig, out, dpi=100)
