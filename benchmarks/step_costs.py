"""Where one learning step's time goes, TorchRL's own machinery against ours (issue 24, item 20).

    python benchmarks/step_costs.py [--steps 3000] [--repeats 3]

One robot (B = 1), the loop of the TTD learner (``TabularLearner.step_online``): a policy writes
``action``, ``env.step_and_maybe_reset`` steps the env (and its ``SonarToState`` transform), and
``TTDLoss`` updates Q. Every row without a policy takes the same uniformly random actions. Each row adds one layer, so
that the differences are the layers' costs:

- ``null env``: an ``EnvBase`` with the Nomad 200 env's specs whose ``_step`` only builds the
  observation TensorDict from constant tensors: TorchRL's per-step floor (``step`` + ``step_mdp`` +
  ``maybe_reset``);
- ``null env + transform``: the same inside ``TransformedEnv`` with a transform that adds ``state``
  from a constant (TorchRL's transform machinery, no SOM);
- ``simulator``: ``Simulator.step`` alone (physics, sonar; no TorchRL);
- ``Nomad200Env``: the env itself (simulator, reinforcement, failure monitor, the TensorDict);
- ``Nomad200Env + SonarToState``: the learners' env, with the default SOM;
- ``+ greedy policy``, ``+ Boltzmann policy + TTDLoss``: the whole TTD step.

Best of ``--repeats`` in one process, one torch thread; µs per step and steps/s.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs import EnvBase, Transform, TransformedEnv  # noqa: E402

from torch_garl import make_env  # noqa: E402
from torch_garl.rules.policy import BoltzmannPolicy, GreedyPolicy  # noqa: E402
from torch_garl.rules.ttd import TTDLoss  # noqa: E402


class NullEnv(EnvBase):
    """The Nomad 200 env's specs, and a ``_step`` that returns constant tensors: TorchRL's floor."""

    def __init__(self, like):
        super().__init__(batch_size=like.batch_size)
        self.observation_spec = like.observation_spec.clone()
        self.action_spec = like.action_spec.clone()
        self.reward_spec = like.reward_spec.clone()
        self.done_spec = like.done_spec.clone()
        self._obs = like.observation_spec.zero()
        self._false = torch.zeros(1, dtype=torch.bool)

    def _step(self, tensordict):
        obs = {k: v.clone() for k, v in self._obs.items()}
        return TensorDict({**obs, "reward": torch.zeros(1), "done": self._false.clone(),
                           "terminated": self._false.clone(), "truncated": self._false.clone()},
                          batch_size=self.batch_size)

    def _reset(self, tensordict=None, **kwargs):
        return TensorDict({k: v.clone() for k, v in self._obs.items()}, batch_size=self.batch_size).update(
            {"done": self._false.clone(), "terminated": self._false.clone(), "truncated": self._false.clone()})

    def _set_seed(self, seed):
        pass


class ConstantState(Transform):
    """Adds ``state`` = 0 to every observation (TorchRL's transform machinery, no SOM)."""

    def __init__(self, n_states: int):
        super().__init__(in_keys=["sonar"], out_keys=["state"])
        self.n_states = n_states

    def _call(self, next_tensordict):
        next_tensordict.set("state", torch.zeros((), dtype=torch.int64))
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        from torchrl.data import Categorical
        observation_spec["state"] = Categorical(self.n_states, shape=(), dtype=torch.int64)
        return observation_spec


def random_actions(steps: int, n_actions: int) -> torch.Tensor:
    """[steps] uniformly random actions, the same in every row."""
    return torch.randint(0, n_actions, (steps,), generator=torch.Generator().manual_seed(0))


def loop(env, steps: int, act=None, learn=None) -> float:
    """Seconds for ``steps`` steps of the learners' loop on ``env``."""
    td = env.reset()
    actions = random_actions(steps, env.action_spec.n)
    t = time.perf_counter()
    for k in range(steps):
        if act is None:
            td.set("action", actions[k])
        else:
            td = act(td)
        data, td = env.step_and_maybe_reset(td)
        if learn is not None:
            learn(data)
    return time.perf_counter() - t


def best(fn, repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def measure(steps: int, repeats: int) -> list[tuple[str, float]]:
    env = make_env("training", profile="noisy", seed=0)  # TransformedEnv(Nomad200Env, SonarToState)
    bare = make_env("training", profile="noisy", seed=0, som=None)
    null = NullEnv(bare)
    som = env.transform.som
    loss = TTDLoss(som.n_states, bare.n_actions, beta=0.35, lmbda=0.8, gamma=0.95, m=30)
    greedy = GreedyPolicy(loss.q)
    boltzmann = BoltzmannPolicy(loss.q, seed=0)

    def simulator():  # the same random actions as the env rows, without the failure monitor's restarts
        sim = bare.sim
        omega = bare._omega[random_actions(steps, bare.n_actions).numpy()]
        t = time.perf_counter()
        for k in range(steps):
            sim.step(omega[k:k + 1])
        return time.perf_counter() - t

    rows = [
        ("null env (TorchRL's step_and_maybe_reset)", best(lambda: loop(null, steps), repeats)),
        ("null env + transform", best(lambda: loop(TransformedEnv(NullEnv(bare), ConstantState(som.n_states)), steps), repeats)),
        ("simulator alone (no TorchRL)", best(simulator, repeats)),
        ("Nomad200Env", best(lambda: loop(bare, steps), repeats)),
        ("Nomad200Env + SonarToState (default SOM)", best(lambda: loop(env, steps), repeats)),
        ("+ greedy policy", best(lambda: loop(env, steps, act=greedy), repeats)),
        ("+ Boltzmann policy + TTDLoss (the TTD step)", best(lambda: loop(env, steps, act=boltzmann, learn=loss), repeats)),
    ]
    return [(name, seconds / steps) for name, seconds in rows]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = measure(args.steps, args.repeats)
    print(f"# B = 1, {args.steps} steps, best of {args.repeats}; {platform.machine()}, Python "
          f"{platform.python_version()}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| layer | µs per step | steps/s | added by this row (µs) |")
    print("|---|---|---|---|")
    before = None
    for name, s in rows:
        added = "" if before is None or name.startswith("simulator") else f"{(s - before) * 1e6:+.0f}"
        print(f"| {name} | {s * 1e6:.0f} | {1 / s:,.0f} | {added} |")
        if not name.startswith("simulator"):
            before = s
    sys.stdout.flush()


if __name__ == "__main__":
    main()
