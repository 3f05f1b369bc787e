"""The tabular learners' part (TTD and GA + RL): the TTD loss that holds the Q-table [S, |A*|] and its
online window, the online step, visit counts per SOM state, their share of the checkpoint, and the
SOM + table policy file."""

from __future__ import annotations

from pathlib import Path

import torch

from ..errors import CheckpointError, load_fault, warnings_unless_it_fails
from ..files.checkpoint import check_like, is_count, show
from ..files.policy_file import save_policy
from ..files.runs import atomic_torch_save
from ..perception.som import state_neighbourhood
from ..rules.ttd import TTDLoss
from .base import Learner

__all__ = ["TabularLearner", "VISITS_FILE", "read_visits"]

VISITS_FILE = "visits.pt"
"""Beside ``policy.pt`` in a run directory: {"visits": [S] int64, the learning steps taken in each SOM
state (the state the action was chosen in, greedy, exploring and chromosome steps alike),
"steps": the run's steps, "counted_from": the step counting began (0, or the step a checkpoint
without counts was resumed at)}. Written with the final policy; read by the test."""


@warnings_unless_it_fails()
def read_visits(run_path) -> dict | None:
    """The visit record of a run directory (see :data:`VISITS_FILE`), or None if it has none."""
    path = Path(run_path) / VISITS_FILE
    if not path.exists():
        return None
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
        visits = doc["visits"]
    except Exception as exc:  # a damaged or foreign file fails in many ways inside torch.load
        raise CheckpointError(f"{path}: not a readable visit record ({load_fault(exc)})") from None
    if not isinstance(visits, torch.Tensor) or visits.dim() != 1 or visits.dtype != torch.int64 \
            or bool((visits < 0).any()):
        raise CheckpointError(f"{path}: 'visits' must be a [S] int64 tensor of counts >= 0")
    return doc


