"""The simulator under abuse: random actions for 100,000+ robot-steps in the noisy profile never give
a NaN, a robot inside a wall, or a robot outside its world."""

import pytest
import torch

from torch_garl import make_env
from torch_garl.rules.policy import RandomPolicy
from torch_garl.sim.world import _point_in_polygon, point_segment_distance


@pytest.mark.slow
@pytest.mark.parametrize("world", ["training", "testing"])
def test_random_actions_never_give_nan_or_a_robot_in_a_wall(world):
    B, T = 64, 1600  # 102,400 robot-steps
    env = make_env(world, batch_size=(B,), profile="noisy", seed=11, som=None)
    td = env.rollout(T, RandomPolicy(env.n_actions, seed=3), break_when_any_done=False)
    nxt = td["next"]
    for key in ("sonar", "pose", "d_right", "d_front", "reward"):
        assert torch.isfinite(nxt[key]).all(), key
    assert (nxt["sonar"] >= 0.15).all() and (nxt["sonar"] <= 6.5).all()
    xy = nxt["pose"][..., :2].reshape(-1, 2).double().numpy()
    w = env.world
    clearance = point_segment_distance(xy, w.segments).min(axis=1)
    assert clearance.min() >= 0.265 - 0.0153  # at most one sub-step's travel into a wall
    assert not w.inside_solid(xy).any()
    outer = w.walls[0].points
    assert _point_in_polygon(xy, outer).all()  # still inside the room
    assert nxt["failure"].sum() > 100  # random actions do fail (the restarts were exercised)
