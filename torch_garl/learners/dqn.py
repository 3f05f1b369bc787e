"""The baseline a user would pick today: TorchRL's stock DQN on the raw sonar (no SOM).

:class:`DQNLearner` learns the same task as the tabular learners, in the same env (same reward,
failures and restarts, protocol §3), with the same convergence test and learning-time count (protocol §7):

* the Q-network is :class:`SonarQNet`: the 16 sonar readings, clipped to the SOM's pre-processing
  range (``[0.15, 2.0]`` m by default, protocol §2) and scaled to [0, 1], then a ``torchrl.modules.MLP``
  (``dqn.hidden``, ReLU) to one Q-value per action of A*; it reads only ``sonar`` — the SOM's
  ``state`` that the env also carries is ignored;
* the actor is a ``torchrl.modules.QValueActor``; exploration an ``EGreedyModule`` whose ε decays
  linearly from ``dqn.eps_start`` to ``dqn.eps_end`` over ``dqn.eps_steps`` exploration steps;
* the robot is driven by a ``torchrl.collectors.Collector`` of one frame per batch, as TorchRL's DQN
  scripts drive theirs: ``init_random_frames`` = ``dqn.warmup`` steps of uniformly random actions
  first, then the ε-greedy actor (``ExplorationType.RANDOM``), or the greedy actor during a greedy
  trial (``ExplorationType.DETERMINISTIC``: the ε-greedy module passes the argmax through); one frame
  a batch, so that every action is taken by the network as the gradient step before left it;
* every frame goes to a ``torchrl.data.ReplayBuffer`` over a ``LazyTensorStorage`` of
  ``dqn.buffer_size`` (``replay_buffer.extend``); after the warm-up, every ``dqn.train_every``-th step
  is one Adam step on ``torchrl.objectives.DQNLoss`` (one-step TD target, γ = ``dqn.gamma``, L2 loss,
  a delayed target network) over ``dqn.batch_size`` transitions, followed by a ``SoftUpdate``
  (τ = ``dqn.target_update``) of the target network;
* after every ``dqn.test_every``-th failure during exploration a greedy trial runs (the network keeps
  learning); a trial of ``convergence.window`` steps without a failure is convergence. Failures in the
  warm-up are counted but start no trial (the collector's random frames take no policy). Every env
  step (warm-up, exploration, greedy trials, the final window) is a learning step.

The learner sets no thread count; on a CPU, one thread (``torch.set_num_threads(1)``, as ``torch-garl
train`` and ``compare`` set it) is the fastest for its small network.

It has no Q-table: :class:`~torch_garl.learners.base.Learner` holds none, and a DQN checkpoint none.

The policy file (``policy.pt``) is a ``torch.save`` dict of tensors and a JSON string (no pickled
objects): ``{"format": "torch_garl.dqn_policy", "version": 1, "metadata": "<json>", "tensors": {...}}``
with the :class:`SonarQNet` state dict (``clip`` [2], ``mlp.*``) and ``action_values`` [A];
:func:`load_dqn_policy` rebuilds the network from it with torch alone.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from ..config import to_dict
from ..errors import CheckpointError, ExportError
from ..files.policy_file import DQN_POLICY_FORMAT, DQN_POLICY_VERSION, read_tensor_payload
from ..files.runs import atomic_torch_save
from ..version import __version__
from .base import GreedyTrials, Learner

__all__ = ["DQNLearner", "SonarQNet", "DQNGreedyPolicy", "load_dqn_policy", "read_dqn_policy_file",
           "DQN_POLICY_FORMAT", "DQN_POLICY_VERSION", "REPLAY_KEYS"]

REPLAY_KEYS = ("sonar", "action", ("next", "sonar"), ("next", "reward"), ("next", "done"), ("next", "terminated"))
"""What the replay buffer keeps of each collected frame: what ``DQNLoss`` reads."""

class SonarQNet(nn.Module):
    """sonar [*, n_sonars] (m) -> Q [*, n_actions]: clip to ``clip`` = [low, high] m, scale to [0, 1],
    then an MLP with ReLU hidden layers of widths ``hidden``."""

    def __init__(self, n_sonars: int, n_actions: int, hidden: list[int], clip: tuple[float, float]):
        super().__init__()
        self.register_buffer("clip", torch.tensor([float(clip[0]), float(clip[1])], dtype=torch.float32))
        self.mlp = MLP(in_features=n_sonars, out_features=n_actions, num_cells=list(hidden),
                       activation_class=nn.ReLU)

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        low, high = self.clip.unbind()
        return self.mlp(((sonar - low) / (high - low)).clamp(0.0, 1.0))

    @torch.no_grad()
    def act(self, sonar: torch.Tensor) -> torch.Tensor:
        """Greedy action indices [*] for sonar [*, n_sonars]."""
        return self(sonar.float()).argmax(-1)


class DQNGreedyPolicy(TensorDictModuleBase):
    """A TensorDict policy from a :class:`SonarQNet`: ``action`` = argmax_a Q(sonar, a) (no learning)."""

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, net: SonarQNet):
        super().__init__()
        self.net = net

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.net.act(td.get("sonar")))
        return td


class DQNLearner(GreedyTrials, Learner):
    """TorchRL's stock DQN (``QValueActor`` + ``EGreedyModule`` + ``ReplayBuffer`` + ``DQNLoss`` +
    ``SoftUpdate``) on the raw sonar, under the protocol of the tabular learners (see the module
    docstring)."""

    name = "dqn"
    LEARNED = (("extra", "loss_module"), ("extra", "eps"), ("extra", "explore_steps"))  # the networks, ε where it stood

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)  # seeds Python, NumPy and torch from cfg.seed
        d = cfg.dqn
        base = self.env.base_env
        self.n_sonars = int(base.observation_spec["sonar"].shape[-1])
        self.clip = (float(self.som.clip[0]), float(self.som.clip[1]))  # the SOM's pre-processing (protocol §2)
        self.action_spec = self.env.action_spec
        self.net = SonarQNet(self.n_sonars, self.n_actions, d.hidden, self.clip)
        self.actor = QValueActor(self.net, in_keys=["sonar"], spec=self.action_spec)
        self.egreedy = EGreedyModule(self.action_spec, eps_init=d.eps_start, eps_end=d.eps_end,
                                     annealing_num_steps=d.eps_steps)
        self.explore = TensorDictSequential(self.actor, self.egreedy)
        self.dqn_loss = DQNLoss(self.actor, loss_function="l2", delay_value=True, double_dqn=False)
        self.dqn_loss.make_value_estimator(gamma=d.gamma)
        self.target_updater = SoftUpdate(self.dqn_loss, tau=d.target_update)
        self.optim = torch.optim.Adam(self.dqn_loss.parameters(), lr=d.lr, fused=True)  # fused: ~3x faster step on CPU
        self.rb = ReplayBuffer(storage=LazyTensorStorage(d.buffer_size), batch_size=d.batch_size)
        self.collector: Collector | None = None  # made at the first step (:meth:`_start_collector`)
        self._frames = None
        self.in_trial = False
        self.trial_steps = 0
        self.explore_steps = 0  # steps with ε-greedy actions (the position of the ε schedule)
        self._loss_sum = 0.0  # since the last periodic log
        self._n_loss = 0
        self._last_batch_sonar: torch.Tensor | None = None
        self.last_loss = float("nan")
        self.events.update(failures=0, greedy_trials=0, best_trial=0, updates=0)

    # ------------------------------------------------------------------ stepping

    @property
    def epsilon(self) -> float:
        return float(self.egreedy.eps)

    @property
    def in_warmup(self) -> bool:
        """Whether the next step is a warm-up step (a random action, no gradient step): the first
        ``dqn.warmup`` steps of a run, none in a run started from another (``train --from``: ε where it
        stood)."""
        return self.steps < self.cfg.dqn.warmup and self.explore_steps == 0

    def _start_collector(self) -> None:
        """The collector over the learner's env, made at the first step, once a resume or ``train --from``
        has loaded its state: its random frames are what is left of the warm-up, and it starts where the
        robot stands. What its construction draws (a reset, a probe of the policy) is put back, so that
        the run's random streams are the learner's alone and a resumed run goes on exactly."""
        base = self.env.base_env
        snapshot, env_rng, torch_rng = base.snapshot(), base.rng_state(), torch.get_rng_state()
        warmup = self.cfg.dqn.warmup - self.steps if self.in_warmup else 0
        self.collector = Collector(self.env, self.explore, frames_per_batch=1, total_frames=-1,
                                   init_random_frames=warmup, exploration_type=ExplorationType.RANDOM,
                                   track_traj_ids=False, return_same_td=True,  # the frame is copied into the buffer at once
                                   auto_register_policy_transforms=False)
        base.set_rng_state(env_rng)
        torch.set_rng_state(torch_rng)
        self.collector.reset(snapshot=snapshot)
        self._frames = iter(self.collector)

    def step(self) -> None:
        """One step of learning (see :meth:`~torch_garl.learners.base.Learner.step`): one frame of the
        collector, random in the warm-up, epsilon-greedy after it, greedy in a trial; the frame goes to
        the replay buffer, and every ``dqn.train_every``-th step after the warm-up is a gradient step."""
        if self.collector is None:
            self._start_collector()
        warmup, trial = self.in_warmup, self.in_trial
        self.collector.exploration_type = ExplorationType.DETERMINISTIC if trial else ExplorationType.RANDOM
        frames = next(self._frames)  # [1]
        self.steps += frames.numel()
        self.reward_sum += float(frames.get(("next", "reward")).sum())
        self.rb.extend(frames.select(*REPLAY_KEYS))
        if self.train_due(warmup):
            self.train_step()
        self.count_step(warmup, trial, bool(frames.get(("next", "terminated")).any()))

    def count_step(self, warmup: bool, trial: bool, failed: bool) -> None:
        """After a step taken in the warm-up (``warmup``), in a greedy trial (``trial``) or exploring:
        count its failure (``failed``: the env has restarted the robot), the trial's step, or ε's."""
        if trial:
            self.trial_step(failed, "dqn")
        elif warmup:
            self.events["failures"] += int(failed)
        else:
            self.egreedy.step()
            self.explore_steps += 1
            self.explored(failed, self.cfg.dqn.test_every)

    def train_due(self, warmup: bool) -> bool:
        """Whether the step just taken (``warmup``: in the warm-up) is followed by a gradient step."""
        d = self.cfg.dqn
        return not warmup and len(self.rb) >= d.batch_size and self.steps % d.train_every == 0

    def train_step(self) -> float:
        """One gradient step of DQNLoss on a batch from the replay buffer, then the soft target update."""
        batch = self.rb.sample()
        out = self.dqn_loss(batch)
        loss = out.get("loss")
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        self.target_updater.step()
        return self.count_update(float(loss.detach()), batch)

    def count_update(self, loss: float, batch: TensorDictBase) -> float:
        """Count a gradient step of loss ``loss`` on replay batch ``batch`` (the periodic figures); returns ``loss``."""
        self.events["updates"] += 1
        self.last_loss = loss
        self._loss_sum += loss
        self._n_loss += 1
        self._last_batch_sonar = batch.get("sonar")
        return loss

    # ------------------------------------------------------------------ figures

    def _periodic_figures(self) -> dict:
        out = {"train/failures": self.events["failures"], "dqn/epsilon": self.epsilon,
               "dqn/updates": self.events["updates"], "dqn/buffer": len(self.rb),
               "dqn/best_trial": self.events["best_trial"]}
        if self._n_loss:
            out["dqn/loss"] = self._loss_sum / self._n_loss
        if self._last_batch_sonar is not None:  # mean max_a Q over the last training batch
            with torch.no_grad():
                out["dqn/mean_max_q"] = float(self.net(self._last_batch_sonar).max(-1).values.mean())
        self._loss_sum, self._n_loss = 0.0, 0
        return out

    def _progress_figures(self) -> dict:
        return {"min": f"{self.minutes:.1f}", "fail": self.events["failures"], "eps": f"{self.epsilon:.3f}",
                "loss": f"{self.last_loss:.4f}",
                "trial": self.trial_steps if self.in_trial else self.events["best_trial"]}

    # ------------------------------------------------------------------ checkpoints

    def _extra_state(self) -> dict:
        return {
            "loss_module": {k: v.detach().clone() for k, v in self.dqn_loss.state_dict().items()},
            "optim": self.optim.state_dict(),
            "eps": self.egreedy.eps.detach().clone(),
            "explore_steps": self.explore_steps,
            "replay_buffer": self.rb.state_dict(),
            "in_trial": self.in_trial,
            "trial_steps": self.trial_steps,
            "log_sums": [self._loss_sum, self._n_loss, self.last_loss],
            "last_batch_sonar": self._last_batch_sonar if self._last_batch_sonar is not None else torch.empty(0),
        }

    def _load_extra_state(self, state: dict) -> None:
        try:
            self.dqn_loss.load_state_dict(state["loss_module"])
            self.optim.load_state_dict(state["optim"])
            self.egreedy.eps.copy_(state["eps"])
            self.explore_steps = int(state["explore_steps"])
            self.rb.load_state_dict(state["replay_buffer"])
            self.in_trial = bool(state["in_trial"])
            self.trial_steps = int(state["trial_steps"])
            ls, n, last = state["log_sums"]
            self._loss_sum, self._n_loss, self.last_loss = float(ls), int(n), float(last)
            sonar = state["last_batch_sonar"]
            self._last_batch_sonar = sonar.clone() if sonar.numel() else None
        except (KeyError, AttributeError) as exc:
            raise CheckpointError(f"checkpoint does not fit this DQN run: {type(exc).__name__}: {exc}") from None

    # ------------------------------------------------------------------ outputs

    def policy_tensors(self) -> dict[str, torch.Tensor]:
        tensors = {k: v.detach().clone().contiguous() for k, v in self.net.state_dict().items()}
        tensors["action_values"] = self.env.base_env.action_values.detach().clone().float()
        return tensors

    def policy_metadata(self) -> dict:
        d = self.cfg.dqn
        return {"format": DQN_POLICY_FORMAT, "version": DQN_POLICY_VERSION, "torch_garl": __version__,
                "learner": self.name, "input": "sonar", "n_sonars": self.n_sonars, "n_actions": self.n_actions,
                "n_base_actions": int(self.env.base_env.n_base_actions), "hidden": list(d.hidden),
                "activation": "relu", "clip": list(self.clip),
                "preprocessing": "x = (clamp(sonar, clip[0], clip[1]) - clip[0]) / (clip[1] - clip[0])",
                "output": "Q-values, one per action; the action is argmax",
                "steps": self.steps, "converged": self.converged,
                "source_run": str(self.run_dir.path) if self.run_dir is not None else None,
                "config": to_dict(self.cfg)}

    def save_policy(self, path: str | Path | None = None) -> Path:
        """Write the greedy Q-network (tensors + JSON metadata, no pickled objects) to ``path``
        (default: the run's ``policy.pt``)."""
        path = Path(path) if path is not None else self.run_dir.policy_file
        return atomic_torch_save({"format": DQN_POLICY_FORMAT, "version": DQN_POLICY_VERSION,
                                  "metadata": json.dumps(self.policy_metadata()),
                                  "tensors": self.policy_tensors()}, path)


def read_dqn_policy_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, metadata) of a DQN policy file, checked; faults are :class:`ExportError`."""
    tensors, meta = read_tensor_payload(path, DQN_POLICY_FORMAT, DQN_POLICY_VERSION, "DQN policy")
    if not isinstance(tensors, dict) or "clip" not in tensors:
        raise ExportError(f"{path}: no network tensors")
    return tensors, meta


def load_dqn_policy(path: str | Path) -> SonarQNet:
    """The Q-network in a DQN policy file (``net.act(sonar)`` gives greedy action indices)."""
    tensors, meta = read_dqn_policy_file(path)
    net = SonarQNet(int(meta["n_sonars"]), int(meta["n_actions"]), list(meta["hidden"]), tuple(meta["clip"]))
    try:
        net.load_state_dict({k: v for k, v in tensors.items() if k != "action_values"})
    except RuntimeError as exc:
        raise ExportError(f"{path}: network tensors do not match the metadata ({exc})") from None
    net.metadata = meta
    net.action_values = tensors.get("action_values")
    return net.eval()
