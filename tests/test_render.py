"""Trajectory figures: a legend, sonar rays that end at their echo (never through a wall), and
titles that name the run, not a path of the machine it ran on."""

import math

import numpy as np
import pytest

from torch_garl.reports import render
from torch_garl.cli import main
from torch_garl.sim.sonar import SonarModel
from torch_garl.sim.world import Wall, World

SONAR = SonarModel()


def box(size=4.0):
    pts = np.array([[0, 0], [size, 0], [size, size], [0, size]], dtype=float)
    return World(name="box", walls=(Wall(pts, closed=True),), start_poses=np.array([[size / 2, size / 2, 0.0]]))


def test_a_ray_is_drawn_to_its_reading_but_never_past_the_wall_on_its_axis():
    world = box()  # robot at the centre facing +x: sonar 0's axis meets the wall 2 - 0.2305 m ahead
    pose = np.array([[2.0, 2.0, 0.0]])
    free = 2.0 - SONAR.mount_radius
    readings = np.full((1, 16), 1.0)
    readings[0, 0] = 5.0  # an echo from farther than the wall ahead (the cone's edge, or a lost grazing ray)
    readings[0, 4] = SONAR.max_range  # no echo at all
    lengths = render.sonar_echo_distances(world, pose, readings, SONAR)
    assert lengths[0, 0] == pytest.approx(free)  # clipped at the wall
    assert lengths[0, 4] == 0.0  # nothing drawn
    assert lengths[0, 12] == pytest.approx(1.0)  # shorter than the free path: drawn as read
    diag = render.sonar_echo_distances(world, pose, np.full((1, 16), 6.0), SONAR)[0, 2]  # sonar 2 at 45°
    assert diag == pytest.approx(2.0 * math.sqrt(2) - SONAR.mount_radius)


def _figure(monkeypatch):
    figures = []
    monkeypatch.setattr("torch_garl.reports.render.save_figure", lambda fig, out: figures.append(fig) or out)
    return figures


def test_the_figure_has_a_legend_and_no_ray_crosses_a_wall(monkeypatch):
    world = box()
    T = 20
    pose = np.column_stack([np.linspace(1, 3, T), np.full(T, 2.0), np.zeros(T)])
    traj = {"pose": pose, "next_pose": pose + [0.1, 0, 0], "reward": np.where(np.arange(T) > 15, -1.0, 0.0),
            "failure": np.arange(T) == T - 1, "sonar": np.full((T, 16), 6.0)}
    figures = _figure(monkeypatch)
    render.render_png("x.png", world, [traj], title="t", sonar=SONAR)
    ax = figures[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"start pose (numbered)", "path, r = 0", "path, r = −1", "failure", "sonar reading, to its echo"} <= set(labels)
    rays = [c for c in ax.collections if c.get_linewidth()[0] == 0.5]
    ends = np.concatenate([np.asarray(seg)[1:] for c in rays for seg in c.get_segments()])
    assert len(ends) and (ends >= -1e-9).all() and (ends <= 4.0 + 1e-9).all()  # inside the box


def test_render_of_a_run_names_the_run_not_its_path(tmp_path, monkeypatch):
    run = tmp_path / "deep" / "folder" / "ga-demo"
    assert main(["train", "--config", "ga_rl", "--out", str(run), "--no-progress", "seed=2",
                 "convergence.max_steps=60", "test.minutes=0.2"]) == 0
    titles = []
    real = render.render_png
    monkeypatch.setattr(render, "render_png", lambda out, world, trajs, title=None, sonar=None:
                        titles.append(title) or real(out, world, trajs, title=title, sonar=sonar))
    assert main(["render", "--run", str(run), "--out", str(tmp_path / "t.png")]) == 0
    assert titles == ["run ga-demo (ga_rl, seed 2): greedy policy in testing, 40 steps per start pose"]
    assert str(tmp_path) not in titles[0]
