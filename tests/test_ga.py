"""The GA operators of paper §4 / protocol §5 on crafted Q-tables, the population's composition, and
batched chromosome evaluation."""

import math

import pytest
import torch

from torch_garl import ga
from torch_garl.errors import ConfigError
from torch_garl.rules.ga import GAConfig


Q_ROW = torch.tensor([[-0.9, -0.2, -0.5, -0.5, -1.4, -0.05]])  # one state, six actions


@pytest.mark.parametrize("action, n1", [(5, 1), (1, 2), (2, 4), (3, 4), (0, 5), (4, 6)])
def test_mutation_probability_is_n1_over_n1_plus_n2(action, n1):
    chrom = torch.tensor([action])
    # N1 = #{a : Q(s,a) >= Q(s,pi(s))} (pi(s) included), N2 = the rest; N1 + N2 = 6
    assert ga.mutation_probability(Q_ROW, chrom).item() == pytest.approx(n1 / 6)


def test_replacement_probabilities_sum_to_one_and_rank_like_q():
    chrom = torch.tensor([2])
    ps = ga.replacement_probabilities(Q_ROW, chrom)[0]
    assert ps.sum().item() == pytest.approx(1.0, abs=1e-6)
    order_q = torch.argsort(Q_ROW[0], descending=True)
    order_p = torch.argsort(ps, descending=True)
    assert torch.equal(order_q, order_p)
    expected = torch.softmax(Q_ROW[0, 2] / Q_ROW[0], 0)  # Eq. 3
    assert torch.allclose(ps, expected)


def test_q_of_zero_is_guarded():
    q = torch.tensor([[0.0, -0.5, -1.0]])
    ps = ga.replacement_probabilities(q, torch.tensor([1]), ceiling=-1e-6)[0]
    assert torch.isfinite(ps).all() and ps.sum().item() == pytest.approx(1.0, abs=1e-6)
    assert ps.argmax().item() == 0  # the action with Q = 0 is the best
    own_zero = ga.replacement_probabilities(q, torch.tensor([0]))[0]
    assert torch.isfinite(own_zero).all()


def test_crossover_swaps_where_q_values_agree():
    q = torch.tensor([[-0.5, -0.5, -3.0], [-0.1, -5.0, -0.1]])  # state 0: a0 ~ a1; state 1: a0 vs a1 differ
    a, b = torch.tensor([0, 0]), torch.tensor([1, 1])
    g = torch.Generator().manual_seed(0)
    swaps = torch.zeros(2)
    for _ in range(400):
        c1, c2 = ga.crossover(q, a, b, g)
        assert torch.equal(torch.sort(torch.stack([c1, c2]), 0).values, torch.stack([a, b]))  # genes are kept
        swaps += (c1 != a).float()
    # state 0: |Q diff| = 0 -> swap probability 1; state 1: diff 4.9 of a span 4.9 -> about 0
    assert swaps[0] == 400 and swaps[1] < 10


def test_mutation_rate_follows_q():
    """A gene changes with P_mut · (1 − Ps(own action)): the best action (P_mut = 1/4; Ps(0) = 0.46 by Eq. 3
    from Q(s, π(s)) / Q = 1, 0.1, 0.05, 0.033) at 0.25 · 0.54 = 0.135; the worst (P_mut = 1; Ps(3) ≈ 0)
    at 1.0. A uniform redraw would change them at 0.25 · 3/4 = 0.1875 and 0.75."""
    n = 20000
    q = torch.tensor([[-0.1, -1.0, -2.0, -3.0]]).expand(n, 4)
    g = torch.Generator().manual_seed(1)
    best = torch.zeros(1, n, dtype=torch.long)
    worst = torch.full((1, n), 3, dtype=torch.long)
    keep_best = math.exp(1.0) / sum(math.exp(-0.1 / x) for x in (-0.1, -1.0, -2.0, -3.0))
    keep_worst = math.exp(1.0) / sum(math.exp(-3.0 / x) for x in (-0.1, -1.0, -2.0, -3.0))
    changed_best = float((ga.mutate(q, best, g) != best).float().mean())
    changed_worst = float((ga.mutate(q, worst, g) != worst).float().mean())
    assert changed_best == pytest.approx(0.25 * (1 - keep_best), abs=0.012)  # 4 sigma of 20,000 draws
    assert changed_worst == pytest.approx(1 - keep_worst, abs=0.005)


