"""The Boltzmann policy's float64 NumPy draw gives torch's actions and temperatures exactly, and leaves
to torch the draws that fall within a rounding of a cumulative probability."""

import numpy as np
import torch
from tensordict import TensorDict

from torch_garl.rules import policy as policy_module
from torch_garl.rules.policy import BoltzmannPolicy, boltzmann_draw, boltzmann_probabilities


def _torch_forward(pol: BoltzmannPolicy, td):
    """The draw as torch alone takes it (the policy before its NumPy path)."""
    s = td.get("state")
    t = pol.temperature[s]
    p = boltzmann_probabilities(pol.q.detach()[s], t)
    u = torch.rand((*s.shape, 1), generator=pol.generator)
    action = (p.cumsum(-1) < u).sum(-1).clamp(max=p.shape[-1] - 1)
    pol.temperature[s] = torch.clamp(t * pol.decay, min=pol.floor)
    return action


def _run(batch: tuple, steps: int, torch_only: bool, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q = -20 * torch.rand(30, 9, generator=g)  # a learnt table's range
    q[3] = q[3, 0]  # a row of equal values
    pol = BoltzmannPolicy(q, t0=1.0, decay=0.97, floor=0.01, seed=seed)  # cools to the floor within the run
    actions = []
    for _ in range(steps):
        td = TensorDict({"state": torch.randint(30, batch, generator=g)}, batch_size=batch)
        actions.append(_torch_forward(pol, td) if torch_only else pol(td)["action"])
    return torch.stack(actions), pol.temperature.clone(), pol.generator.get_state()


def test_the_numpy_draw_is_torchs_draw():
    for batch in ((), (7,)):
        a, t, g = _run(batch, 1500, torch_only=False)
        b, u, h = _run(batch, 1500, torch_only=True)
        assert a.dtype == b.dtype == torch.int64 and a.shape == b.shape
        assert torch.equal(a, b) and torch.equal(t, u) and torch.equal(g, h)


def test_draws_near_a_cumulative_probability_go_to_torch(monkeypatch):
    q = np.array([[0.0, -1.0, -2.0]], dtype=np.float32)
    t = np.array([0.5], dtype=np.float32)
    cdf = np.cumsum(np.exp(q[0] / t[0])) / np.exp(q[0] / t[0]).sum()
    action, sure = boltzmann_draw(q, t, np.array([cdf[0] + 1e-7]))
    assert not sure[0]
    action, sure = boltzmann_draw(q, t, np.array([cdf[0] + 1e-3]))
    assert sure[0] and action[0] == 1
    monkeypatch.setattr(policy_module, "CDF_BOUND", 2.0)  # every draw unsure: all through torch's softmax
    a, t, g = _run((5,), 300, torch_only=False, seed=1)
    b, u, h = _run((5,), 300, torch_only=True, seed=1)
    assert torch.equal(a, b) and torch.equal(t, u)


def test_the_float32_quotient_and_cooling_are_torchs():
    g = torch.Generator().manual_seed(2)
    q = -30 * torch.rand(20000, generator=g)
    t = torch.rand(20000, generator=g).clamp(min=0.01)
    assert np.array_equal((q / t).numpy(), q.numpy() / t.numpy())
    cooled = torch.clamp(t * 0.999, min=0.01)
    assert np.array_equal(cooled.numpy(), np.maximum(t.numpy() * np.float32(0.999), np.float32(0.01)))
