"""The policies against the paper's formulas: Boltzmann (Eq. 4) on a crafted Q row, by formula and by sampling."""

import math

import pytest
import torch
from tensordict import TensorDict

from torch_garl.rules.policy import BoltzmannPolicy, boltzmann_probabilities


def test_boltzmann_probabilities_are_eq_4_on_a_crafted_row():
    q = torch.tensor([0.0, -1.0, -2.0])  # the best action is the first; T = 0.5 doubles the gaps
    p = boltzmann_probabilities(q, torch.tensor(0.5))
    e = [math.exp(0.0), math.exp(-2.0), math.exp(-4.0)]
    assert torch.allclose(p, torch.tensor([x / sum(e) for x in e]), atol=1e-6)
    assert p[0] > 0.86 and p[2] < 0.02  # the likeliest action is the one of highest Q, not the lowest
    hot = boltzmann_probabilities(q, torch.tensor(100.0))
    assert (hot - 1 / 3).abs().max() < 0.01  # high temperature: nearly uniform


def test_boltzmann_policy_samples_eq_4_and_cools_the_visited_state_only():
    q = torch.tensor([[0.0, -1.0, -2.0], [-2.0, -1.0, 0.0]])
    pol = BoltzmannPolicy(q, t0=0.5, decay=1.0, floor=0.01, seed=0)  # decay 1: T stays 0.5 while sampling
    td = TensorDict({"state": torch.zeros(20000, dtype=torch.long)}, batch_size=[20000])
    freq = torch.bincount(pol(td).get("action"), minlength=3).double() / 20000
    assert torch.allclose(freq, boltzmann_probabilities(q[0], torch.tensor(0.5)).double(), atol=0.01)
    cooling = BoltzmannPolicy(q, t0=1.0, decay=0.5, floor=0.2, seed=0)
    for expected in (0.5, 0.25, 0.2):
        cooling(TensorDict({"state": torch.tensor([1])}, batch_size=[1]))
        assert cooling.temperature.tolist() == pytest.approx([1.0, expected])