def test_a_mutated_gene_takes_its_new_action_by_ps_not_uniformly():
    """Every gene holds the worst action (P_mut = 1), so each is redrawn from Ps (Eq. 3): Q = (−1, −1.5,
    −2, −3) gives Q(s, π(s)) / Q = 3, 2, 1.5, 1 and Ps = softmax of those ≈ (0.58, 0.21, 0.13, 0.08).
    The counts of 4,000 seeded draws pass a chi-square test against Ps (3 degrees of freedom, 16.27 at
    p = 0.001); a uniform draw gives about 1,000 each, a statistic in the thousands."""
    n = 4000
    q = torch.tensor([[-1.0, -1.5, -2.0, -3.0]]).expand(n, 4)
    ps = torch.softmax(torch.tensor([3.0, 2.0, 1.5, 1.0], dtype=torch.float64), 0)
    counts = torch.bincount(ga.mutate(q, torch.full((n,), 3), torch.Generator().manual_seed(0)), minlength=4)
    chi2 = float(((counts.double() - n * ps) ** 2 / (n * ps)).sum())
    assert chi2 < 16.27, (counts.tolist(), (n * ps).tolist())


def test_new_population_has_the_configured_composition():
    cfg = GAConfig(population=20, n_greedy=1, n_random=6)
    g = torch.Generator().manual_seed(0)
    q = -torch.rand(220, 9, generator=g)
    first = ga.new_population(q, None, None, cfg, g)
    assert first.shape == (20, 220) and first.dtype == torch.long
    assert torch.equal(first[0], q.argmax(-1))
    fitness = torch.arange(20).float()
    nxt = ga.new_population(q, first, fitness, cfg, g)
    assert nxt.shape == (20, 220) and torch.equal(nxt[0], q.argmax(-1))
    assert cfg.n_bred == 13
    # the bred chromosomes come from the fittest parents: they share more genes with them than random ones do
    parent = first[-1]
    bred_overlap = (nxt[1:14] == parent).float().mean()
    random_overlap = (nxt[14:] == parent).float().mean()
    assert bred_overlap > random_overlap


def test_random_chromosomes_use_p_sm_for_advice():
    g = torch.Generator().manual_seed(0)
    p = torch.tensor([0.0, 1.0, 0.5]).repeat_interleave(2000)
    c = ga.random_chromosomes(1, len(p), 11, g, n_base=9, advice_prob=p)[0]
    adv = c >= 9
    assert not adv[:2000].any() and adv[2000:4000].all()
    assert abs(adv[4000:].float().mean().item() - 0.5) < 0.05


def test_p_sm_matches_its_formula():
    q = torch.tensor([[-1.0, -0.5, -0.2, -0.8], [-0.3, -0.9, -1.0, -0.1], [-0.4, -0.4, -0.4, -0.4]])
    p = ga.p_sm(q, n_base=2)
    # (max over advice - min over A*) / (max over A* - min over A*)
    assert p[0].item() == pytest.approx((-0.2 - -1.0) / (-0.2 - -1.0))
    assert p[1].item() == pytest.approx((-0.1 - -1.0) / (-0.1 - -1.0))
    assert p[2].item() == pytest.approx(0.5)  # all equal: the advice actions' share of A*
    q[1, 3] = -0.95
    assert ga.p_sm(q, 2)[1].item() == pytest.approx((-0.95 - -1.0) / (-0.3 - -1.0))


def test_fitness_proportional_selection():
    g = torch.Generator().manual_seed(0)
    idx = ga.select_parents(torch.tensor([0.0, 0.0, 100.0, 0.0]), 500, g)
    assert (idx == 2).float().mean() > 0.99


def test_config_errors():
    from torch_garl import ConfigError

    with pytest.raises(ConfigError, match="exceeds the population"):
        GAConfig(population=5, n_greedy=1, n_random=6)


# ---------------------------------------------------------------- learnt states (authors' ICINCO papers)

def test_learnt_states_are_those_of_the_first_m_minus_k_moves_only():
    run = [3, 4, 5, 4, 6, 7, 5]  # M = 7 greedy moves before the local problem, K = 3: last moves 6, 7, 5
    learnt = ga.learnt_states(run, 3, 10)
    assert learnt.nonzero().flatten().tolist() == [3, 4]  # 5 is met again in the last K moves: open
    assert not ga.learnt_states(run, 0, 10).any()  # K = 0: every state open
    assert not ga.learnt_states(run, 7, 10).any()  # M <= K: nothing learnt yet


