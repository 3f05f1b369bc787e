"""GACollector: one GA generation per batch, exactly what an env rollout of the population gives."""

import numpy as np
import pytest
import torch

from torch_garl import GACollector, PopulationPolicy, make_env
from torch_garl.learners.garl import evaluate_population
from torch_garl.rules.ga_collector import generation_fitness, generations_together
from torch_garl.perception.som import SonarToState
from torch_garl.rules.env import Nomad200Env
from torchrl.envs import TransformedEnv

P, SOLVE = 4, 25


@pytest.fixture(scope="module")
def ga_env():
    return make_env("training", batch_size=(P,), profile="noisy", seed=5)


def _population(seed: int, n_states: int = 220, n_actions: int = 9) -> torch.Tensor:
    return torch.randint(n_actions, (P, n_states), generator=torch.Generator().manual_seed(seed))


def test_generation_fitness_on_hand_made_failures():
    # chromosome 0 fails at step 2, 1 never (reaches solve_steps = 4), 2 fails at its first step,
    # 3 never fails but the rollout stopped at 3 steps < solve_steps
    term = torch.tensor([[0, 0, 1, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]], dtype=torch.bool)
    fitness, executed, solved = generation_fitness(term, solve_steps=4)
    assert fitness.tolist() == [2.0, 4.0, 0.0, 4.0]
    assert executed.tolist() == [3, 4, 1, 4]
    assert solved.tolist() == [False, True, False, True]
    fitness, executed, solved = generation_fitness(term[:, :3], solve_steps=4)
    assert executed.tolist() == [3, 3, 1, 3] and not solved.any()


def test_a_batch_is_the_rollout_of_the_population_from_the_start_state(ga_env):
    base = ga_env.base_env
    ga_env.reset()
    start, rng = base.snapshot(), base.rng_state()
    pop = _population(0)
    gen = GACollector(ga_env, pop, start=start, solve_steps=SOLVE).rollout()
    base.set_rng_state(rng)
    ref = ga_env.rollout(SOLVE, PopulationPolicy(pop), auto_reset=False, tensordict=ga_env.reset(snapshot=start),
                         break_when_all_done=True)
    traj = gen["trajectory"]
    assert gen.batch_size == (P,) and traj.shape == ref.shape and traj.shape[1] <= SOLVE
    for key in ("state", "action", ("next", "reward"), ("next", "state"), ("next", "terminated")):
        assert torch.equal(traj.get(key), ref.get(key)), key
    fitness, executed, solved = generation_fitness(ref.get(("next", "terminated")).squeeze(-1), SOLVE)
    assert torch.equal(gen["fitness"], fitness) and torch.equal(gen["executed"], executed)
    assert torch.equal(gen["solved"], solved)
    mask = traj.get("mask")
    assert torch.equal(mask.sum(1), executed) and torch.equal(mask, mask.cummin(1).values)  # a prefix
    assert (traj.get("action")[mask] == pop[torch.arange(P)[:, None].expand_as(mask)[mask],
                                            traj.get("state")[mask]]).all()  # robot i follows chromosome i


def test_evaluate_population_is_one_collector_batch(ga_env):
    base = ga_env.base_env
    ga_env.reset()
    start, rng = base.snapshot(), base.rng_state()
    pop = _population(1)
    traj, fitness, executed, solved = evaluate_population(ga_env, pop, start, SOLVE)
    base.set_rng_state(rng)
    gen = GACollector(ga_env, pop, start=start, solve_steps=SOLVE).rollout()
    assert torch.equal(traj.get("action"), gen["trajectory"].get("action"))
    assert torch.equal(traj.get("mask"), gen["trajectory"].get("mask"))
    assert torch.equal(fitness, gen["fitness"]) and torch.equal(solved, gen["solved"])


def test_iteration_yields_generations_with_the_population_set_between_them(ga_env):
    ga_env.reset()
    start = {k: v[:1] for k, v in ga_env.base_env.snapshot().items()}  # one row fills every robot
    collector = GACollector(ga_env, _population(2), start=start, solve_steps=SOLVE, max_generations=3)
    seen = []
    collector.post_collect_hook = lambda gen: seen.append(gen["trajectory"].get("action")[:, 0].clone())
    pops, starts = [], []
    for i, gen in enumerate(collector):
        pops.append(collector.population)
        first_states = gen["trajectory"].get("state")[:, 0]
        starts.append(first_states)
        assert torch.equal(gen["trajectory"].get("action")[:, 0], collector.population[torch.arange(P), first_states])
        collector.set_population(_population(10 + i))
    assert len(pops) == 3 == collector.generations == len(seen)
    assert not torch.equal(pops[0], pops[1])
    # every generation starts from the one start state: the same first SOM state for every robot
    assert all(torch.equal(s, starts[0]) for s in starts) and len(set(starts[0].tolist())) == 1
    state = collector.state_dict()
    assert state["generations"] == 3 and torch.equal(state["population"], _population(12))


