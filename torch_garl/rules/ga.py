"""The genetic algorithm of GA + RL (paper §3–4, protocol §5) as pure tensor functions.

A chromosome is a policy: a long tensor [S] holding one action of A* per state; a population is
[P, S]. Every random choice takes an explicit ``torch.Generator``. The Q-table [S, |A*|] biases
the operators: mutation is likelier where the chromosome's action looks poor (:func:`mutation_probability`),
replacements are drawn towards good actions (:func:`replacement_probabilities`, Eq. 3), crossover
swaps actions whose Q-values are alike (:func:`crossover`), and random chromosomes take advice
actions with probability P_SM (:func:`p_sm`, §4.1).
"""

from __future__ import annotations

import torch

from ..config import GAConfig

__all__ = [
    "GAConfig",
    "greedy_chromosome",
    "random_chromosomes",
    "p_sm",
    "mutation_probability",
    "replacement_probabilities",
    "crossover",
    "mutate",
    "select_parents",
    "new_population",
    "learnt_states",
]


def greedy_chromosome(q: torch.Tensor) -> torch.Tensor:
    """π*(s) = argmax_a Q(s, a): [S]."""
    return q.argmax(-1)


def p_sm(q: torch.Tensor, n_base: int) -> torch.Tensor:
    """P_SM(s) [S] (paper §4.1): (max over advice actions − min over A*) / (max over A* − min over A*).

    q [S, |A*|] with the advice actions after the first ``n_base``. Where every Q(s, ·) is equal the
    ratio is 0/0; there P_SM is the advice actions' share of A*.
    """
    n_all = q.shape[-1]
    if n_all == n_base:
        return torch.zeros(q.shape[0])
    lo, hi = q.amin(-1), q.amax(-1)
    adv = q[:, n_base:].amax(-1)
    span = hi - lo
    share = torch.full_like(span, (n_all - n_base) / n_all)
    return torch.where(span > 0, (adv - lo) / torch.where(span > 0, span, torch.ones_like(span)), share)


def random_chromosomes(n: int, n_states: int, n_actions: int, generator: torch.Generator,
                       n_base: int | None = None, advice_prob: torch.Tensor | None = None) -> torch.Tensor:
    """[n, S] random chromosomes. Without advice, each gene is uniform over the ``n_actions``.

    With ``advice_prob`` [S] (P_SM) and ``n_base`` < ``n_actions``: each gene is an advice action
    (uniform among A* − A) with probability P_SM(s), else a base action (uniform among A).
    """
    if advice_prob is None or n_base is None or n_base == n_actions:
        return torch.randint(n_actions, (n, n_states), generator=generator)
    base = torch.randint(n_base, (n, n_states), generator=generator)
    advice = n_base + torch.randint(n_actions - n_base, (n, n_states), generator=generator)
    take = torch.rand(n, n_states, generator=generator) < advice_prob[None, :]
    return torch.where(take, advice, base)


def _genes(q: torch.Tensor, chrom: torch.Tensor) -> torch.Tensor:
    """Q(s, π(s)) [..., S] for chromosomes [..., S]."""
    return torch.gather(q.expand(*chrom.shape, q.shape[-1]), -1, chrom[..., None])[..., 0]


def mutation_probability(q: torch.Tensor, chrom: torch.Tensor) -> torch.Tensor:
    """P_mutation(π(s)) = N1 / (N1 + N2) [..., S] (paper §4), N1 = #{a : Q(s,a) ≥ Q(s,π(s))}
    (π(s) itself included), N2 = #{a : Q(s,a) < Q(s,π(s))}."""
    own = _genes(q, chrom)
    n1 = (q >= own[..., None]).sum(-1)
    return n1.float() / q.shape[-1]


def replacement_probabilities(q: torch.Tensor, chrom: torch.Tensor, ceiling: float = -1e-6) -> torch.Tensor:
    """Ps(s, a_i) = exp(Q(s,π(s)) / Q(s,a_i)) / Σ_j exp(Q(s,π(s)) / Q(s,a_j)) [..., S, |A*|] (Eq. 3).

    Q ≤ 0 makes the ratio largest for the actions nearest 0, i.e. the best ones; Q is clamped below
    ``ceiling`` (< 0) so that a Q of 0 does not divide by zero.
    """
    qc = q.clamp(max=ceiling)
    own = _genes(qc, chrom)
    return torch.softmax(own[..., None] / qc, dim=-1)