def test_a_learnt_state_keeps_its_greedy_action_through_selection_crossover_mutation_and_random_ones():
    S, A = 12, 5
    q = -torch.rand(S, A, generator=torch.Generator().manual_seed(0))
    cfg = ga.GAConfig(population=10, n_greedy=1, n_random=3)
    parents = torch.randint(A, (10, S), generator=torch.Generator().manual_seed(1))
    fitness = torch.arange(10.0)
    learnt = torch.zeros(S, dtype=torch.bool)
    learnt[[2, 7]] = True
    free = ga.new_population(q, parents, fitness, cfg, torch.Generator().manual_seed(2))
    held = ga.new_population(q, parents, fitness, cfg, torch.Generator().manual_seed(2), learnt=learnt)
    greedy = q.argmax(-1)
    assert (held[:, learnt] == greedy[learnt]).all()  # every chromosome, bred and random alike
    assert (free[:, learnt] != greedy[learnt]).any()  # ... where the operators would have changed them
    assert torch.equal(held[:, ~learnt], free[:, ~learnt])  # and nothing else moves


def test_elite_chromosomes_are_the_fittest_carried_over_unchanged_after_the_greedy_one():
    S, A = 12, 5
    q = -torch.rand(S, A, generator=torch.Generator().manual_seed(0))
    cfg = ga.GAConfig(population=10, n_greedy=1, elite=2, n_random=3)
    assert cfg.n_bred == 4
    parents = torch.randint(A, (10, S), generator=torch.Generator().manual_seed(1))
    fitness = torch.tensor([3.0, 9.0, 1.0, 9.0, 0.0, 7.0, 2.0, 2.0, 5.0, 4.0])  # a tie: the earlier first
    nxt = ga.new_population(q, parents, fitness, cfg, torch.Generator().manual_seed(2))
    assert torch.equal(nxt[0], q.argmax(-1)) and torch.equal(nxt[1], parents[1]) and torch.equal(nxt[2], parents[3])
    assert nxt.shape == (10, S)
    with pytest.raises(ConfigError, match="elite"):
        ga.GAConfig(population=10, n_greedy=1, elite=7, n_random=3)


def test_rank_bred_runs_the_same_bred_chromosomes_fittest_parents_first():
    S, A = 12, 5
    q = -torch.rand(S, A, generator=torch.Generator().manual_seed(0))
    parents = torch.randint(A, (10, S), generator=torch.Generator().manual_seed(1))
    fitness = torch.tensor([3.0, 9.0, 1.0, 9.0, 0.0, 7.0, 2.0, 2.0, 5.0, 4.0])
    cfg = ga.GAConfig(population=10, n_greedy=1, n_random=3)
    ranked_cfg = ga.GAConfig(population=10, n_greedy=1, n_random=3, rank_bred=True)
    plain = ga.new_population(q, parents, fitness, cfg, torch.Generator().manual_seed(2))
    ranked = ga.new_population(q, parents, fitness, ranked_cfg, torch.Generator().manual_seed(2))
    bred = slice(1, 1 + cfg.n_bred)
    assert torch.equal(ranked[0], plain[0]) and torch.equal(ranked[bred.stop:], plain[bred.stop:])
    # the same bred chromosomes, in another order
    assert sorted(map(tuple, ranked[bred].tolist())) == sorted(map(tuple, plain[bred].tolist()))
    # ... that of their parents' summed fitness, fittest first (the same draws give the same parents)
    g = torch.Generator().manual_seed(2)
    ga.random_chromosomes(cfg.n_random, S, A, g)
    idx = ga.select_parents(fitness, 2 * ((cfg.n_bred + 1) // 2), g, cfg.fitness_eps).reshape(-1, 2)
    promise = fitness[idx].sum(-1).repeat_interleave(2)[:cfg.n_bred]
    order = torch.sort(promise, descending=True, stable=True).indices
    assert torch.equal(ranked[bred], plain[bred][order])
    assert not torch.equal(order, torch.arange(cfg.n_bred))  # the test would see a change of order