class TabularLearner(Learner):
    """A :class:`Learner` whose policy is a Q-table over the SOM states, learnt by TTD(λ, m):
    ``self.loss`` (:class:`~torch_garl.rules.ttd.TTDLoss`) holds Q [S, |A*|] and the online window, and a
    checkpoint holds ``self.loss.state_dict()`` as ``ttd``; ``visits`` [S] counts the learning steps
    taken in each state. Every step the robot runs goes through the loss once (an online step, a GA
    generation's robot-time steps in its ``mask``), so a forward hook of the loss sums their reward
    into :attr:`reward_sum`."""

    LEARNED = (("ttd", "q"),)  # the Q-table [S, |A*|]

    def _init_model(self) -> None:
        t = self.cfg.ttd
        self.loss = TTDLoss(self.som.n_states, self.n_actions, beta=t.beta, lmbda=t.lmbda, gamma=t.gamma, m=t.m,
                            q_low=t.q_low, q_high=t.q_high, end_value=t.end_value, generator=torch.Generator().manual_seed(self.cfg.seed),
                            neighbours=state_neighbourhood(self.som, t.soft_sigma) if t.soft_sigma > 0 else None)
        self.visits = torch.zeros(self.som.n_states, dtype=torch.long)  # [S] learning steps per state
        self.visits_from = 0  # the step visit counting began (a resumed checkpoint without counts: later)
        self.loss.register_forward_hook(self._sum_reward, with_kwargs=True)

    def _sum_reward(self, loss: TTDLoss, args: tuple, kwargs: dict, out) -> None:
        """Forward hook of the TTD loss: add the reward of the steps it took in (those in ``mask``) to
        :attr:`reward_sum`."""
        td = args[0] if args else kwargs["tensordict"]
        keys = loss.tensor_keys
        reward = td.get(keys.reward)
        mask = td.get(keys.mask, None)
        if mask is not None:
            reward = reward.reshape(mask.shape)[mask.bool()]
        self.reward_sum += float(reward.sum())

    def step_online(self, policy) -> bool:
        """One step of ``policy`` in the single-robot env, with the online TTD update. Returns whether
        the step failed (the env has then restarted the robot)."""
        td = policy(self.td)
        self.visits[int(td.get("state"))] += 1
        td, self.td = self.env.step_and_maybe_reset(td)
        self.loss(td)  # Table 1, online: the window is flushed when the step ends the episode
        self.steps += 1
        return bool(td.get(("next", "terminated")))

    def learn_step(self, state: int, action: int, reward: float, next_state: int, terminated: bool,
                   done: bool) -> None:
        """What :meth:`step_online` learns from a step, for a step this learner's robot took in another
        env (a batch of runs, :mod:`~torch_garl.learners.batch`): the visit, the online TTD update, the
        reward and the step count, as the step's own tensordict would give them."""
        self.visits.numpy()[state] += 1  # (the NumPy view: a tensor's own indexing costs several times more)
        self.loss.observe(state, action, reward, next_state, terminated, done)
        self.reward_sum += reward
        self.steps += 1

    def count_visits(self, states: torch.Tensor) -> None:
        """Count learning steps taken in ``states`` [N] (SOM states; e.g. the executed chromosome steps)."""
        self.visits += torch.bincount(states.reshape(-1).long(), minlength=len(self.visits))

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        ttd = {k: v.detach().clone() if isinstance(v, torch.Tensor) else v for k, v in self.loss.state_dict().items()}
        return {**super().state_dict(), "ttd": ttd, "visits": self.visits.clone(), "visits_from": self.visits_from}

    def _load_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["ttd"])
        super()._load_state(state)
        if "visits" in state:
            self.visits.copy_(state["visits"])
            self.visits_from = int(state["visits_from"])
        else:  # a checkpoint from before visits were counted: count from here on
            self.visits.zero_()
            self.visits_from = self.steps

    def _optional_keys(self, state: dict) -> set:
        older = {"visits", "visits_from"} if "visits" not in state else set()  # older checkpoints lack them
        return super()._optional_keys(state) | older

    def _check_model_state(self, state: dict, ref: dict, fail) -> None:
        """The visit counts, and the TTD loss's state: Q [S, |A*|] finite, the window as
        :meth:`~torch_garl.rules.ttd.TTDLoss.window_fault` wants it."""
        if "visits" in state:
            check_like("visits", state["visits"], ref["visits"], fail)
            if bool((state["visits"] < 0).any()):
                fail("visits", "holds negative counts")
            if not is_count(state["visits_from"]) or (is_count(state["steps"]) and state["visits_from"] > state["steps"]):
                fail("visits_from", f"must be a whole number in [0, steps], found {show(state['visits_from'])}")
        ttd = state["ttd"]
        if not isinstance(ttd, dict):
            fail("ttd", f"must be the TTD loss's state_dict (a mapping), found {show(ttd)}")
        for key in ref["ttd"]:
            if key not in ttd:
                fail(f"ttd.{key}", "is missing")
        q = ttd["q"]
        check_like("ttd.q", q, ref["ttd"]["q"], fail)
        if not bool(torch.isfinite(q).all()):
            fail("ttd.q", "holds NaN or infinite values")
        fault = self.loss.window_fault(ttd["_extra_state"])
        if fault is not None:
            fail(".".join(filter(None, ("ttd._extra_state", fault[0]))), f"(the TTD window) {fault[1]}")

    # ------------------------------------------------------------------ outputs

    def exported_q(self) -> torch.Tensor:
        """The Q-table the policy file holds (its greedy policy the argmax): Q as it is (with ``convergence.confirm_steps``
        GA + RL's converged runs hold another: :meth:`GARLLearner.exported_q`)."""
        return self.loss.q.detach()

    def save_policy(self) -> None:
        save_policy(self.run_dir.policy_file, som=self.som, q=self.exported_q(),
                    action_values=self.env.base_env.action_values, advice=self.advice, config=self.cfg,
                    source=str(self.run_dir.path))
        atomic_torch_save({"visits": self.visits.clone(), "steps": self.steps, "counted_from": self.visits_from},
                          self.run_dir.path / VISITS_FILE)
