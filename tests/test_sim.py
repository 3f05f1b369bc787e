"""Motion and contacts: synchro-drive kinematics, bumper contact, no passing through walls."""

import math

import numpy as np
import pytest

from torch_garl.sim import SimConfig, Simulator
from torch_garl.sim.world import Wall, World


def box(size=20.0) -> World:
    pts = np.array([[0, 0], [size, 0], [size, size], [0, size]], dtype=float)
    return World(name="box", walls=(Wall(pts, closed=True),), start_poses=np.array([[size / 2, size / 2, 0.0]]))


@pytest.mark.parametrize("omega_deg, n", [(20.0, 10), (-40.0, 7), (10.0, 25)])
def test_turning_changes_the_heading_by_n_period_omega(omega_deg, n):
    sim = Simulator(box(), batch=1)
    sim.place([0], np.array([[10.0, 10.0, 0.3]]))
    omega = math.radians(omega_deg)
    for _ in range(n):
        out = sim.step(np.array([omega]))
        assert not out.bumper.any()
    turned = math.remainder(out.poses[0, 2] - 0.3, 2 * math.pi)
    assert turned == pytest.approx(math.remainder(n * 0.3 * omega, 2 * math.pi), abs=1e-9)


def test_speed_is_constant():
    sim = Simulator(box(), batch=1)
    sim.place([0], np.array([[5.0, 10.0, 0.0]]))
    out = sim.step(np.zeros(1))
    for _ in range(9):
        out = sim.step(np.zeros(1))
    assert out.poses[0, 0] - 5.0 == pytest.approx(10 * 0.3 * 0.1524, abs=1e-6)


def test_driving_into_a_wall_touches_it_and_never_passes_through():
    sim = Simulator(box(), batch=3)
    sim.place(np.arange(3), np.array([[19.0, 10.0, 0.0], [19.0, 5.0, math.radians(30)], [10.0, 19.2, math.radians(90)]]))
    touched = np.zeros(3, dtype=bool)
    for _ in range(60):
        out = sim.step(np.zeros(3))
        touched |= out.bumper
        # the body (radius 0.265) stays inside the box: it may sink into a wall by at most one
        # sub-step's travel (0.1524 m/s x 0.1 s) before the contact solver pushes it back
        assert (out.poses[:, :2] <= 20.0 - 0.265 + 0.0153).all()
        assert (out.poses[:, :2] >= 0.265 - 0.0153).all()
    assert touched.all()


def test_bumper_is_quiet_away_from_walls():
    sim = Simulator(box(), batch=2)
    sim.place(np.arange(2), np.array([[10.0, 10.0, 0.0], [5.0, 5.0, 1.0]]))
    for _ in range(20):
        assert not sim.step(np.full(2, 0.3)).bumper.any()


def test_batched_robots_do_not_see_or_touch_each_other():
    sim = Simulator(box(), batch=2, config=SimConfig())
    same = np.array([[10.0, 10.0, 0.0], [10.0, 10.0, 0.0]])
    sonar = sim.place(np.arange(2), same)
    assert np.allclose(sonar[0], sonar[1])
    out = sim.step(np.zeros(2))
    assert np.allclose(out.poses[0], out.poses[1]) and not out.bumper.any()


def test_steps_and_simulated_minutes_convert_at_the_control_period():
    from torch_garl.sim.nomad import minutes_to_steps, steps_to_minutes

    assert steps_to_minutes(200, 0.3) == 200 * 0.3 / 60 and steps_to_minutes(200, 0.3) == pytest.approx(1.0)
    assert minutes_to_steps(10.0, 0.3) == 2000 and minutes_to_steps(1.0, 0.5) == 120
    assert steps_to_minutes(np.array([0, 2000]), 0.3).tolist() == pytest.approx([0.0, 10.0])


@pytest.mark.parametrize("batch, parked", [(3, [1]), (12, [1]), (12, [1, 2, 4, 5, 7, 9, 10])])
def test_a_parked_robot_stands_as_it_was_parked_and_changes_nothing_of_the_others(batch, parked):
    """A robot taken out of the space (``RobotBodies.park``: a batch's ended run, an idle group) reads the
    position, velocity and drive command it was parked with while the others drive on, and they drive as they would
    beside it going (bodies read and driven one by one, and, with more than eight in the space, through
    pymunk's batch API); unparked and put anew it drives again."""
    rng = np.random.default_rng(3)
    starts = np.column_stack([rng.uniform(4, 16, batch), rng.uniform(4, 16, batch), rng.uniform(-3, 3, batch)])
    sims = [Simulator(box(), batch=batch) for _ in range(2)]
    for sim in sims:
        sim.place(np.arange(batch), starts)
    omegas = rng.uniform(-0.6, 0.6, (40, batch))
    for omega in omegas[:5]:
        for sim in sims:
            sim.step(omega)
    bodies = sims[0].bodies
    bodies.park(np.array(parked))
    before = bodies.snapshot()
    others = ~np.isin(np.arange(batch), parked)
    for omega in omegas[5:]:
        outs = [sim.step(omega) for sim in sims]
        assert np.array_equal(outs[0].poses[others], outs[1].poses[others])
    now = bodies.snapshot()
    for key in ("xy", "velocity", "heading", "command"):
        assert np.array_equal(now[key][parked], before[key][parked])
    assert np.array_equal(now["velocity"][others], sims[1].bodies.snapshot()["velocity"][others])
    bodies.unpark(np.array(parked))
    assert np.array_equal(bodies.snapshot()["xy"][parked], before["xy"][parked]) and not bodies.parked.any()
    bodies.park(np.array(parked))
    sims[0].place([1], starts[1:2])  # put anew: a new body, in the space again
    assert not bodies.parked[1]
    start = sims[0].poses()[1].copy()
    sims[0].step(np.zeros(batch))
    assert not np.array_equal(sims[0].poses()[1, :2], start[:2])


