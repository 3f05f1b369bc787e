"""Nomad200Env as a TorchRL env: specs, batching, seeding, poses, collectors."""

import math

import pytest
import torch
from torchrl.envs import SerialEnv, StepCounter, TransformedEnv, check_env_specs

from torch_garl import ConfigError, Nomad200Env, make_env
from torch_garl.rules.policy import RandomPolicy


@pytest.mark.parametrize("batch_size", [(), (20,)])
def test_check_env_specs(batch_size):
    check_env_specs(make_env("training", batch_size=batch_size, profile="noisy"))


def test_check_env_specs_in_serial_and_transformed_envs():
    check_env_specs(SerialEnv(2, lambda: make_env("corridor", profile="ideal", som=None)))
    check_env_specs(TransformedEnv(make_env("training", profile="ideal", som=None), StepCounter(50)))
    check_env_specs(make_env("training", profile="ideal").append_transform(StepCounter(50)))  # with the SOM transform


def test_observation_keys_and_shapes():
    env = make_env("corridor", profile="ideal", batch_size=(4,))
    td = env.rollout(3, RandomPolicy(env.n_actions), break_when_any_done=False)
    assert td["sonar"].shape == (4, 3, 16) and td["sonar"].dtype == torch.float32
    assert td["pose"].shape == (4, 3, 3)
    for key in ("d_right", "d_front", "reward", "done", "terminated", "truncated"):
        assert td["next", key].shape == (4, 3, 1), key
    assert td["next", "bumper"].dtype == torch.bool and td["next", "failure"].dtype == torch.bool
    assert torch.equal(td["next", "d_right"][..., 0], td["next", "sonar"][..., [11, 12, 13]].amin(-1))


def test_action_values_are_the_configured_angular_velocities():
    env = make_env("training", profile="ideal", actions_deg=[-30.0, 0.0, 30.0])
    assert env.n_actions == 3
    assert torch.allclose(env.action_values, torch.tensor([-math.pi / 6, 0.0, math.pi / 6]))


def test_reset_places_robots_at_given_poses():
    env = make_env("training", profile="ideal", batch_size=(2,))
    poses = torch.tensor([[2.0, 0.73, 0.0], [9.27, 2.0, math.pi / 2]])
    td = env.reset(pose=poses)
    assert torch.allclose(td["pose"], poses, atol=1e-6)
    td = env.reset(pose=torch.tensor([2.0, 0.73, 0.0]))  # one pose for all robots
    assert torch.allclose(td["pose"], poses[:1].expand(2, 3), atol=1e-6)


def test_plain_reset_draws_world_start_poses():
    env = make_env("training", profile="ideal", batch_size=(64,), seed=3)
    td = env.reset()
    starts = torch.as_tensor(env.world.start_poses, dtype=torch.float32)
    d = (td["pose"][:, None, :2] - starts[None, :, :2]).norm(dim=-1).min(dim=1).values
    assert (d < 1e-5).all()
    assert len({tuple(p) for p in td["pose"].tolist()}) > 1


def test_failure_terminates_and_restarts_at_the_restart_pose():
    env = make_env("training", profile="ideal", seed=0)
    env.reset(pose=torch.tensor([8.0, 2.0, 0.0]))  # facing the wall at x = 10, 2 m away
    straight = int(env.action_values.abs().argmin())
    td = env.reset(pose=torch.tensor([8.0, 2.0, 0.0]))
    for _ in range(40):
        td["action"] = torch.tensor(straight)
        td = env.step(td)
        if td["next", "done"].item():
            break
        td = td["next"]
    assert td["next", "terminated"].item() and td["next", "failure"].item()
    restart = td["next", "restart_pose"]
    td = env.reset(td["next"].clone().set("_reset", torch.tensor([True])))
    assert torch.allclose(td["pose"], restart)
    assert td["pose"][0] < 8.0 + 0.2  # 10 steps before the failing sequence: near the start


def test_same_seed_same_rollout_noisy_and_different_seeds_differ():
    def rollout(seed):
        env = make_env("training", batch_size=(3,), profile="noisy", seed=seed)
        return env.rollout(60, RandomPolicy(env.n_actions, seed=7), break_when_any_done=False)

    a, b, c = rollout(1), rollout(1), rollout(2)
    assert torch.equal(a["next", "sonar"], b["next", "sonar"])
    assert torch.equal(a["next", "pose"], b["next", "pose"])
    assert not torch.equal(a["next", "sonar"], c["next", "sonar"])


