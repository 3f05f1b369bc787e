"""The seeds of one DQN config as one batch (issue 31, item 1): P runs, robot i of one batched env the
robot of run i, and the P networks' forward and backward passes as one, each run landing in its own
run directory as the run it is alone (:class:`~torch_garl.learners.dqn.DQNLearner`).

What each run keeps as alone: its own ``EGreedyModule`` and random warm-up actions, its own replay
buffer, torch's global generator as the run alone holds it (put in place for its draws: the warm-up's
random actions, ε-greedy, the buffer's samples), its Adam moments and step counts, its target
network's soft update. What the batch does at once: the env step of every robot
(:class:`~torch_garl.learners.batch.RunBatch`), the actors' one-row forwards, and the forward and
backward passes of the runs' gradient steps, their weights stacked into [P, ...] tensors whose rows
the runs' own parameters are views of (:class:`StackedLinear`: each layer ``torch.baddbmm``, its
backward the products ``F.linear`` takes alone), then one fused Adam call over every run's own
tensors (each run's slice of a weight its own tensor: the kernel rounds an element by where it falls
in its tensor). :class:`StackedGreedyPolicy` is the same forward for the tests of several DQN runs in
one env. ``benchmarks/dqn_costs.py`` measures the gradient steps against the runs alone.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from .batch import BatchRobot, RunBatch
from .dqn import REPLAY_KEYS, DQNLearner, SonarQNet

__all__ = ["DQNBatch", "DQNBatchMember", "StackedGreedyPolicy", "StackedLinear", "layer_names", "stacked_q"]


class StackedLinear(torch.autograd.Function):
    """``F.linear`` of P networks at once: x [P, n, in], weight [P, out, in], bias [P, out] -> [P, n, out],
    row p as ``F.linear(x[p], weight[p], bias[p])`` computes it alone, forward and backward (autograd's
    own backward of ``baddbmm`` takes (x^T g)^T for the weight's gradient, which rounds otherwise than
    ``F.linear``'s g^T x)."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x, weight)
        return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))

    @staticmethod
    def backward(ctx, g):
        x, weight = ctx.saved_tensors
        return torch.bmm(g, weight), torch.bmm(g.transpose(1, 2), x), g.sum(1)


def layer_names(names) -> list[str]:
    """The linear layers of a :class:`~torch_garl.learners.dqn.SonarQNet`, in order, from its parameters'
    names (``….mlp.0.weight``, ``….mlp.0.bias``, ``….mlp.2.weight``, …)."""
    return sorted({n.rsplit(".", 1)[0] for n in names}, key=lambda s: int(s.rsplit(".", 1)[-1]))


def stacked_q(weights: dict, layers: list[str], clip: torch.Tensor, sonar: torch.Tensor) -> torch.Tensor:
    """Q [R, n, A] of R networks (``weights``: each parameter stacked, [R, ...]; ``layers``:
    :func:`layer_names`) for sonar [R, n, 16], each row as its :class:`~torch_garl.learners.dqn.SonarQNet`
    computes it alone for its n rows."""
    low, high = clip.unbind()
    h = ((sonar - low) / (high - low)).clamp(0.0, 1.0)
    for k, layer in enumerate(layers):
        h = StackedLinear.apply(h, weights[f"{layer}.weight"], weights[f"{layer}.bias"])
        if k < len(layers) - 1:
            h = torch.relu(h)
    return h


class StackedGreedyPolicy(TensorDictModuleBase):
    """The greedy policies of G DQN networks over an env of G groups of K robots (a batch of tests):
    ``action`` = argmax of group g's network for its K robots, as
    :class:`~torch_garl.learners.dqn.DQNGreedyPolicy` of that network acts on its own test's K robots."""

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, nets: Sequence[SonarQNet]):
        super().__init__()
        params = [dict(net.named_parameters()) for net in nets]
        self.layers = layer_names(params[0])
        self.weights = {n: torch.stack([p[n].detach() for p in params]) for n in params[0]}
        self.clip = nets[0].clip

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        sonar = td.get("sonar").float()
        groups = next(iter(self.weights.values())).shape[0]
        q = stacked_q(self.weights, self.layers, self.clip, sonar.reshape(groups, -1, sonar.shape[-1]))
        td.set("action", q.argmax(-1).reshape(sonar.shape[:-1]))
        return td