def test_the_batch_apis_records_map_to_their_robots_as_bodies_are_replaced_and_parked():
    """With more than eight robots in the space their positions and velocities are read through
    pymunk's batch API, whose records come in the space's order; ``RobotBodies._reindex`` maps them
    back to robots. After robots get new bodies (``place``) and some are parked, every robot's row is
    its own body's."""
    rng = np.random.default_rng(5)
    batch = 14
    sim = Simulator(box(), batch=batch)
    bodies = sim.bodies
    for round_ in range(6):
        moved = rng.choice(batch, size=rng.integers(1, batch), replace=False)
        sim.place(moved, np.column_stack([rng.uniform(4, 16, len(moved)), rng.uniform(4, 16, len(moved)),
                                          rng.uniform(-3, 3, len(moved))]))
        if round_ % 2:
            bodies.park(rng.choice(batch, size=3, replace=False))
        else:
            bodies.unpark(np.flatnonzero(bodies.parked))
        sim.step(rng.uniform(-0.6, 0.6, batch))
        assert np.sum(~bodies.parked) > 8  # (the batch API's path)
        going = np.flatnonzero(~bodies.parked)
        own = np.array([tuple(bodies.bodies[i].position) for i in going])
        assert np.array_equal(bodies.positions()[going], own)
        assert np.array_equal(bodies._velocities()[going], np.array([tuple(bodies.bodies[i].velocity) for i in going]))


@pytest.mark.parametrize("groups", [1, 2])
def test_a_standing_robot_casts_nothing_and_draws_its_noise_so_the_others_read_as_beside_it_going(groups):
    """``Simulator.set_standing``: a standing robot is out of the space and keeps its last reading,
    none of its rays is cast, and its sonar noise is drawn as before, so that every other robot
    moves, reads and draws as it does with every robot going: one generator for 20 robots (the cast
    in float32 with fewer than 16 robots going), or a generator for each group of 10 (float64).
    Put anew, a standing robot goes again."""
    import torch

    from torch_garl.sim import SonarModel

    batch = 20
    sonar = SonarModel(specular_deg=60.0, noise_sigma=0.02, outlier_prob=0.05)  # (no quantum: every bit of the cast shows)
    rng = np.random.default_rng(11)
    starts = np.column_stack([rng.uniform(3, 17, batch), rng.uniform(3, 17, batch), rng.uniform(-3, 3, batch)])
    omegas = rng.uniform(-0.6, 0.6, (30, batch))

    def simulator():
        generator = [torch.Generator().manual_seed(7 + g) for g in range(groups)] if groups > 1 \
            else torch.Generator().manual_seed(7)
        sim = Simulator(box(), batch=batch, config=SimConfig(sonar=sonar), generator=generator)
        sim.place(np.arange(batch), starts)
        return sim

    going, standing = simulator(), simulator()
    cast_rows = []
    cast = standing.caster.cast
    standing.caster.cast = lambda poses, *a, **k: cast_rows.append(len(poses)) or cast(poses, *a, **k)
    stand = np.zeros(batch, dtype=bool)
    stand[[0, 3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15, 19]] = True  # 7 going: fewer than 16
    for k, omega in enumerate(omegas):
        if k == 5:
            standing.set_standing(stand)
            held = standing.poses()[stand], standing.sonar[stand].copy()
        a, b = going.step(omega), standing.step(omega)
        rows = ~stand if k >= 5 else slice(None)
        assert np.array_equal(a.poses[rows], b.poses[rows]) and np.array_equal(a.sonar[rows], b.sonar[rows])
        assert np.array_equal(a.bumper[rows], b.bumper[rows])
    assert cast_rows[5:] == [int((~stand).sum())] * 25  # the standing robots cast nothing
    assert np.array_equal(standing.poses()[stand], held[0]) and np.array_equal(standing.sonar[stand], held[1])
    assert standing.bodies.parked[stand].all() and not standing.bodies.parked[~stand].any()
    gens = [(going.generator, standing.generator)] if groups == 1 else zip(going.generator, standing.generator)
    for g, h in gens:
        assert torch.equal(g.get_state(), h.get_state())
    standing.place([3], starts[3:4])  # put anew: it goes again
    assert not standing.standing[3] and not standing.bodies.parked[3]
    standing.set_standing(np.zeros(batch, dtype=bool))
    assert not standing.bodies.parked.any()
    with pytest.raises(ValueError, match=r"expected \[20\] flags"):
        standing.set_standing(np.zeros(3, dtype=bool))
