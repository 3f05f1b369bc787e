"""Sonar: analytic distances to a straight wall, and the batched caster against pymunk's ray queries."""

import math

import numpy as np
import pytest
import torch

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


def _poses_in_rooms(world: World, n: int, rng) -> np.ndarray:
    """n poses near the world's start poses (within a metre), headings anywhere."""
    poses = world.start_poses[rng.integers(len(world.start_poses), size=n)].copy()
    poses[:, :2] += rng.normal(0.0, 1.0, (n, 2))
    poses[:, 2] = rng.uniform(-math.pi, math.pi, n)
    return poses


@pytest.mark.parametrize("batch", [1, 2, 7, 20, 70])  # 70: 5 passes in float32, 9 in float64 (RayCaster.passes)
def test_a_robot_casts_in_a_batch_what_it_casts_alone(batch):
    """Every distance of a batch's cast is, to the bit, that robot's cast alone (the seeds of a study
    as one batch, each run the run alone): no product over the batch rounds a row otherwise; and a
    batch cast in passes of ``RayCaster.passes`` robots casts what one pass over all of them casts."""
    world = load_world("testing")
    rng = np.random.default_rng(batch)
    for dtype in (np.float64, np.float32):
        caster = SonarModel().caster(world.segments, dtype=dtype)
        assert (caster.passes(np.float32), caster.passes(np.float64)) == (16, 8)  # the testing world's 40 segments
        poses = _poses_in_rooms(world, batch, rng)
        for cos_min in (None, math.cos(math.radians(30.0))):
            together = caster.cast(poses, cos_min)
            assert together.shape == (batch, 16, 9)
            dt = together.dtype.type
            rows = [caster._cast_rows(poses[i:i + 1], cos_min, dt) for i in range(batch)]  # alone, the batch's dtype
            assert np.array_equal(together, np.concatenate(rows))
            assert np.array_equal(together, caster._cast_rows(poses, cos_min, dt))


def test_a_world_set_robot_casts_against_its_own_room_and_reads_the_same():
    """In a world set a robot casts only against the walls within the sonar's reach of its room, and
    reads what it reads casting against every room's walls: the same distances within reach, and
    the same readings, noise, specular loss, quantisation and outliers drawn alike."""
    world = load_world(["training", "corridor", "testing"])
    model = SonarModel(specular_deg=30.0, noise_sigma=0.01, quantum=0.0254, outlier_prob=0.01)
    rooms = world.room_segments()
    assert [len(r) for r in rooms] == [len(load_world(n).segments) for n in ("training", "corridor", "testing")]
    rng = np.random.default_rng(0)
    for dtype in (np.float64, np.float32):
        whole = model.caster(world.segments, dtype=dtype)
        culled = model.caster(world.segments, dtype=dtype, rooms=rooms)
        assert [len(n) for n in culled.near] == [len(r) for r in rooms]  # rooms 10 m apart: each its own walls only
        assert np.array_equal(culled.room_of(world.start_poses[:, :2]), world.start_parts)
        for batch in (1, 3, 20, 60):
            poses = _poses_in_rooms(world, batch, rng)
            for cos_min in (None, math.cos(math.radians(30.0))):
                a, b = whole.cast(poses, cos_min), culled.cast(poses, cos_min)
                within = a <= model.reach
                assert np.array_equal(np.where(within, a, np.inf), np.where(b <= model.reach, b, np.inf))
            g1, g2 = (torch.Generator().manual_seed(batch) for _ in range(2))
            assert np.array_equal(model.read(poses, whole, g1), model.read(poses, culled, g2))
    outside = np.array([[world.part_edges[0], 0.0, 0.0]])  # in the gap between two rooms
    assert culled.room_of(outside[:, :2])[0] == -1
    assert np.array_equal(culled.cast(outside), whole.cast(outside))  # (no room: every wall)


def test_the_sonar_reach_covers_the_noise():
    """A first hit beyond the reach reads max_range whatever the noise draws (|n| <= NOISE_BOUND) and
    the quantisation make of it; with noise that could bring any hit within range there is no reach."""
    from torch_garl.sim.sonar import NOISE_BOUND

    model = SonarModel(noise_sigma=0.01, quantum=0.0254)
    assert 6.5 < model.reach < 7.5
    hits = model.reach * (1.0 + np.linspace(0.0, 3.0, 50))
    lowest = hits * (1.0 - model.noise_sigma * NOISE_BOUND)  # the largest factor down the noise gives
    assert (np.rint(lowest / model.quantum) * model.quantum >= model.max_range).all()
    assert NOISE_BOUND > math.sqrt(-2.0 * math.log(2.0 ** -53))  # torch's float64 normal draws
    assert SonarModel(noise_sigma=0.1).reach == math.inf
