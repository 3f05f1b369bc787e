"""Sonar: analytic distances to a straight wall, and the batched caster against pymunk's ray queries."""

import math

import numpy as np
import pytest

from torch_garl.sim import Simulator, SimConfig, load_world
from torch_garl.sim.sonar import SonarModel, cast_rays_pymunk
from torch_garl.sim.world import Wall, World

MOUNT = 0.2305


def wall_world() -> World:
    """One long wall along y = 0 and one along x = 10."""
    walls = (Wall(np.array([[-20.0, 0.0], [10.0, 0.0], [10.0, 20.0]])),)
    return World(name="wall", walls=walls, start_poses=np.array([[0.0, 1.0, 0.0]]))


@pytest.mark.parametrize("distance", [0.4, 0.7, 1.0, 2.5, 5.0])
def test_reading_on_the_right_is_the_distance_to_the_wall(distance):
    sim = Simulator(wall_world(), batch=1)
    sonar = sim.place([0], np.array([[0.0, distance, 0.0]]))[0]  # heading +x, wall y = 0 on the right
    assert sonar[12] == pytest.approx(distance - MOUNT, abs=0.01)


@pytest.mark.parametrize("distance", [0.5, 0.8, 1.5, 3.0, 6.0])
def test_reading_in_front_is_the_distance_to_the_wall(distance):
    sim = Simulator(wall_world(), batch=1)
    sonar = sim.place([0], np.array([[10.0 - distance, 8.0, 0.0]]))[0]  # facing the wall x = 10
    assert sonar[0] == pytest.approx(min(distance - MOUNT, 6.5), abs=0.01)


def test_nothing_in_range_reads_max_and_close_reads_min():
    sim = Simulator(wall_world(), batch=1)
    sonar = sim.place([0], np.array([[0.0, 0.3, 0.0]]))[0]
    assert sonar[12] == pytest.approx(0.15)  # 0.07 m from the transducer: below the minimum range
    assert sonar[4] == pytest.approx(6.5)  # facing away from every wall


def test_batched_casting_agrees_with_pymunk_segment_queries():
    world = load_world("testing")
    rng = np.random.default_rng(0)
    B = 40
    xmin, ymin, xmax, ymax = world.bounds
    poses = np.column_stack([rng.uniform(xmin, xmax, B), rng.uniform(ymin, ymax, B), rng.uniform(-math.pi, math.pi, B)])
    model = SonarModel()
    sim = Simulator(world, batch=1, config=SimConfig(sonar=model))
    ours = model.caster(world.segments).cast(poses)
    origins, angles = model.geometry(poses)
    ref = cast_rays_pymunk(sim.bodies.space, origins, angles, 10.0, sim.bodies.wall_filter)
    ours = np.minimum(ours, 10.0)
    ref = np.minimum(ref, 10.0)
    assert ours.shape == (B, 16, 9)
    assert np.abs(ours - ref).max() < 1e-3


def test_specular_loss_drops_oblique_rays():
    ideal = SonarModel()
    specular = SonarModel(specular_deg=40.0)
    world = wall_world()
    # heading 60 deg away from the wall: sonar 12's cone meets the wall 60 +- 12.5 deg from its normal
    pose = np.array([[0.0, 1.0, math.radians(60)]])
    assert ideal.read(pose, ideal.caster(world.segments))[0, 12] < 6.5
    assert specular.read(pose, specular.caster(world.segments))[0, 12] == pytest.approx(6.5)


def test_noisy_readings_are_quantised_to_an_inch():
    import torch

    model = SonarModel(noise_sigma=0.01, quantum=0.0254, outlier_prob=0.0)
    world = wall_world()
    pose = np.array([[0.0, 1.0, 0.0]])
    readings = model.read(np.repeat(pose, 200, 0), model.caster(world.segments), torch.Generator().manual_seed(0))
    steps = readings[:, 12] / 0.0254
    assert np.allclose(steps, np.round(steps))
    assert readings[:, 12].std() > 0  # the noise moves readings between steps
