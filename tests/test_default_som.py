"""The shipped default SOM is what `torch-garl som build-default` makes from the code as it stands."""

import pytest
import torch

from torch_garl.collect import collect_sonar
from torch_garl.build import build_default_som
from torch_garl.som import default_som_path, load_som


@pytest.mark.slow
def test_build_default_rebuilds_the_shipped_som_exactly():
    shipped = load_som(default_som_path())
    rebuilt = build_default_som(None)  # the defaults of `som build-default`
    for k, v in shipped.state_dict().items():
        assert torch.equal(v, rebuilt.state_dict()[k]), k
    x = torch.as_tensor(collect_sonar("training", 2000, robots=4, seed=11)[0])
    assert torch.equal(shipped(x), rebuilt(x))