def crossover(q: torch.Tensor, a: torch.Tensor, b: torch.Tensor, generator: torch.Generator,
              eps: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Q-aware crossover of parents a, b [S]: at each state the two actions are swapped with
    probability 1 − |Q(s,a(s)) − Q(s,b(s))| / (max_a Q(s,·) − min_a Q(s,·) + ε) (protocol §5)."""
    diff = (_genes(q, a) - _genes(q, b)).abs()
    span = q.amax(-1) - q.amin(-1) + eps
    swap = torch.rand(a.shape, generator=generator) < (1.0 - diff / span)
    return torch.where(swap, b, a), torch.where(swap, a, b)


def mutate(q: torch.Tensor, chrom: torch.Tensor, generator: torch.Generator, ceiling: float = -1e-6) -> torch.Tensor:
    """Q-biased mutation of chromosomes [..., S]: each gene mutates with P_mutation and, if it
    does, its new action is drawn from Ps (which may draw the old action again)."""
    p_mut = mutation_probability(q, chrom)
    ps = replacement_probabilities(q, chrom, ceiling)
    flat = ps.reshape(-1, ps.shape[-1])
    new = torch.multinomial(flat, 1, generator=generator).reshape(chrom.shape)
    hit = torch.rand(chrom.shape, generator=generator) < p_mut
    return torch.where(hit, new, chrom)


def select_parents(fitness: torch.Tensor, n: int, generator: torch.Generator, eps: float = 1e-3) -> torch.Tensor:
    """Fitness-proportional (roulette-wheel) selection: [n] indices into the population."""
    w = fitness.double().clamp(min=0) + eps
    return torch.multinomial(w, n, replacement=True, generator=generator)


def learnt_states(run: list[int] | torch.Tensor, open_steps: int, n_states: int) -> torch.Tensor:
    """The learnt states [S] bool of a greedy run (authors' ICINCO papers): the states met in the
    run's first M − K moves and not in its last K = ``open_steps`` (M = len(run), the states the
    greedy policy met, oldest first, up to the local problem). None is learnt when K = 0 or M <= K."""
    run = torch.as_tensor(run, dtype=torch.long).reshape(-1)
    learnt = torch.zeros(n_states, dtype=torch.bool)
    M = run.numel()
    if open_steps <= 0 or M <= open_steps:
        return learnt
    learnt[run[:M - open_steps]] = True
    learnt[run[M - open_steps:]] = False
    return learnt


def new_population(q: torch.Tensor, population: torch.Tensor | None, fitness: torch.Tensor | None, cfg: GAConfig,
                   generator: torch.Generator, n_base: int | None = None,
                   advice_prob: torch.Tensor | None = None, learnt: torch.Tensor | None = None) -> torch.Tensor:
    """The next population [P, S], in evaluation order: ``n_greedy`` greedy chromosomes, then the
    ``elite`` fittest of ``population`` unchanged (ties: the earlier), then the ``n_bred`` bred from
    ``population`` by fitness-proportional selection, Q-aware crossover and Q-biased mutation, then
    ``n_random`` random ones (``rank_bred``: the bred ones fittest parents first). With no previous
    population (the first), the elite and bred ones are random too. At ``learnt`` states [S] bool
    every chromosome, bred or random, keeps the greedy action (the random draws are made all the
    same, so the rest of the population does not depend on ``learnt``)."""
    S, A = q.shape
    greedy = greedy_chromosome(q)
    parts = [greedy[None].expand(cfg.n_greedy, S)]
    randoms = random_chromosomes(cfg.n_random, S, A, generator, n_base, advice_prob)
    n_bred = cfg.n_bred
    if population is None or fitness is None:
        parts.append(random_chromosomes(cfg.elite + n_bred, S, A, generator, n_base, advice_prob))
        n_bred = 0
    elif cfg.elite:
        order = torch.sort(fitness, descending=True, stable=True).indices
        parts.append(population[order[:cfg.elite]])
    if n_bred:
        pairs = (n_bred + 1) // 2
        idx = select_parents(fitness, 2 * pairs, generator, cfg.fitness_eps).reshape(pairs, 2)
        children = []
        for i, j in idx.tolist():
            children.extend(crossover(q, population[i], population[j], generator, cfg.crossover_eps))
        bred = mutate(q, torch.stack(children[:n_bred]), generator, cfg.q_ceiling)
        if cfg.rank_bred:  # fittest parents first; the same chromosomes either way
            promise = fitness.double()[idx].sum(-1).repeat_interleave(2)[:n_bred]
            bred = bred[torch.sort(promise, descending=True, stable=True).indices]
        parts.append(bred)
    parts.append(randoms)
    pop = torch.cat(parts).long()
    if learnt is not None and bool(learnt.any()):
        pop = torch.where(learnt[None, :], greedy[None, :], pop)
    return pop