def test_bad_inputs_are_refused_in_words(ga_env):
    with pytest.raises(ValueError, match="batched"):
        GACollector(make_env("training"), solve_steps=SOLVE)
    with pytest.raises(ValueError, match=r"\[P=4, S\]"):
        GACollector(ga_env, torch.zeros(3, 220, dtype=torch.long), solve_steps=SOLVE)
    with pytest.raises(ValueError, match="solve_steps"):
        GACollector(ga_env, solve_steps=0)
    with pytest.raises(RuntimeError, match="set_population"):
        GACollector(ga_env, solve_steps=SOLVE).rollout()


def test_generations_together_are_each_population_in_its_own_env():
    """Three populations, each from its own start, in one env of three groups: each group's generation is
    its population's in its own env (trajectories of their own lengths, fitness, generator after it),
    and torch's global generator is not drawn from."""
    seeds, starts, pops = [3, 4, 5], [], []
    envs = [make_env("training", batch_size=(P,), profile="noisy", seed=s) for s in seeds]
    for k, env in enumerate(envs):
        td = env.reset()
        for _ in range(3 + 4 * k):  # somewhere along a path of its own
            td = env.step_and_maybe_reset(td.set("action", torch.full((P,), 3)))[1]
        starts.append({key: v[:1] for key, v in env.base_env.snapshot().items()})
        pops.append(_population(10 + k))
    som = envs[0].transform.som
    together = TransformedEnv(Nomad200Env(envs[0].base_env.config, batch_size=(len(seeds) * P,), seeds=seeds),
                              SonarToState(som, group=P))
    for k, env in enumerate(envs):
        together.base_env.set_rng_state(env.base_env.rng_state(), robot=k * P)
    global_rng = torch.get_rng_state()
    gens = generations_together(together, pops, starts, SOLVE)
    assert torch.equal(torch.get_rng_state(), global_rng)
    lengths = set()
    for k, env in enumerate(envs):
        alone = GACollector(env, pops[k], start=starts[k], solve_steps=SOLVE).rollout()
        assert gens[k].shape == alone.shape and gens[k]["trajectory"].shape == alone["trajectory"].shape
        for key in alone.keys(True, True):
            assert torch.equal(gens[k].get(key), alone.get(key)), key
        assert torch.equal(together.base_env.rng_state(robot=k * P), env.base_env.rng_state())
        lengths.add(alone["trajectory"].shape[1])
    assert len(lengths) > 1  # (groups that stopped before others idled meanwhile)


def test_a_chromosome_past_its_first_failure_stands_there_and_changes_nothing_of_the_others():
    """In a generation a robot stands from the step after its first failure (``Nomad200Env.set_standing``):
    the generation is TorchRL's ``env.rollout`` of every robot going (every entry, the generator after
    it), the standing robots cast no sonar, and each is left as it was at its first failure (every
    entry of the env's snapshot): a reset after it restarts it from there."""
    env = make_env("training", batch_size=(6,), profile="noisy", seed=9)
    base = env.base_env
    td = env.reset()
    for _ in range(10):  # (from here the chromosomes fail after 6 to 35 steps)
        td = env.step_and_maybe_reset(td.set("action", torch.full((6,), 3)))[1]
    start, rng = base.snapshot(), base.rng_state()
    pop = torch.randint(9, (6, 220), generator=torch.Generator().manual_seed(21))
    cast_rows = []
    cast = base.sim.caster.cast
    base.sim.caster.cast = lambda poses, *a, **k: cast_rows.append(len(poses)) or cast(poses, *a, **k)
    try:
        gen = GACollector(env, pop, start=start, solve_steps=40).rollout()
    finally:
        del base.sim.caster.cast
    after, rng_after = base.snapshot(), base.rng_state()
    executed = gen["executed"]
    assert len(set(executed.tolist())) > 2 and int(executed.min()) < gen["trajectory"].shape[1]  # robots fail apart
    assert sum(cast_rows) < 6 * len(cast_rows) and len(cast_rows) == gen["trajectory"].shape[1]

    base.set_rng_state(rng)  # the same generation with every robot going, step by step
    td = env.reset(snapshot=start)
    steps, snaps = [], []
    for _ in range(gen["trajectory"].shape[1]):
        td = env.step(PopulationPolicy(pop)(td))
        steps.append(td)
        snaps.append(base.snapshot())
        td = env.step_mdp(td)
    ref = torch.stack(steps, 1)
    pick = torch.minimum(torch.arange(ref.shape[1])[None, :], executed[:, None] - 1)
    ref = ref.apply(lambda x: x[torch.arange(6)[:, None], pick], batch_size=ref.shape)
    traj = gen["trajectory"]
    for key in ref.keys(True, True):
        assert torch.equal(traj.get(key), ref.get(key)), key
    assert torch.equal(rng_after, base.rng_state())
    for i, e in enumerate(executed.tolist()):  # each robot as at its first failure (or the last step)
        for key, value in after.items():
            assert np.array_equal(value[i], snaps[e - 1][key][i]), (i, key)
    assert not base.sim.standing.any() and not base.sim.bodies.parked.any()
