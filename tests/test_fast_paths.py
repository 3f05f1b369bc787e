"""The fast paths give exactly what the plain ones give: the GA's hand-stepped rollout against
``env.rollout``, the C drive callback against pymunk's ``velocity_func``, the contact counts against a
``pre_solve`` handler; the env's TensorDicts on its device."""

import math

import numpy as np
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.learners import GARLLearner
from torch_garl.learners.garl import evaluate_population
from torch_garl.rules.policy import PopulationPolicy
from torch_garl.sim import Simulator, robot
from torch_garl.sim.world import Wall, World


def test_evaluate_population_returns_what_env_rollout_returns():
    cfg = load_config(RunConfig, "ga_rl", ["seed=2", "ga.population=8", "ga.n_random=2", "convergence.max_steps=500"])
    learner = GARLLearner(cfg)
    pop = torch.randint(learner.n_actions, (8, learner.som.n_states), generator=torch.Generator().manual_seed(4))
    start = learner.env.base_env.snapshot()
    env = learner.ga_env
    rng = env.base_env.rng_state()
    traj, fitness, executed, solved = evaluate_population(env, pop, start, 25)
    assert (fitness < 25).any() and (fitness == 25).any()  # rows that fail early are padded; others run on
    after = env.base_env.rng_state()
    env.base_env.set_rng_state(rng)
    ref = env.rollout(25, PopulationPolicy(pop), auto_reset=False, tensordict=env.reset(snapshot=start),
                      break_when_all_done=True)
    assert torch.equal(after, env.base_env.rng_state())  # as many sonar draws
    assert type(traj) is type(ref) and traj.batch_size == ref.batch_size and traj.names == ref.names
    keys = set(ref.keys(True, True))
    assert set(traj.keys(True, True)) == keys | {"mask"}
    for key in keys:
        a, b = traj.get(key), ref.get(key)
        assert a.dtype == b.dtype and torch.equal(a, b), key


def _box() -> World:
    pts = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    return World(name="box", walls=(Wall(pts, closed=True),), start_poses=np.array([[2.0, 2.0, 0.0]]))


def _trace(sim: Simulator, steps: int = 300) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    sim.place(np.arange(sim.batch), np.array([[3.5, 2.0, 0.3], [2.0, 3.6, 1.2], [0.6, 0.6, -2.0]]))
    poses, bumps = [], []
    for k in range(steps):
        out = sim.step(np.radians(rng.choice(np.arange(-40, 41, 10), size=sim.batch)))
        poses.append(out.poses)
        bumps.append(out.bumper)
        if k % 50 == 49:  # teleports give fresh bodies (and drop their contacts)
            sim.place(np.array([k % 3]), np.array([[2.0, 2.0, k * 0.1]]))
    return np.array(poses), np.array(bumps)


def test_c_drive_callback_moves_the_robots_as_pymunk_velocity_func_does(monkeypatch):
    fast = Simulator(_box(), batch=3)
    assert fast.bodies._fast_drive
    monkeypatch.setattr(robot, "_ffi", None)  # the public pymunk path
    plain = Simulator(_box(), batch=3)
    assert not plain.bodies._fast_drive
    a, b = _trace(fast), _trace(plain)
    assert a[1].any() and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_open_contact_counts_flag_the_steps_a_pre_solve_handler_sees():
    sim = Simulator(_box(), batch=3)
    bodies = sim.bodies
    seen = np.zeros(3, dtype=bool)

    def pre_solve(arbiter, space, data):  # the old way: one Python call per contact and sub-step
        for shape in arbiter.shapes:
            i = bodies._index.get(shape.body.id)
            if i is not None:
                seen[i] = True

    def begin(arbiter, space, data):
        bodies._begin(arbiter, space, data)

    bodies.space.on_collision(robot._ROBOT_TYPE, robot._WALL_TYPE, begin=begin, pre_solve=pre_solve,
                              separate=bodies._separate)
    rng = np.random.default_rng(1)
    sim.place(np.arange(3), np.array([[3.5, 2.0, 0.0], [2.0, 3.6, math.pi / 2], [2.0, 2.0, 0.0]]))
    touched = 0
    for k in range(200):
        seen[:] = False
        out = sim.step(np.radians(rng.choice(np.arange(-40, 41, 10), size=3)))
        assert np.array_equal(out.bumper, seen), k
        touched += int(seen.sum())
        if k % 40 == 39:
            sim.place(np.arange(3), np.array([[3.6, 1.0, 0.0], [2.0, 2.0, 1.0], [0.5, 3.0, math.pi]]))
    assert touched > 20


def test_env_builds_its_tensordicts_on_its_device_so_torchrl_does_not_copy_them():
    """``_step`` / ``_reset`` give TensorDicts on the env's device: without one, TorchRL copied every
    step's observation (``TensorDict.to``) when it set ``"next"`` (benchmarks/step_costs.py)."""
    from torch_garl import make_env

    env = make_env(som=None)
    reset = env._reset()
    assert reset.device == env.device
    out = env._step(reset.set("action", torch.tensor(4)))
    assert out.device == env.device
    data = env.step(env.reset().set("action", torch.tensor(4)))
    assert data.get("next").device == env.device


def test_step_costs_benchmark_prints_every_layer():
    import runpy
    from pathlib import Path

    bench = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "step_costs.py"))
    rows = bench["measure"](steps=20, repeats=1)
    assert [name for name, _ in rows][0].startswith("null env") and len(rows) == 7
    assert all(s > 0 for _, s in rows)


def test_the_step_tensordict_entries_are_separate_views_with_the_specs_dtypes():
    """The env's observation blocks (``rules/observation.py``): each entry its own columns, with the
    spec's dtype and shape; ``terminated`` is ``failure``, ``done`` either flag; the SOM transform's
    states are torch's own (``TwoLayerSOM.forward``)."""
    from torch_garl import make_env
    from torch_garl.rules.policy import RandomPolicy

    for batch in ((), (3,)):
        env = make_env("training", batch_size=batch, seed=4)
        td = env.rollout(150, RandomPolicy(env.action_spec.n, seed=1), break_when_any_done=False)
        nxt = td["next"]
        assert bool(nxt["failure"].any())  # the run holds failures and restarts
        for key, spec in env.observation_spec.items():
            assert nxt[key].dtype == spec.dtype and nxt[key].shape == (*batch, 150, *spec.shape[len(batch):]), key
        assert torch.equal(nxt["terminated"], nxt["failure"])
        assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
        assert torch.equal(nxt["state"], env.transform.som(nxt["sonar"]))
        step = env.rand_step(env.reset())["next"]
        before = {k: v.clone() for k, v in step.items()}
        step["d_right"].fill_(-1.0)
        step["done"].fill_(True)
        assert all(torch.equal(step[k], before[k]) for k in before if k not in ("d_right", "done"))
