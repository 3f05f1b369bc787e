"""Learners over other state mappers (issue 22): soft states, runs over a general mapper, the generality
experiment with the mapper as a row factor, and rooms proved with several noise seeds."""

import json

import pytest
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.files.export import ExportedMapperPolicy, load_policy
from torch_garl.files.runs import RunDir
from torch_garl.learners.train import train
from torch_garl.perception.som import SomConfig, TwoLayerSOM, save_som, state_neighbourhood

FEATURES = ["right_distance", "right_direction", "front_distance"]


def cfg_for(name, steps, *extra):
    return load_config(RunConfig, name, [f"convergence.max_steps={steps}", "logging.log_every=200",
                                         "logging.checkpoint_every=100000", *extra])


def test_the_state_neighbourhood_is_the_kohonen_neighbourhood_of_the_state_map():
    som = TwoLayerSOM(SomConfig(layer2_rows=4, layer2_cols=3))
    h = state_neighbourhood(som, sigma=1.0)
    assert h.shape == (12, 12) and torch.equal(h.diagonal(), torch.ones(12))
    assert h[0, 1] == pytest.approx(torch.exp(torch.tensor(-0.5)).item())  # one grid step: e^(-1/2)
    assert h[0, 11] == 0.0  # far apart: below the floor
    assert torch.allclose(h, h.T)


@pytest.mark.parametrize("name", ["ttd", "ga_rl"])
def test_soft_states_are_off_by_default_and_change_the_run_when_on(tmp_path, name):
    """Hard states (the default) move Q only in the states the robot learned in; soft states also move
    the Q of states it never met, the Kohonen neighbours of those it did."""
    from torch_garl.learners import learner_class
    from torch_garl.learners.tabular import read_visits

    cfg = cfg_for(name, 400)
    q0 = learner_class(cfg)(cfg).loss.q.detach().clone()  # the seeded initial Q of both runs
    hard = train(cfg, tmp_path / "hard")
    soft = train(cfg_for(name, 400, "ttd.soft_sigma=1.0"), tmp_path / "soft")
    assert RunDir(tmp_path / "hard").read_config().ttd.soft_sigma == 0.0  # the paper's hard states
    assert hard["steps"] == soft["steps"] == 400
    for run, spreads in (("hard", False), ("soft", True)):
        q = torch.load(tmp_path / run / "policy.pt", weights_only=True)["tensors"]["q"]
        unmet = read_visits(tmp_path / run)["visits"] == 0
        assert unmet.any() and not torch.equal(q[~unmet], q0[~unmet]), run  # learning moved the states met
        assert torch.equal(q[unmet], q0[unmet]) != spreads, run  # ... and, with soft states, unmet ones


def test_a_run_over_a_general_mapper_saves_a_policy_that_drives_as_its_table(tmp_path):
    from torch_garl.perception.datasets import collect_sonar

    sonar, _ = collect_sonar("training", 2000, robots=8, seed=1)
    som = TwoLayerSOM(SomConfig(epochs=2, layers=1, features=FEATURES, front_sonars=[], right_sonars=[]))
    path = save_som(som.fit(torch.as_tensor(sonar)), tmp_path / "features.pt")
    summary = train(cfg_for("ga_rl", 600, f"som={path}"), tmp_path / "run")
    assert summary["steps"] <= 600
    policy = load_policy(tmp_path / "run" / "policy.pt")
    assert isinstance(policy, ExportedMapperPolicy)
    q = torch.load(tmp_path / "run" / "policy.pt", weights_only=True)["tensors"]["q"]
    s = torch.as_tensor(sonar[:300])
    assert torch.equal(policy.action(s), q.argmax(-1)[som(s)])