class DQNBatchMember(BatchRobot, DQNLearner):
    """A DQN run whose robot is robot :attr:`index` of a :class:`DQNBatch`'s env: the batch steps it and
    takes its gradient steps, as :meth:`~torch_garl.learners.dqn.DQNLearner.step` would. Its collector
    is never made (what making it does to the run alone is undone there, and its reset where the robot
    stands changes nothing of it); its own one-robot env is never stepped."""


class DQNBatch(RunBatch):
    """P DQN runs (:class:`DQNBatchMember`, configs that differ in their seeds only) as one batched env of
    P robots, their networks' weights stacked (see the module docstring). A run that converges or
    spends its budget ends there (its files written, as alone) and its robot idles in the batch.

    Args:
        members: the runs, in robot order (``DQNBatchMember`` instances, not yet stepped).
    """

    # ------------------------------------------------------------------ the stacked weights

    def _share(self) -> None:
        first = self.members[0]
        self.names = [n for n, _ in first.dqn_loss.named_parameters()]  # value_network_params.…
        self.layers = layer_names(self.names)
        self._params = [dict(m.dqn_loss.named_parameters()) for m in self.members]
        self._targets = [self._target_tensors(m) for m in self.members]
        self.weights = {n: torch.stack([p[n].detach() for p in self._params]).requires_grad_(True)
                        for n in self.names}  # [P, ...], the leaves the gradient goes to
        self.target_weights = {n: torch.stack([t[n].detach() for t in self._targets]) for n in self.names}
        for i in range(len(self.members)):
            for n in self.names:
                self._params[i][n].data = self.weights[n].detach()[i]
                self._targets[i][n].data = self.target_weights[n][i]

    @staticmethod
    def _target_tensors(m) -> dict[str, torch.Tensor]:
        """The target network's tensors of run ``m``, by the names of its parameters."""
        target = m.dqn_loss.target_value_network_params.flatten_keys()
        return {n: target[n.split(".", 1)[1]] for n, _ in m.dqn_loss.named_parameters()}

    def _own_tensors(self, m) -> None:
        i = self.members.index(m)
        for n in self.names:
            self._params[i][n].data = self._params[i][n].data.clone()
            self._targets[i][n].data = self._targets[i][n].data.clone()

    def _q(self, weights: dict, sonar: torch.Tensor) -> torch.Tensor:
        """Q [R, n, A] of R of the runs' networks (``weights``: [R, ...] each) for sonar [R, n, 16]."""
        return stacked_q(weights, self.layers, self.members[0].net.clip, sonar)

    def train(self, rows: list[int], batches: list) -> torch.Tensor:
        """One gradient step of runs ``rows`` on their replay batches (``DQNLoss``: the taken action's Q
        against the TD(0) target of the target network, L2, the mean over the batch), one fused Adam
        call, the soft target updates; returns the runs' losses [R]."""
        idx = torch.tensor(rows)
        every = len(rows) == len(self.members)
        weights = {n: (w if every else w[idx]) for n, w in self.weights.items()}
        batch = torch.stack(batches)  # [R, n]
        pred = self._q(weights, batch.get("sonar")).gather(-1, batch.get("action").unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            targets = {n: (w if every else w[idx]) for n, w in self.target_weights.items()}
            next_value = self._q(targets, batch.get(("next", "sonar"))).max(-1, keepdim=True).values
            gamma = torch.stack([self.members[i].dqn_loss.value_estimator.gamma for i in rows]).view(-1, 1, 1)
            not_terminated = (~batch.get(("next", "terminated"))).int()
            target = (batch.get(("next", "reward")) + gamma * not_terminated * next_value).squeeze(-1)
        losses = F.mse_loss(pred, target, reduction="none")
        own = [losses[j].mean() for j in range(len(rows))]  # each run's loss, reduced as alone
        for w in self.weights.values():
            w.grad = None
        torch.stack(own).sum().backward()
        with torch.no_grad():
            self._adam(rows)
            for i in rows:  # SoftUpdate: target.lerp_(source, 1 - eps)
                weight = 1 - self.members[i].target_updater.eps
                for n in self.names:
                    self._targets[i][n].lerp_(self._params[i][n].data, weight)
        return torch.stack(own).detach()

    def _adam(self, rows: list[int]) -> None:
        """Fused Adam for runs ``rows``, each run's parameters, gradients, moments and step counts its own
        tensors (its optimizer's state, made at its first step as Adam makes it)."""
        params, grads, avgs, sqs, steps = [], [], [], [], []
        group = self.members[rows[0]].optim.param_groups[0]
        for i in rows:
            optim = self.members[i].optim
            for n in self.names:
                p = self._params[i][n]
                state = optim.state[p]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float32)
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                params.append(p)
                grads.append(self.weights[n].grad[i])
                avgs.append(state["exp_avg"])
                sqs.append(state["exp_avg_sq"])
                steps.append(state["step"])
        beta1, beta2 = group["betas"]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, grads, avgs, sqs, [], steps, amsgrad=group["amsgrad"], lr=group["lr"],
                           beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                           maximize=group["maximize"])

    # ------------------------------------------------------------------ the tick

    def actions(self, running: list[int], phase: dict[int, tuple[bool, bool]]) -> torch.Tensor:
        """Actions [P] of the running robots ``running`` (``phase``: each run's (in its warm-up, in a trial)),
        each as its collector takes it alone: a random action in the warm-up (its env's ``rand_action``),
        else its network's argmax (one forward over the stacked weights, each row the one-row forward of
        the run's ``QValueActor``) passed through its own ``EGreedyModule`` (ε-greedy; greedy in a trial,
        where it draws nothing); torch's generator the run's own for its draws."""
        action = torch.zeros(len(self.members), dtype=torch.int64)  # (an idle robot's is not read)
        acting = [i for i in running if not phase[i][0]]
        with torch.no_grad():
            if acting:
                weights = self.weights if len(acting) == len(self.members) else \
                    {n: w[torch.tensor(acting)] for n, w in self.weights.items()}
                sonar = self.td.get("sonar")[torch.tensor(acting)].unsqueeze(1)  # [R, 1, 16]
                greedy = dict(zip(acting, self._q(weights, sonar)[:, 0].argmax(-1)))
            for i in running:
                m, (warmup, trial) = self.members[i], phase[i]
                if trial:
                    action[i] = greedy[i]
                    continue
                torch.set_rng_state(m.torch_rng)
                if warmup:  # the collector's random frames
                    action[i] = m.env.rand_action(TensorDict(batch_size=m.env.batch_size)).get("action")
                else:
                    with set_exploration_type(ExplorationType.RANDOM):
                        action[i] = m.egreedy(TensorDict({"action": greedy[i]}, batch_size=[])).get("action")
                m.torch_rng = torch.get_rng_state()
        return action

    def step(self, t0: float) -> None:
        """One step of every robot: each running run's action (random in its warm-up, ε-greedy, greedy
        in a trial), the env step, each run's frame into its buffer, the gradient steps due, then each
        run's counts, trials and end, as :meth:`~torch_garl.learners.dqn.DQNLearner.step` takes them."""
        running = [int(i) for i in np.flatnonzero(self.running)]
        phase = {i: (self.members[i].in_warmup, self.members[i].in_trial) for i in running}
        self.td.set("action", self.actions(running, phase))
        data, self.td = self.env.step_and_maybe_reset(self.td)
        terminated = data.get(("next", "terminated")).reshape(-1).tolist()
        reward = data.get(("next", "reward")).reshape(-1)
        frames = data.select(*REPLAY_KEYS).unbind(0)
        rows, batches = [], []
        for i in running:
            m, (warmup, trial) = self.members[i], phase[i]
            m.steps += 1
            m.reward_sum += float(reward[i:i + 1].sum())
            m.rb.add(frames[i])  # (as the collector's frame [1] extends it)
            if m.train_due(warmup):
                torch.set_rng_state(m.torch_rng)
                batches.append(m.rb.sample())
                m.torch_rng = torch.get_rng_state()
                rows.append(i)
        if rows:
            losses = self.train(rows, batches).tolist()
            for i, loss, batch in zip(rows, losses, batches):
                self.members[i].count_update(float(loss), batch)
        for i in running:
            m, (warmup, trial) = self.members[i], phase[i]
            m.count_step(warmup, trial, bool(terminated[i]))
            m.periodic(t0)
            if m.done:
                self._end(i, t0)
