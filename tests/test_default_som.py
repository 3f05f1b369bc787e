"""The shipped default SOM is what `torch-garl som build-default` makes from the code as it stands."""

import pytest
import torch

from torch_garl.perception.build import build_default_som
from torch_garl.perception.datasets import collect_sonar
from torch_garl.perception.som import default_som_path, load_som


@pytest.mark.slow
@pytest.mark.parametrize("name", ["default", "general"])
def test_build_default_rebuilds_the_shipped_som(name):
    """The same data, the same training: every count, index and table equal, every weight equal to a few
    float32 ulps (the last bit of a sum moves with the CPU's vector instructions: measured 1.2e-7 on an
    AMD EPYC against the machine that built the asset), and the same state for every reading."""
    shipped = load_som(default_som_path(name))
    config = None
    if name != "default":  # `som build-default --name general`: the shipped mapper config
        from torch_garl.config import load_config, mapper_config_path
        from torch_garl.perception.som import SomConfig

        config = load_config(SomConfig, mapper_config_path(name))
    rebuilt = build_default_som(None, config=config)  # the defaults of `som build-default`
    for k, v in shipped.state_dict().items():
        w = rebuilt.state_dict()[k]
        if k.endswith(".weight"):
            assert v.shape == w.shape and torch.allclose(v, w, rtol=0, atol=1e-6), k
        else:
            assert torch.equal(v, w), k
    x = torch.as_tensor(collect_sonar("training", 2000, robots=4, seed=11)[0])
    assert torch.equal(shipped(x), rebuilt(x))
