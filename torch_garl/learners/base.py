"""What every learner shares: the seeded env and SOM, the TTD loss (the Q-table), TorchRL loggers,
checkpoints that resume exactly, Ctrl-C / SIGTERM handling, the final policy and summary."""

from __future__ import annotations

import logging
import random
import signal
import time
from typing import Callable

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from ..config import RunConfig
from ..env import Nomad200Env
from ..errors import CheckpointError
from ..runs import RunDir
from ..som import SonarToState, load_som
from ..ttd import TTDLoss

__all__ = ["Learner", "GreedyTrials", "seed_everything", "make_learner_env"]

log = logging.getLogger(__name__)

Progress = Callable[[int, dict], None]  # (steps so far, figures to show)


def seed_everything(seed: int) -> None:
    """The one seeding block: Python, NumPy and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def make_advice_blocks(cfg: RunConfig) -> list:
    if not cfg.advice.alphas:
        return []
    from ..advice import load_fuzzy_config, make_advice

    fuzzy = load_fuzzy_config(cfg.advice.fuzzy or None)
    return make_advice(tuple(cfg.advice.alphas), fuzzy)


def make_learner_env(cfg: RunConfig, som, advice: list, batch_size=(), seed_offset: int = 0,
                     world: str | None = None) -> TransformedEnv:
    """The run's env: ``Nomad200Env`` (+ advice actions) with the SOM transform adding ``state``."""
    env_cfg = cfg.env if world is None else type(cfg.env)(**{**cfg.env.__dict__, "world": world})
    env = Nomad200Env(env_cfg, batch_size=batch_size, seed=cfg.seed + seed_offset, advice=advice)
    return TransformedEnv(env, SonarToState(som))