def test_a_run_over_a_mapper_with_memory_learns_on_units_times_turns(tmp_path):
    from torch_garl.perception.datasets import collect_sonar

    sonar, _ = collect_sonar("training", 2000, robots=8, seed=1)
    som = TwoLayerSOM(SomConfig(epochs=2, layers=1, features=FEATURES, front_sonars=[], right_sonars=[],
                                memory="turn")).fit(torch.as_tensor(sonar))
    path = save_som(som, tmp_path / "turn.pt")
    train(cfg_for("ttd", 500, f"som={path}"), tmp_path / "run")
    q = torch.load(tmp_path / "run" / "policy.pt", weights_only=True)["tensors"]["q"]
    visits = torch.load(tmp_path / "run" / "visits.pt", weights_only=True)
    visits = visits["visits"] if isinstance(visits, dict) else visits
    assert q.shape == (660, 9) and visits.shape == (660,)
    assert (visits.reshape(3, 220).sum(-1) > 0).sum() >= 2  # the robot turned: states of more than one slot
    policy = load_policy(tmp_path / "run" / "policy.pt")
    assert isinstance(policy, ExportedMapperPolicy) and policy.mapper.n_states == 660


def test_rooms_proved_with_several_noise_seeds_record_them(tmp_path):
    from torch_garl.cli import main

    out = tmp_path / "rooms"
    assert main(["worlds", "generate", "--seed", "1001", "--out", str(out), "--count", "1", "--chamfer", "0.21",
                 "--proof-profile", "noisy", "--proof-minutes", "1", "--proof-seeds", "2"]) == 0
    suite = json.loads((out / "suite.json").read_text())
    assert suite["proof_seeds"] == 2 and suite["rooms"][0]["proof"]["noise_seeds"] == 2
    with pytest.raises(SystemExit) as exit_:  # an argparse error: one usage line and exit 2
        main(["worlds", "generate", "--seed", "1", "--out", str(tmp_path / "x"), "--proof-seeds", "0"])
    assert exit_.value.code == 2


@pytest.mark.slow
def test_generality_with_a_mapper_as_a_row_factor(tmp_path):
    from torch_garl.cli import main

    mapper = tmp_path / "feat.yaml"
    mapper.write_text("layers: 1\nfeatures: [right_distance, right_direction, front_distance]\n"
                      "front_sonars: []\nright_sonars: []\nepochs: 2\n")
    out = tmp_path / "generality"
    args = ["experiment", "generality", "--out", str(out), "--learners", "ttd,dqn", "--seeds", "1", "--train-rooms", "1",
            "--test-rooms", "1", "--workers", "1", "--test-seed", "31", "--mappers", f"paper,{mapper}",
            "convergence.max_steps=600", "dqn.warmup=100", "test.minutes=0.5"]
    assert main(args) == 0
    text = (out / "generality.md").read_text()
    assert "| paper | training world | TTD | 0/1 |" in text and "| feat | generated set | TTD | 0/1 |" in text
    assert text.count("| DQN |") == 2  # DQN reads the raw sonar: made once per regime, not per mapper
    assert "6 runs (6 made now)" in text and "mappers: paper, feat" in text
    trained = RunDir(out / "runs" / "feat" / "training-world" / "ttd-200").read_config()
    assert trained.som.endswith("training-noisy-feat.pt") and trained.env.world == "training"
    assert main(args) == 0 and "6 runs (0 made now)" in (out / "generality.md").read_text()


@pytest.mark.slow
def test_mapper_study_measures_each_candidate_once_and_writes_its_table(tmp_path):
    from torch_garl.experiments.mappers import run_mapper_study

    out = tmp_path / "mappers"
    kw = dict(candidates=["paper@training", "general@training"], test_seed=31, proof_seeds=1, minutes=0.5, rooms=1,
              steps=2000)
    text = run_mapper_study(out, **kw).read_text()
    assert "2 candidates (2 measured now)" in text and "| paper | training | 220 (" in text and "| general | training |" in text
    report = json.loads((out / "capacity" / "general@training.json").read_text())
    assert report["clone"]["readings"] == 4000 and report["overall"]["worlds"] == 1  # training + 1 room; 1 room tested
    assert "2 candidates (0 measured now)" in run_mapper_study(out, **kw).read_text()  # reused
    with pytest.raises(Exception, match="seed of its own"):
        run_mapper_study(out, candidates=["paper@training"], test_seed=7)
