"""The DQN baseline (torch_garl.learners.dqn): short runs end to end, learning, reproducibility, the
policy file, resume."""

import json
import math

import pytest
import torch
from tensordict import TensorDict

from torch_garl.config import RunConfig, apply_overrides, load_config
from torch_garl.files.runs import RunDir
from torch_garl.learners.dqn import DQNLearner, load_dqn_policy
from torch_garl.learners.train import resume, train

pytestmark = pytest.mark.slow  # the DQN baseline learns (tens of seconds): in the slow command

STEPS = 1500


def dqn_cfg(steps=STEPS, *extra):
    return load_config(RunConfig, "ttd", ["learner=dqn", f"convergence.max_steps={steps}", "dqn.warmup=200",
                                          "logging.log_every=200", "logging.checkpoint_every=100000", *extra])


def keep(summary):
    return {k: v for k, v in summary.items() if k not in ("wall_s", "steps_per_s")}


def metric_rows(run):
    root = RunDir(run).path / "metrics" / "scalars"
    return {str(f.relative_to(root)): f.read_text() for f in sorted(root.rglob("*.csv"))
            if not str(f.relative_to(root)).startswith("time/")}


def policy_tensors(run):
    return torch.load(RunDir(run).policy_file, weights_only=True)["tensors"]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dqn") / "full"
    return out, train(dqn_cfg(), out)


def test_a_short_run_completes_and_writes_its_outputs(full_run):
    out, summary = full_run
    rd = RunDir(out)
    for f in ("config.yaml", "checkpoint.pt", "policy.pt", "summary.json", "som.pt"):
        assert (rd.path / f).exists(), f
    saved = json.loads(rd.summary_file.read_text())
    assert saved == summary
    assert summary["learner"] == "dqn" and summary["steps"] == STEPS and not summary["stopped"]
    assert summary["converged"] is False and summary["learning_time_min"] is None
    assert summary["minutes"] == pytest.approx(STEPS * 0.3 / 60)
    assert summary["updates"] == STEPS - 200  # one gradient step per env step after the warm-up (train_every=1)
    assert summary["failures"] > 0 and summary["greedy_trials"] >= 1
    loss = rd.metric("dqn/loss")
    assert [s for s, _ in loss] == list(range(400, STEPS + 1, 200))  # logged once training has started
    values = [v for _, v in loss]  # the mean squared TD error of each period's gradient steps: measured, not a placeholder
    assert all(math.isfinite(v) and v > 0 for v in values) and len(set(values)) == len(values)
    eps = [v for _, v in rd.metric("dqn/epsilon")]
    assert eps[0] == 1.0 and all(a >= b for a, b in zip(eps, eps[1:])) and eps[-1] < 1.0
    assert rd.metric("train/steps")[-1] == (STEPS, float(STEPS))


def test_training_steps_change_the_network_and_fit_a_batch():
    learner = DQNLearner(dqn_cfg(600))
    assert not hasattr(learner, "loss")  # no tabular Q: the DQN learner has none
    before = {k: v.clone() for k, v in learner.net.state_dict().items()}
    while learner.steps < 200:  # warm-up: random actions, no gradient step
        learner.step()
    assert learner.events["updates"] == 0
    assert all(torch.equal(v, learner.net.state_dict()[k]) for k, v in before.items())
    while learner.steps < 400:
        learner.step()
    assert learner.events["updates"] == 200
    after = learner.net.state_dict()
    assert not torch.equal(before["mlp.0.weight"], after["mlp.0.weight"])
    assert torch.equal(before["clip"], after["clip"])  # the pre-processing is not learned
    target = dict(learner.dqn_loss.target_value_network_params.flatten_keys(".").items())
    online = dict(learner.dqn_loss.value_network_params.flatten_keys(".").items())
    w = next(k for k in online if k.endswith("mlp.0.weight"))
    assert not torch.equal(target[w], online[w])  # a delayed, soft-updated target network

    batch = learner.rb.sample()
    first = learner.dqn_loss(batch.clone())["loss"].item()
    for _ in range(100):  # fit one batch: the TD loss must fall
        loss = learner.dqn_loss(batch.clone())["loss"]
        learner.optim.zero_grad()
        loss.backward()
        learner.optim.step()
    assert learner.dqn_loss(batch.clone())["loss"].item() < 0.5 * first


@pytest.mark.slow
def test_one_seed_gives_identical_runs_and_another_seed_differs(tmp_path, full_run):
    out, a = full_run
    b = train(dqn_cfg(), tmp_path / "b")
    assert keep(a) == keep(b)
    assert metric_rows(out) == metric_rows(tmp_path / "b")
    ta, tb = policy_tensors(out), policy_tensors(tmp_path / "b")
    assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)
    l0, l1 = DQNLearner(dqn_cfg()), DQNLearner(apply_overrides(dqn_cfg(), ["seed=1"]))
    assert not torch.equal(l0.net.mlp[0].weight, l1.net.mlp[0].weight)


def test_the_policy_file_loads_with_torch_alone_and_acts_as_the_live_network(tmp_path, full_run):
    out, _ = full_run
    payload = torch.load(RunDir(out).policy_file, weights_only=True)
    assert payload["format"] == "torch_garl.dqn_policy"
    meta = json.loads(payload["metadata"])
    assert meta["input"] == "sonar" and meta["hidden"] == [64, 64] and meta["n_actions"] == 9
    assert all(isinstance(v, torch.Tensor) for v in payload["tensors"].values())

    learner = DQNLearner(dqn_cfg(300))
    while learner.steps < 300:
        learner.step()
    path = learner.save_policy(tmp_path / "p.pt")
    net = load_dqn_policy(path)
    g = torch.Generator().manual_seed(0)
    sonar = torch.cat([0.15 + 6.35 * torch.rand(300, 16, generator=g), 0.15 + 1.5 * torch.rand(300, 16, generator=g),
                       learner.rb.sample()["sonar"]])
    live = learner.actor(TensorDict({"sonar": sonar}, [len(sonar)]))["action"]
    assert live.unique().numel() > 1  # a trained network, not a constant
    assert torch.equal(net.act(sonar), live)
    assert torch.allclose(net(sonar), learner.net(sonar).detach())


@pytest.mark.slow
def test_a_stopped_run_resumes_and_ends_as_an_uninterrupted_one(tmp_path, full_run, stopped_run):
    out, full = full_run
    cfg = dqn_cfg()
    rd = RunDir(tmp_path / "cut")
    part = stopped_run(DQNLearner, cfg, rd.path, 700)
    assert part["stopped"] and part["steps"] == 700 and not (rd.path / "policy.pt").exists()
    rest = resume(tmp_path / "cut")
    assert not rest["stopped"] and rest["steps"] == STEPS
    assert keep(rest) == keep(full)
    ta, tb = policy_tensors(out), policy_tensors(tmp_path / "cut")
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    assert metric_rows(out) == metric_rows(tmp_path / "cut")


def test_a_greedy_trial_of_the_window_is_convergence_and_counts_in_the_learning_time():
    learner = DQNLearner(dqn_cfg(1000, "convergence.window=30", "dqn.test_every=2", "seed=1"))
    summary = learner.run()
    assert summary["converged"] and summary["steps"] < 1000 and summary["updates"] > 0
    assert summary["best_trial"] == 30
    assert summary["learning_time_min"] == pytest.approx(learner.steps * 0.3 / 60)
