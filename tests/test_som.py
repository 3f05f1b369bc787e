"""Kohonen maps and the two-layer state mapper: training quality, reproducibility, files, the transform."""

import math

import pytest
import torch
from torchrl.envs import check_env_specs

from torch_garl import CheckpointError, make_env
from torch_garl.som import (KohonenMap, SomConfig, SonarToState, TwoLayerSOM, load_som, neighbourhood, save_som,
                            som_step, winners)


def clustered(n=3000, centres=8, dim=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = torch.rand(centres, dim, generator=g)
    labels = torch.randint(centres, (n,), generator=g)
    return (c[labels] + 0.02 * torch.randn(n, dim, generator=g)).clamp(0, 1)


def test_training_lowers_quantisation_error_five_fold_and_keeps_topology():
    x = clustered()
    m = KohonenMap(6, 6, 3, generator=torch.Generator().manual_seed(1))
    before = m.quantisation_error(x)
    m.fit(x, epochs=10, generator=torch.Generator().manual_seed(2))
    assert m.quantisation_error(x) * 5 <= before
    assert m.topographic_error(x) < 0.1
    assert m.hits.sum() == len(x)


def test_training_repeats_exactly_with_a_seed():
    x = clustered()
    maps = [KohonenMap(5, 5, 3, generator=torch.Generator().manual_seed(0)).fit(x, epochs=3, generator=torch.Generator().manual_seed(9))
            for _ in range(2)]
    assert torch.equal(maps[0].weight, maps[1].weight)


def test_bare_kohonen_maps_repeat_with_their_seed_whatever_the_global_rng():
    x = clustered(n=600)
    fits = []
    for global_seed in (1, 2):  # a bare map draws from its own generator, never the global RNG
        torch.manual_seed(global_seed)
        fits.append(KohonenMap(4, 4, 3, seed=5).fit(x, epochs=2))
    assert torch.equal(fits[0].weight, fits[1].weight) and torch.equal(fits[0].hits, fits[1].hits)
    assert torch.equal(KohonenMap(4, 4, 3).weight, KohonenMap(4, 4, 3, seed=0).weight)  # seed defaults to 0
    assert not torch.equal(KohonenMap(4, 4, 3, seed=6).fit(x, epochs=2).weight, fits[0].weight)


def test_som_step_moves_the_winner_towards_the_sample():
    grid = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
    w = torch.tensor([[0.0], [0.5], [1.0]])
    x = torch.tensor([[0.4]])
    assert winners(x, w).item() == 1
    h = neighbourhood(grid, winners(x, w), sigma=1.0)
    assert h[0, 1] == 1.0 and h[0, 0] == pytest.approx(math.exp(-0.5))
    new = som_step(w, grid, x, lr=0.5, sigma=0.1)
    assert new[1, 0] == pytest.approx(0.45, abs=1e-3)  # halfway to the sample
    assert new[0, 0] == pytest.approx(0.0, abs=1e-6)  # far outside the tiny neighbourhood


def fake_sonar(n=4000, seed=0):
    g = torch.Generator().manual_seed(seed)
    s = 0.15 + 2.5 * torch.rand(n, 16, generator=g)
    s[:, 10:14] = 0.3 + 0.7 * torch.rand(n, 4, generator=g)  # a wall on the right
    return s


def small_config(**kw):
    return SomConfig(layer2_rows=20, layer2_cols=11, epochs=2, **kw)


def test_two_layer_som_maps_to_220_states_and_table_equals_layer_two():
    som = TwoLayerSOM(small_config()).fit(fake_sonar())
    assert som.n_states == 220
    s = fake_sonar(500, seed=1)
    states = som(s)
    assert states.dtype == torch.long and states.shape == (500,)
    assert 0 <= int(states.min()) and int(states.max()) < 220
    assert torch.equal(states, som.state_direct(s))
    assert som(s.reshape(5, 100, 16)).shape == (5, 100)


def test_save_and_load_give_the_same_states(tmp_path):
    som = TwoLayerSOM(small_config(seed=3)).fit(fake_sonar())
    path = save_som(som, tmp_path / "som.pt")
    again = load_som(path)
    s = fake_sonar(300, seed=2)
    assert torch.equal(som(s), again(s))
    assert again.config == som.config


def test_two_layer_training_repeats_with_a_seed():
    a = TwoLayerSOM(small_config(seed=5)).fit(fake_sonar())
    b = TwoLayerSOM(small_config(seed=5)).fit(fake_sonar())
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_loading_a_bad_som_file_is_a_checkpoint_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a readable SOM file"):
        load_som(bad)
    torch.save({"format": "torch_garl.som", "version": 99}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_som(tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_som(tmp_path / "missing.pt")


@pytest.mark.parametrize("batch_size", [(), (6,)])
def test_transformed_env_passes_check_env_specs_with_states_in_range(batch_size):
    env = make_env("training", batch_size=batch_size, profile="noisy", som="default")
    check_env_specs(env)
    td = env.rollout(30, break_when_any_done=False)
    states = torch.cat([td["state"].reshape(-1), td["next", "state"].reshape(-1)])
    assert states.dtype == torch.long and 0 <= states.min() and states.max() <= 219
    assert env.observation_spec["state"].n == 220


def test_sonar_to_state_on_a_bare_env():
    from torchrl.envs import TransformedEnv

    som = load_som("default")
    env = TransformedEnv(make_env("corridor", profile="ideal", som=None), SonarToState(som))
    td = env.reset()
    assert td["state"].item() == som(td["sonar"]).item()


@pytest.mark.slow
def test_default_som_sees_many_states_along_a_scripted_wall_following_run():
    from torch_garl.controllers import WallFollower
    from torch_garl.policy import ControllerPolicy

    env = make_env("training", profile="noisy", seed=0)
    policy = ControllerPolicy(WallFollower(), env.action_values)
    td = env.rollout(2500, policy, break_when_any_done=False)
    assert td["next", "state"].unique().numel() >= 100