class Learner:
    """Base of the TTD and GA + RL learners. Subclasses implement :meth:`_iterate` (one step or one
    generation), :meth:`_extra_state` / :meth:`_load_extra_state` and their part of the summary."""

    name = "learner"

    def __init__(self, cfg: RunConfig, run_dir: RunDir | None = None, progress: Progress | None = None):
        self.cfg = cfg
        self.run_dir = run_dir
        self.progress = progress
        seed_everything(cfg.seed)
        self.som = load_som(cfg.som)
        self.advice = make_advice_blocks(cfg)
        self.env = make_learner_env(cfg, self.som, self.advice)
        self.n_actions = self.env.base_env.n_actions
        t = cfg.ttd
        self.loss = TTDLoss(self.som.n_states, self.n_actions, beta=t.beta, lmbda=t.lmbda, gamma=t.gamma, m=t.m,
                            q_low=t.q_low, q_high=t.q_high, generator=torch.Generator().manual_seed(cfg.seed))
        self.steps = 0
        self.converged = False
        self.wall_s = 0.0
        self.events: dict[str, int] = {}
        self.td = self.env.reset()
        self._stop = False
        self._loggers = run_dir.loggers(cfg.logging.logger) if run_dir is not None else []
        self._last_log = 0
        self._last_ckpt = 0

    # ------------------------------------------------------------------ shared steps

    @property
    def minutes(self) -> float:
        return self.steps * self.cfg.env.control_period / 60.0

    @property
    def done(self) -> bool:
        return self.converged or self.steps >= self.cfg.convergence.max_steps

    def step_online(self, policy) -> bool:
        """One step of ``policy`` in the single-robot env, with the online TTD update. Returns whether
        the step failed (the env has then restarted the robot)."""
        td = policy(self.td)
        td, self.td = self.env.step_and_maybe_reset(td)
        self.loss.observe_td(td)
        self.steps += 1
        return bool(td.get(("next", "terminated")))

    def log(self, values: dict, step: int | None = None) -> None:
        step = self.steps if step is None else step
        for logger in self._loggers:
            for k, v in values.items():
                logger.log_scalar(k, float(v), step=step)

    def _periodic(self, t0: float) -> None:
        cfg = self.cfg.logging
        if self.steps - self._last_log >= cfg.log_every:
            self._last_log = self.steps
            wall = self.wall_s + time.perf_counter() - t0
            self.log({"train/steps": self.steps, "train/minutes": self.minutes, "time/wall_s": wall,
                      "time/steps_per_s": self.steps / max(wall, 1e-9), **self._periodic_figures()})
        if self.run_dir is not None and self.steps - self._last_ckpt >= cfg.checkpoint_every:
            self.checkpoint(t0)
        if self.progress is not None:
            self.progress(self.steps, self._progress_figures())

    def _periodic_figures(self) -> dict:
        return {}

    def _progress_figures(self) -> dict:
        return {"min": f"{self.minutes:.1f}"}

    # ------------------------------------------------------------------ run

    def _iterate(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _on_signal(self, signum, frame) -> None:
        log.warning("signal %s: stopping at the next step and saving a checkpoint", signum)
        self._stop = True

    def run(self) -> dict:
        """Learn until converged, out of budget, or stopped by Ctrl-C / SIGTERM (then a checkpoint
        is saved and the summary says ``stopped``). Returns the summary."""
        handlers = {}
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self._on_signal)
        t0 = time.perf_counter()
        try:
            while not self.done and not self._stop:
                self._iterate()
                self._periodic(t0)
        finally:
            for sig, h in handlers.items():
                signal.signal(sig, h)
        self.wall_s += time.perf_counter() - t0
        stopped = self._stop and not self.done
        summary = self.summary(stopped=stopped)
        if self.run_dir is not None:
            self.checkpoint(None)
            if not stopped:
                self.log({"train/steps": self.steps, "train/minutes": self.minutes, "time/wall_s": self.wall_s,
                          "time/steps_per_s": self.steps / max(self.wall_s, 1e-9)})
                self.save_policy()
            self.run_dir.write_summary(summary)
        return summary

    def summary(self, stopped: bool = False) -> dict:
        return {
            "learner": self.name,
            "seed": self.cfg.seed,
            "converged": self.converged,
            "stopped": stopped,
            "learning_time_min": self.minutes if self.converged else None,
            "minutes": self.minutes,
            "steps": self.steps,
            "wall_s": round(self.wall_s, 3),
            "steps_per_s": round(self.steps / max(self.wall_s, 1e-9), 1),
            **{k: v for k, v in self.events.items()},
        }

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        base = self.env.base_env
        snap = {k: torch.as_tensor(v) for k, v in base.snapshot().items()}
        return {
            "learner": self.name,
            "q": self.loss.q.detach().clone(),
            "window": {"s": list(self.loss._s), "a": list(self.loss._a), "r": list(self.loss._r),
                       "u": list(self.loss._u)},
            "env": snap,
            "env_rng": base.rng_state(),
            "steps": self.steps,
            "converged": self.converged,
            "wall_s": self.wall_s,
            "events": dict(self.events),
            "last_log": self._last_log,
            "torch_rng": torch.get_rng_state(),
            "extra": self._extra_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("learner") != self.name:
            raise CheckpointError(f"the checkpoint is of a {state.get('learner')!r} run, not {self.name!r}")
        try:
            self.loss.q.data.copy_(state["q"])
            w = state["window"]
            self.loss._s, self.loss._a = [int(x) for x in w["s"]], [int(x) for x in w["a"]]
            self.loss._r, self.loss._u = [float(x) for x in w["r"]], [float(x) for x in w["u"]]
            base = self.env.base_env
            base.set_rng_state(state["env_rng"])
            self.td = self.env.reset(snapshot={k: v.numpy() for k, v in state["env"].items()})
            self.steps = int(state["steps"])
            self.converged = bool(state["converged"])
            self.wall_s = float(state["wall_s"])
            self.events = {k: int(v) if float(v).is_integer() else float(v) for k, v in state["events"].items()}
            self._last_log = int(state["last_log"])
            torch.set_rng_state(state["torch_rng"])
            self._load_extra_state(state["extra"])
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise CheckpointError(f"checkpoint does not fit this run: {type(exc).__name__}: {exc}") from None
        self._last_ckpt = self.steps

    def _extra_state(self) -> dict:
        return {}

    def _load_extra_state(self, state: dict) -> None:
        pass

    def checkpoint(self, t0: float | None) -> None:
        if self.run_dir is None:
            return
        wall = self.wall_s
        if t0 is not None:  # mid-run: count the time so far without disturbing the running clock
            self.wall_s = wall + time.perf_counter() - t0
        self.run_dir.save_checkpoint(self.state_dict())
        self.wall_s = wall
        self._last_ckpt = self.steps

    @classmethod
    def resume(cls, cfg: RunConfig, run_dir: RunDir, progress: Progress | None = None) -> "Learner":
        learner = cls(cfg, run_dir, progress)
        learner.load_state_dict(run_dir.load_checkpoint())
        run_dir.truncate_metrics(learner.steps)
        return learner

    # ------------------------------------------------------------------ outputs

    def save_policy(self) -> None:
        from ..export import save_policy

        save_policy(self.run_dir.policy_file, som=self.som, q=self.loss.q.detach(),
                    action_values=self.env.base_env.action_values, advice=self.advice, config=self.cfg,
                    source=str(self.run_dir.path))


class GreedyTrials:
    """The convergence test of the TTD and DQN learners (SPEC §5, §7): after every ``test_every``-th
    exploration failure a greedy trial runs; it converges the run when it lasts
    ``convergence.window`` steps without a failure. Mixed into a :class:`Learner`."""

    in_trial: bool = False
    trial_steps: int = 0

    def explored(self, failed: bool, test_every: int) -> None:
        """Count an exploration step's failure; every ``test_every``-th starts a greedy trial."""
        if failed:
            self.events["failures"] += 1
            if self.events["failures"] % test_every == 0:
                self.in_trial = True

    def trial_step(self, failed: bool, namespace: str) -> None:
        """Account one step of the running greedy trial (``failed``: the step failed)."""
        self.trial_steps += 1
        if failed or self.trial_steps >= self.cfg.convergence.window:
            self.events["greedy_trials"] += 1
            self.events["best_trial"] = max(self.events["best_trial"], self.trial_steps)
            self.log({f"{namespace}/greedy_trial_steps": self.trial_steps, "train/greedy_run": self.trial_steps,
                      "train/failures": self.events["failures"]})
            self.converged = not failed
            self.in_trial = False
            self.trial_steps = 0