def test_ideal_profile_is_deterministic_whatever_the_seed():
    env1, env2 = make_env("training", profile="ideal", seed=1), make_env("training", profile="ideal", seed=2)
    pose = torch.tensor([2.0, 0.73, 0.0])
    assert torch.equal(env1.reset(pose=pose)["sonar"], env2.reset(pose=pose)["sonar"])


def test_stock_collector_with_a_random_policy_runs():
    from torchrl.collectors import Collector

    env = make_env("corridor", profile="ideal", batch_size=(4,))
    collector = Collector(env, RandomPolicy(env.n_actions), frames_per_batch=40, total_frames=120,
                          auto_register_policy_transforms=False)
    frames = 0
    for batch in collector:
        frames += batch.numel()
        assert "sonar" in batch.keys() and ("next", "reward") in batch.keys(True)
    collector.shutdown()
    assert frames == 120


def test_actions_outside_a_star_are_refused():
    env = make_env("corridor", profile="ideal")
    td = env.reset()
    td["action"] = torch.tensor(9)
    with pytest.raises(ValueError, match="outside A"):
        env.step(td)


def test_unknown_make_env_option_is_a_config_error():
    with pytest.raises(ConfigError, match="failure_kk"):
        make_env("training", failure_kk=3)
    with pytest.raises(ConfigError, match="profile"):
        make_env("training", profile="fuzzy")


def test_batch_size_must_be_flat():
    with pytest.raises(ConfigError):
        Nomad200Env(batch_size=(2, 3))


def test_truncation_after_max_episode_steps():
    from torch_garl.rules.policy import ConstantPolicy

    env = make_env("corridor", profile="ideal", max_episode_steps=5)
    td = env.rollout(12, ConstantPolicy(int(env.action_values.abs().argmin())), break_when_any_done=False)
    truncated = td["next", "truncated"][:, 0]
    assert truncated.nonzero().flatten().tolist() == [4, 9]
    assert not td["next", "terminated"].any()


def test_driving_into_a_wall_ends_in_contact_and_failure_and_never_passes_through():
    # failure_k so large that only the bumper can end the run: the robot reaches the wall
    env = make_env("training", profile="ideal", som=None, failure_k=10**6)
    assert env.config.failure_k == 10**6
    radius, wall_x = env.config.robot_radius, 10.0  # facing the wall x = 10 of the training world, 2 m away
    straight = int(env.action_values.abs().argmin())
    td = env.reset(pose=torch.tensor([8.0, 2.0, 0.0]))
    negatives, contact_step, xs = 0, None, []
    for t in range(60):  # ~38 steps of 4.6 cm reach the wall; keep pushing after the contact
        td["action"] = torch.tensor(straight)
        nxt = env.step(td)["next"]
        xs.append(nxt["pose"][0].item())
        bumper, failure = nxt["bumper"].item(), nxt["failure"].item()
        if contact_step is None:
            assert bumper == failure, f"step {t}: bumper {bumper} but failure {failure}"
            if bumper:
                contact_step = t
                assert nxt["terminated"].item() and nxt["done"].item()
            else:
                negatives += nxt["reward"].item() < 0
        td = nxt
    assert contact_step is not None, "the robot never touched the wall"
    assert negatives >= 3  # with the default failure_k = 3 negatives would have ended the run first
    assert max(xs) <= wall_x - radius + 0.01, f"the centre reached x = {max(xs):.4f}: through the wall"


def test_make_env_keeps_the_config_world_and_profile_unless_given():
    from torch_garl.config import EnvConfig
    from torch_garl.sim.nomad import DEFAULT_PROFILE

    cfg = EnvConfig(world="testing", profile="noisy")
    env = make_env(config=cfg, som=None)
    assert (env.config.world, env.config.profile) == ("testing", "noisy")
    env = make_env("corridor", config=cfg, som=None, profile="ideal", failure_k=7)
    assert (env.config.world, env.config.profile, env.config.failure_k) == ("corridor", "ideal", 7)
    env = make_env(som=None)  # the documented defaults: one default profile everywhere
    assert (env.config.world, env.config.profile) == ("training", DEFAULT_PROFILE) == ("training", "noisy")
    assert EnvConfig().profile == DEFAULT_PROFILE
