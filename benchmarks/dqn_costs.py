"""Whether DQN's seeds would pay to go as one batch, and whether each would stay the run it is alone
(issue 31, item 1: "DQN may stay one process per seed if batching its networks does not pay; say which").

    python benchmarks/dqn_costs.py [--steps 600] [--updates 200] [--sizes 1 8 32] [--repeats 3]

Two tables, one torch thread:

1. **Where a DQN step goes alone** (``configs/dqn.yaml``, B = 1, after the warm-up, so that every step
   is a gradient step): the collector's frame (the ε-greedy actor, ``step_and_maybe_reset`` of the
   env and its ``SonarToState``, the collector's own bookkeeping), the replay buffer's ``extend`` and
   the gradient step (``ReplayBuffer.sample``, ``DQNLoss``, ``backward``, fused Adam, ``SoftUpdate``),
   each timed round the learner's own calls (``DQNLearner.step``'s parts).
2. **P networks' gradient steps, one by one against stacked** (P = ``--sizes``): P ``SonarQNet`` of
   ``dqn.hidden``, each with its own TorchRL ``DQNLoss`` (L2, a delayed target), fused Adam and
   ``SoftUpdate``, stepped one after another on their own replay batches, against the same P networks'
   weights stacked into [P, ...] tensors and one update for all (``torch.baddbmm`` layer by layer, the
   same TD(0) target, L2 loss and mean, ``backward``, one fused Adam over the stacked weights, the soft
   update by ``lerp_``). After ``--updates`` updates on the same batches, ``equal`` says whether every
   stacked network's weights, Adam moments and target weights are ``torch.equal`` to its one-by-one
   twin's; ``one-row action`` whether the greedy action's one-row forward (what the actor computes each
   step) gives the same Q-values batched ([P, 1, 16] by ``baddbmm``) as alone.

µs per network-update (table 2) and per step (table 1), best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from tensordict import TensorDict  # noqa: E402
from torchrl.modules import QValueActor  # noqa: E402
from torchrl.objectives import DQNLoss, SoftUpdate  # noqa: E402

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners import learner_class  # noqa: E402
from torch_garl.learners.dqn import REPLAY_KEYS, SonarQNet  # noqa: E402


def step_parts(steps: int, repeats: int) -> dict[str, float]:
    """µs per step of a DQN run's parts, best of ``repeats`` blocks of ``steps`` steps, after the warm-up."""
    cfg = load_config(RunConfig, "configs/dqn.yaml")
    learner = learner_class(cfg.learner)(cfg, None)
    while learner.in_warmup or len(learner.rb) < cfg.dqn.batch_size:
        learner.step()
    clock = time.perf_counter
    best: dict[str, float] = {}
    for _ in range(repeats):
        spent = {"collector frame": 0.0, "replay extend": 0.0, "gradient step": 0.0, "whole step": 0.0}
        frame, extend, train = learner._frames.__next__, learner.rb.extend, learner.train_step
        for _ in range(steps):  # the parts of DQNLearner.step, each timed
            t0 = clock()
            frames = frame()
            t1 = clock()
            extend(frames.select(*REPLAY_KEYS))
            t2 = clock()
            train()
            t3 = clock()
            spent["collector frame"] += t1 - t0
            spent["replay extend"] += t2 - t1
            spent["gradient step"] += t3 - t2
        t0 = clock()
        for _ in range(steps):
            learner.step()
        spent["whole step"] = clock() - t0
        for k, v in spent.items():
            best[k] = min(best.get(k, float("inf")), v / steps * 1e6)
    return best


class Alone:
    """One network as ``DQNLearner`` trains it: TorchRL's DQNLoss, fused Adam, SoftUpdate."""

    def __init__(self, net: SonarQNet, spec, gamma: float, lr: float, tau: float):
        self.net = net
        self.loss = DQNLoss(QValueActor(net, in_keys=["sonar"], spec=spec), loss_function="l2",
                            delay_value=True, double_dqn=False)
        self.loss.make_value_estimator(gamma=gamma)
        self.target = SoftUpdate(self.loss, tau=tau)
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=lr, fused=True)

    def update(self, batch: TensorDict) -> None:
        loss = self.loss(batch).get("loss")
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        self.target.step()


