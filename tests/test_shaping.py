"""``env.reward_shaping`` (ours, issue 22): the learners' reward graded inside the band, by a TorchRL
transform on the learners' env only; failures, restarts and tests keep the paper's r."""

import dataclasses

import numpy as np
import pytest
import torch

from torch_garl.config import ConfigError, EnvConfig, RunConfig, load_config
from torch_garl.learners import TTDLearner
from torch_garl.perception.build import make_learner_env
from torch_garl.perception.som import SonarToState, load_som
from torch_garl.rules.env import Nomad200Env, ShapedReward
from torch_garl.rules.policy import RandomPolicy


def _cfg(shaping: float) -> RunConfig:
    cfg = RunConfig()
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, reward_shaping=shaping))


def _rollout(env, steps=300):
    torch.manual_seed(0)
    return env.rollout(steps, RandomPolicy(env.n_actions, seed=0), break_when_any_done=False)


def test_off_the_learners_env_is_the_sonar_transform_alone():
    env = make_learner_env(_cfg(0.0), load_som("default"), [])
    assert isinstance(env.transform, SonarToState)


def test_shaping_grades_the_band_and_leaves_failures_poses_and_out_of_band_rewards_as_they_are():
    som = load_som("default")
    plain = _rollout(make_learner_env(_cfg(0.0), som, []))
    shaped = _rollout(make_learner_env(_cfg(0.4), som, []))
    for key in ("pose", "failure", "d_right", "state"):  # the same robot, step for step
        assert torch.equal(plain["next", key], shaped["next", key]), key
    r, s, d = plain["next", "reward"], shaped["next", "reward"], plain["next", "d_right"]
    out = r == -1
    assert out.any() and (~out).any()
    assert torch.equal(s[out], r[out])
    cfg = EnvConfig()
    expected = -0.4 * (d - cfg.shaping_target).abs() / (cfg.d_right_max - cfg.d_right_min)
    assert torch.allclose(s[~out], expected[~out])
    assert (s[~out] <= 0).all() and (s[~out] > -1).all()


def test_the_env_itself_never_shapes_so_tests_score_the_papers_reward():
    env = Nomad200Env(dataclasses.replace(EnvConfig(), reward_shaping=0.5), seed=0)
    r = _rollout(env)["next", "reward"]
    assert set(r.unique().tolist()) <= {0.0, -1.0}


def test_a_negative_scale_is_refused_with_its_key():
    with pytest.raises(ConfigError, match="env.reward_shaping"):
        EnvConfig(reward_shaping=-0.1)


def test_a_ttd_run_learns_from_the_shaped_reward():
    runs = {}
    for shaping in (0.0, 0.3):
        learner = TTDLearner(load_config(RunConfig, "ttd", ["convergence.max_steps=200", f"env.reward_shaping={shaping}"]))
        assert any(isinstance(t, ShapedReward) for t in getattr(learner.env.transform, "transforms", [])) == (shaping > 0)
        for _ in range(200):
            learner.step()
        runs[shaping] = learner.loss.q.detach().clone()
    assert not torch.equal(runs[0.0], runs[0.3])  # the same seed: only the reward differs


def test_a_shaped_run_is_tested_with_the_papers_reward(tmp_path):
    from torch_garl.learners.train import train
    from torch_garl.reports.evaluate import evaluate_run

    run = tmp_path / "run"
    train(load_config(RunConfig, "ttd", ["convergence.max_steps=100", "env.reward_shaping=0.3",
                                         "env.world=corridor", "test.world=corridor"]), run)
    metrics, out = evaluate_run(run, minutes=0.5)
    reward = np.load(out.with_suffix(".npz"))["reward"]
    assert set(np.unique(reward).tolist()) <= {0.0, -1.0} and (reward == 0).any()


def test_front_shaping_costs_a_wall_ahead_nearer_than_the_clearance_and_nothing_beyond_it():
    som = load_som("default")
    plain = _rollout(make_learner_env(_cfg(0.2), som, []))
    cfg = RunConfig()
    front = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, reward_shaping=0.2, front_shaping=0.5,
                                                              front_clearance=1.2))
    shaped = _rollout(make_learner_env(front, som, []))
    for key in ("pose", "failure", "d_front", "state"):  # the same robot, step for step
        assert torch.equal(plain["next", key], shaped["next", key]), key
    r, s, d = plain["next", "reward"], shaped["next", "reward"], plain["next", "d_front"]
    inside = r > -1
    near, far = inside & (d < 1.2), inside & (d >= 1.2)
    assert near.any() and far.any()
    assert torch.equal(s[far], r[far]) and torch.equal(s[r == -1], r[r == -1])
    expected = r - 0.5 * (1.2 - d) / (1.2 - EnvConfig().d_front_min)
    assert torch.allclose(s[near], expected[near])


def test_front_shaping_alone_puts_the_transform_on_the_learners_env():
    cfg = RunConfig()
    env = make_learner_env(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, front_shaping=0.3)),
                           load_som("default"), [])
    assert any(isinstance(t, ShapedReward) for t in env.transform.transforms)


@pytest.mark.parametrize("bad, key", [({"front_shaping": -0.1}, "env.front_shaping"),
                                      ({"front_clearance": 0.2}, "env.front_clearance")])
def test_bad_front_shaping_is_refused_with_its_key(bad, key):
    with pytest.raises(ConfigError, match=key):
        EnvConfig(**bad)
