"""The SOM transform's float64 NumPy path gives torch's states exactly: on readings of every layout
(two layers tabulated or searched, one layer, memory), and on near ties, which it must leave to torch."""

import numpy as np
import pytest
import torch

from torch_garl.perception import som as som_module
from torch_garl.perception.nearest import NearestUnits, nearest_units, rounding_bound
from torch_garl.perception.som import SomConfig, SonarToState, TwoLayerSOM, load_som
from torch_garl.rules.env import Nomad200Env
from torchrl.envs import TransformedEnv


def _readings(n: int, seed: int = 0) -> torch.Tensor:
    return 0.1 + 2.6 * torch.rand(n, 16, generator=torch.Generator().manual_seed(seed))  # some beyond the clip range


def _fitted(**kw) -> TwoLayerSOM:
    return TwoLayerSOM(SomConfig(epochs=1, **kw)).fit(_readings(2000, seed=1))


@pytest.mark.parametrize("layout", ["default", "one layer", "searched layer 2", "other groups"])
def test_fast_unit_is_torchs_unit(layout, monkeypatch):
    if layout == "default":
        som = load_som("default")
    elif layout == "one layer":
        som = _fitted(layers=1, layer2_rows=6, layer2_cols=5)
    elif layout == "searched layer 2":
        monkeypatch.setattr(som_module, "TABLE_LIMIT", 0)
        som = _fitted(layer2_rows=6, layer2_cols=5)
        assert not som.tabulated
    else:
        som = _fitted(front_sonars=[15, 0, 1], right_sonars=[12], layer1_rows=3, layer1_cols=4)
    x = _readings(5000, seed=2)
    assert torch.equal(som.fast_unit(x), som.unit(x))
    assert som.fast_unit(x[7]).shape == () and int(som.fast_unit(x[7])) == int(som.unit(x[7]))
    assert som.fast_unit(x[:6].reshape(2, 3, 16)).shape == (2, 3)


def test_a_mapper_with_features_keeps_the_torch_path():
    som = _fitted(front_sonars=[], right_sonars=[], features=["right_distance", "front_distance"], layers=1,
                  layer2_rows=4, layer2_cols=4)
    assert not NearestUnits.applies(som)
    x = _readings(300)
    assert torch.equal(som.fast_unit(x), som.unit(x))


def test_exact_ties_and_near_ties_go_to_torch():
    """Two units equally near a reading: the float64 search cannot know which one float32 rounding makes
    torch pick, so it must not decide."""
    som = _fitted(layer1_rows=2, layer1_cols=2, layer2_rows=2, layer2_cols=2)
    x = torch.full((16,), 0.15 + 1.85 * 0.5)  # every scaled front reading 0.5
    w = som.front.weight.data
    w[0], w[1], w[2], w[3] = 0.5 + 0.125, 0.5 - 0.125, 0.0, 1.0  # units 0 and 1 both 0.125 · sqrt(5) from it
    w[1, 0] += 1e-7  # ... and one of them nearer by a rounding's worth
    som.refresh()
    fast = som._nearest or NearestUnits(som)
    xin = fast.inputs(x[None])
    winners, sure = fast.layer1(xin)
    assert not sure.any()  # left to torch
    assert int(som.fast_unit(x)) == int(som.unit(x))
    w[1, 0] += 0.01  # a clear winner: decided here
    som.refresh()
    _, sure = NearestUnits(som).layer1(xin)
    assert sure.all() and int(som.fast_unit(x)) == int(som.unit(x))


def test_nearest_units_on_a_hand_made_case():
    d = np.array([[[3.0, 1.0, 1.0 + 1e-9, 5.0]], [[0.5, 2.0, 4.0, 3.0]]])  # [N=2, G=1, U=4]
    best, sure = nearest_units(d, np.array([1e-6]))
    assert best.tolist() == [[1], [0]] and sure.tolist() == [False, True]


def test_the_bound_is_tight_enough_to_matter_rarely():
    som = load_som("default")
    w = som.front.weight.detach().double().numpy()
    assert 0 < rounding_bound(w) < 1e-4
    fast = NearestUnits(som)
    _, sure = fast.layer1(fast.inputs(_readings(20000, seed=3)))
    assert sure.mean() > 0.99


def test_the_fast_path_follows_new_weights():
    som = _fitted(layer2_rows=4, layer2_cols=4)
    x = _readings(500, seed=4)
    som.fast_unit(x)
    other = _fitted(layer2_rows=4, layer2_cols=4, seed=5)
    som.load_state_dict(other.state_dict())
    assert torch.equal(som.fast_unit(x), other.unit(x))


def test_the_transform_gives_the_torch_states_with_memory():
    som = _fitted(memory="turn", layer2_rows=4, layer2_cols=4)
    env = TransformedEnv(Nomad200Env(batch_size=(4,), seed=3), SonarToState(som))
    td = env.rollout(60)
    states = som(td["next", "sonar"], td["next", "omega"])
    assert torch.equal(td["next", "state"], states)