class _StackedLinear(torch.autograd.Function):
    """y = x W^T + b for [P, n, in] inputs and [P, out, in] weights, whose backward takes the products
    in the order ``F.linear``'s does alone (grad W = g^T x): autograd's own for ``baddbmm`` computes
    (x^T g)^T, which rounds otherwise."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x, weight)
        return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))

    @staticmethod
    def backward(ctx, g):
        x, weight = ctx.saved_tensors
        return torch.bmm(g, weight), torch.bmm(g.transpose(1, 2), x), g.sum(1)


class Stacked:
    """P networks' weights as [P, ...] tensors, one update for all, mirroring DQNLoss's operations."""

    def __init__(self, alone: list[Alone], gamma: float, lr: float, tau: float):
        names = [n for n in alone[0].loss.value_network_params.flatten_keys().keys() if n.endswith((".weight", ".bias"))]
        self.names = names
        self.params = [torch.stack([a.loss.value_network_params.flatten_keys()[n].data for a in alone])
                       .clone().requires_grad_(True) for n in names]
        self.target = [torch.stack([a.loss.target_value_network_params.flatten_keys()[n].data for a in alone])
                       .clone() for n in names]
        self.clip = alone[0].net.clip
        self.gamma = torch.tensor(gamma)  # (as the TD(0) estimator holds it)
        self.tau, self.lr = tau, lr
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        P = len(alone)
        self.adam_steps = [torch.zeros((), dtype=torch.float32) for _ in range(P * len(self.params))]

    def _adam(self) -> None:
        """Fused Adam, one call, each network's slice of each weight its own tensor: the kernel rounds an
        element by where it falls in its tensor (a SIMD lane or the tail), so one [P, ...] tensor would
        round some elements otherwise than P tensors alone."""
        def views(ts):
            return [t[i] for t in ts for i in range(t.shape[0])]
        torch._foreach_add_(self.adam_steps, 1)
        torch._fused_adam_(views(self.params), views([p.grad for p in self.params]), views(self.exp_avg),
                           views(self.exp_avg_sq), [], self.adam_steps, amsgrad=False, lr=self.lr, beta1=0.9,
                           beta2=0.999, weight_decay=0.0, eps=1e-8, maximize=False)

    def _q(self, params, sonar):  # [P, n, 16] -> [P, n, A], SonarQNet layer by layer
        low, high = self.clip.unbind()
        h = ((sonar - low) / (high - low)).clamp(0.0, 1.0)
        weights = {n: p for n, p in zip(self.names, params)}
        layers = sorted({n.rsplit(".", 1)[0] for n in self.names}, key=lambda s: int(s.rsplit(".", 1)[-1]))
        for k, layer in enumerate(layers):
            h = _StackedLinear.apply(h, weights[f"{layer}.weight"], weights[f"{layer}.bias"])
            if k < len(layers) - 1:
                h = torch.relu(h)
        return h

    def update(self, batch: TensorDict) -> None:  # batch [P, n]
        pred = self._q(self.params, batch["sonar"]).gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            next_value = self._q(self.target, batch["next", "sonar"]).max(-1, keepdim=True).values
        not_terminated = (~batch["next", "terminated"]).int()
        target = (batch["next", "reward"] + self.gamma * not_terminated * next_value).squeeze(-1)
        loss = (pred - target.detach()).pow(2).mean(-1).sum()  # each network's mean; its gradient its own
        for p in self.params:
            p.grad = None
        loss.backward()
        with torch.no_grad():
            self._adam()
            for t, p in zip(self.target, self.params):
                t.lerp_(p, self.tau)


def random_batches(P: int, updates: int, n: int, n_actions: int, seed: int) -> list[TensorDict]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(updates):
        out.append(TensorDict({
            "sonar": torch.rand(P, n, 16, generator=g) * 3.0,
            "action": torch.randint(0, n_actions, (P, n), generator=g),
            "next": {"sonar": torch.rand(P, n, 16, generator=g) * 3.0,
                     "reward": torch.rand(P, n, 1, generator=g) * 2 - 1,
                     "done": torch.rand(P, n, 1, generator=g) < 0.05,
                     "terminated": torch.rand(P, n, 1, generator=g) < 0.05}}, batch_size=[P, n]))
    return out


def networks(P: int, updates: int, repeats: int) -> dict:
    cfg = load_config(RunConfig, "configs/dqn.yaml")
    d = cfg.dqn
    learner = learner_class(cfg.learner)(cfg, None)  # for the spec and the clip
    spec, clip, n_actions = learner.action_spec, learner.clip, learner.n_actions
    batches = random_batches(P, updates, d.batch_size, n_actions, seed=P)
    best_alone = best_stacked = float("inf")
    for r in range(repeats):
        torch.manual_seed(r)
        alone = [Alone(SonarQNet(16, n_actions, d.hidden, clip), spec, d.gamma, d.lr, d.target_update)
                 for _ in range(P)]
        stacked = Stacked(alone, d.gamma, d.lr, d.target_update)
        t0 = time.perf_counter()
        for b in batches:
            for i, a in enumerate(alone):
                a.update(b[i])
        best_alone = min(best_alone, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for b in batches:
            stacked.update(b)
        best_stacked = min(best_stacked, time.perf_counter() - t0)
    equal = True
    for k, name in enumerate(stacked.names):
        for i, a in enumerate(alone):
            own = a.loss.value_network_params.flatten_keys()[name]
            mine = a.optim.state[own]
            equal &= torch.equal(stacked.params[k][i], own.data)
            equal &= torch.equal(stacked.target[k][i], a.loss.target_value_network_params.flatten_keys()[name].data)
            equal &= torch.equal(stacked.exp_avg[k][i], mine["exp_avg"])
            equal &= torch.equal(stacked.exp_avg_sq[k][i], mine["exp_avg_sq"])
    with torch.no_grad():  # the actor's one-row forward, batched against alone
        sonar = torch.rand(P, 1, 16, generator=torch.Generator().manual_seed(7)) * 3.0
        one_row = all(torch.equal(stacked._q(stacked.params, sonar)[i], a.net(sonar[i])) for i, a in enumerate(alone))
    n = updates * P
    return {"alone": best_alone / n * 1e6, "stacked": best_stacked / n * 1e6, "equal": bool(equal), "one_row": one_row}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print(f"# one torch thread; {platform.machine()}, Python {platform.python_version()}, torch {torch.__version__}, "
          f"load average {os.getloadavg()[0]:.1f}")
    parts = step_parts(args.steps, args.repeats)
    whole = parts["whole step"]
    print(f"\n## A DQN step alone (configs/dqn.yaml, B = 1, {args.steps} steps after the warm-up, best of {args.repeats})\n")
    print("| part | µs per step | share of the whole step |")
    print("|---|---|---|")
    for name, us in parts.items():
        print(f"| {name} | {us:,.0f} | {us / whole:.0%} |")
    print(f"\n## P networks' gradient steps ({args.updates} updates each, best of {args.repeats})\n")
    print("| P | one by one: µs per network-update | stacked: µs per network-update | one by one ÷ stacked "
          "| stacked equal to one by one | one-row action equal |")
    print("|---|---|---|---|---|---|")
    for P in args.sizes:
        r = networks(P, args.updates, args.repeats)
        print(f"| {P} | {r['alone']:,.0f} | {r['stacked']:,.0f} | {r['alone'] / r['stacked']:.2f} | "
              f"{'yes' if r['equal'] else 'no'} | {'yes' if r['one_row'] else 'no'} |")


if __name__ == "__main__":
    main()
