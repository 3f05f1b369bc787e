"""What every learner shares: the seeded env and SOM, the TTD loss (the Q-table), TorchRL loggers,
checkpoints that resume exactly, Ctrl-C / SIGTERM handling, the final policy and summary."""

from __future__ import annotations

import logging
import math
import random
import signal
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from ..config import RunConfig
from ..env import Nomad200Env
from ..errors import CheckpointError
from ..runs import RunDir, atomic_torch_save
from ..som import SonarToState, load_som
from ..ttd import TTDLoss

__all__ = ["Learner", "GreedyTrials", "seed_everything", "make_learner_env", "VISITS_FILE", "read_visits"]

log = logging.getLogger(__name__)

Progress = Callable[[int, dict], None]  # (steps so far, figures to show)

VISITS_FILE = "visits.pt"
"""Beside ``policy.pt`` in a run directory: {"visits": [S] int64, the learning steps taken in each SOM
state (the state the action was chosen in, greedy, exploring and chromosome steps alike),
"steps": the run's steps, "counted_from": the step counting began (0, or the step a checkpoint
without counts was resumed at)}. Written with the final policy; read by the test."""


def read_visits(run_path) -> dict | None:
    """The visit record of a run directory (see :data:`VISITS_FILE`), or None if it has none."""
    path = Path(run_path) / VISITS_FILE
    if not path.exists():
        return None
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
        visits = doc["visits"]
    except Exception as exc:  # a damaged or foreign file fails in many ways inside torch.load
        raise CheckpointError(f"{path}: not a readable visit record ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(visits, torch.Tensor) or visits.dim() != 1 or visits.dtype != torch.int64 \
            or bool((visits < 0).any()):
        raise CheckpointError(f"{path}: 'visits' must be a [S] int64 tensor of counts >= 0")
    return doc


def seed_everything(seed: int) -> None:
    """The one seeding block: Python, NumPy and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def make_advice_blocks(cfg: RunConfig) -> list:
    """The run's advice blocks, in A* order: alpha x theta_fuzzy for each of ``advice.alphas``, then
    the blocks named by import path in ``advice.blocks``."""
    from ..advice import load_advice_block, load_fuzzy_config, make_advice

    blocks = make_advice(tuple(cfg.advice.alphas), load_fuzzy_config(cfg.advice.fuzzy or None)) if cfg.advice.alphas else []
    return blocks + [load_advice_block(spec) for spec in cfg.advice.blocks]


def make_learner_env(cfg: RunConfig, som, advice: list, batch_size=(), seed_offset: int = 0,
                     world: str | None = None) -> TransformedEnv:
    """The run's env: ``Nomad200Env`` (+ advice actions) with the SOM transform adding ``state``."""
    env_cfg = cfg.env if world is None else type(cfg.env)(**{**cfg.env.__dict__, "world": world})
    env = Nomad200Env(env_cfg, batch_size=batch_size, seed=cfg.seed + seed_offset, advice=advice)
    return TransformedEnv(env, SonarToState(som))


def _show(x) -> str:
    """A short description of a checkpoint value for an error message."""
    if isinstance(x, torch.Tensor):
        layout = "" if x.layout == torch.strided else f" {str(x.layout).removeprefix('torch.')}"
        device = "" if x.device.type == "cpu" else f" {x.device.type}"
        return f"a {str(x.dtype).removeprefix('torch.')}{layout}{device} tensor of shape {list(x.shape)}"
    if isinstance(x, (dict, list, tuple)):
        return f"a {type(x).__name__} of {len(x)}"
    text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."


_MAX_INT = 2**53  # counters and step numbers beyond this are damage (and overflow float / int64 later)


def _is_real(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_finite(x) -> bool:
    """A number (not a bool) that is finite, and for an int, below ``_MAX_INT`` in size."""
    if type(x) is int:
        return abs(x) < _MAX_INT
    return isinstance(x, float) and math.isfinite(x)


def _is_count(x) -> bool:
    return type(x) is int and 0 <= x < _MAX_INT


def _check_like(key: str, value, ref, fail) -> None:
    """``value`` has the structure of ``ref`` (a fresh state of this run): the same keys (more are
    allowed), tensors of the same dtype and, unless ``ref`` is empty (a size that grows), shape;
    Python scalars of the same kind. A ``None`` in ``ref`` (not yet set) allows anything."""
    if ref is None:
        return
    if isinstance(ref, torch.Tensor):
        if not isinstance(value, torch.Tensor) or value.layout != torch.strided or value.dtype != ref.dtype \
                or value.device != ref.device:
            fail(key, f"must be a tensor of dtype {str(ref.dtype).removeprefix('torch.')}, found {_show(value)}")
        if ref.numel():
            if value.shape != ref.shape:
                fail(key, f"has shape {list(value.shape)}, this run needs {list(ref.shape)}")
        elif ref.dim() > 1 and (value.dim() != ref.dim() or value.shape[1:] != ref.shape[1:]):
            fail(key, f"has shape {list(value.shape)}, this run needs [N, {', '.join(map(str, ref.shape[1:]))}]")
        return
    if isinstance(ref, dict):
        if not isinstance(value, dict):
            fail(key, f"must be a mapping, found {_show(value)}")
        for k, r in ref.items():
            if k not in value:
                fail(f"{key}.{k}", "is missing")
            _check_like(f"{key}.{k}", value[k], r, fail)
        return
    if isinstance(ref, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            fail(key, f"must be a list, found {_show(value)}")
        if ref:
            if len(value) != len(ref):
                fail(key, f"holds {len(value)} entries, this run needs {len(ref)}")
            for i, (v, r) in enumerate(zip(value, ref)):
                _check_like(f"{key}[{i}]", v, r, fail)
        return
    if isinstance(ref, bool):
        if not isinstance(value, bool):
            fail(key, f"must be true or false, found {_show(value)}")
    elif isinstance(ref, int):
        if type(value) is not int or abs(value) >= _MAX_INT:
            fail(key, f"must be a whole number below 2**53 in size, found {_show(value)}")
    elif isinstance(ref, float):
        if not _is_real(value) or (type(value) is int and abs(value) >= _MAX_INT):
            fail(key, f"must be a number, found {_show(value)}")
    elif isinstance(ref, str) and not isinstance(value, str):
        fail(key, f"must be a string, found {_show(value)}")


def _check_finite(key: str, snapshot: dict, fail) -> None:
    """No NaN or infinity in the float tensors of an env snapshot (already checked by :func:`_check_like`)."""
    for k, v in snapshot.items():
        if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all()):
            fail(f"{key}.{k}", "holds NaN or infinite values")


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
                            q_low=t.q_low, q_high=t.q_high, end_value=t.end_value, generator=torch.Generator().manual_seed(cfg.seed))
        self.visits = torch.zeros(self.som.n_states, dtype=torch.long)  # [S] learning steps per state
        self.visits_from = 0  # the step visit counting began (a resumed checkpoint without counts: later)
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
        self.visits[int(td.get("state"))] += 1
        td, self.td = self.env.step_and_maybe_reset(td)
        self.loss.observe_td(td)
        self.steps += 1
        return bool(td.get(("next", "terminated")))

    def count_visits(self, states: torch.Tensor) -> None:
        """Count learning steps taken in ``states`` [N] (SOM states; e.g. the executed chromosome steps)."""
        self.visits += torch.bincount(states.reshape(-1).long(), minlength=len(self.visits))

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
            self._write_outputs()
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
            "visits": self.visits.clone(),
            "visits_from": self.visits_from,
        }

    def load_state_dict(self, state: dict, source=None) -> None:
        """Continue from ``state`` (a :meth:`state_dict`, e.g. read from a checkpoint file ``source``).

        Everything is checked against this run first -- the keys, each tensor's shape and dtype (the
        Q-table [S, |A*|], the temperatures, the env snapshot, the generators' states), the TTD window
        (s, a, r, u of one length, shorter than m, states and actions in range), the counters -- and
        only then loaded, so a checkpoint that does not fit is a :class:`CheckpointError` naming
        ``source`` and the key before anything of the learner changes."""
        where = "the checkpoint" if source is None else str(source)
        self._check_state(state, where)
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
            if "visits" in state:
                self.visits.copy_(state["visits"])
                self.visits_from = int(state["visits_from"])
            else:  # a checkpoint from before visits were counted: count from here on
                self.visits.zero_()
                self.visits_from = self.steps
        except CheckpointError as exc:
            msg = str(exc)
            raise CheckpointError(msg if where in msg else f"{where}: {msg}") from None
        except (KeyError, RuntimeError, ValueError, TypeError, AttributeError, IndexError, OverflowError) as exc:
            raise CheckpointError(f"{where}: checkpoint does not fit this run: {type(exc).__name__}: "
                                  f"{str(exc)[:200]}") from None
        self._last_ckpt = self.steps

    # ------------------------------------------------------------------ checkpoint checks

    def _check_state(self, state, where: str) -> None:
        """Raise :class:`CheckpointError` (naming ``where`` and the key) unless ``state`` fits this run:
        the structure of a fresh :meth:`state_dict` of this run, with the same tensor shapes and dtypes."""

        def fail(key: str, fault: str):
            raise CheckpointError(f"{where}: checkpoint key {key!r} {fault}")

        if not isinstance(state, dict):
            raise CheckpointError(f"{where}: the checkpoint is a {type(state).__name__}, not a mapping")
        learner = state.get("learner")
        if not isinstance(learner, str) or learner != self.name:
            raise CheckpointError(f"{where}: the checkpoint is of a {_show(learner)} run, not {self.name!r}")
        ref = self.state_dict()
        optional = {"visits", "visits_from"} if "visits" not in state else set()  # older checkpoints lack them
        for key in ref:
            if key not in state and key not in optional:
                fail(key, "is missing")
        if "visits" in state:
            _check_like("visits", state["visits"], ref["visits"], fail)
            if bool((state["visits"] < 0).any()):
                fail("visits", "holds negative counts")
            if not _is_count(state["visits_from"]) or (_is_count(state["steps"]) and state["visits_from"] > state["steps"]):
                fail("visits_from", f"must be a whole number in [0, steps], found {_show(state['visits_from'])}")
        S, A = self.loss.q.shape
        q = state["q"]
        _check_like("q", q, ref["q"], fail)
        if not bool(torch.isfinite(q).all()):
            fail("q", "holds NaN or infinite values")
        self._check_window(state["window"], S, A, fail)
        _check_like("env", state["env"], ref["env"], fail)
        _check_finite("env", state["env"], fail)
        for key in ("env_rng", "torch_rng"):
            _check_like(key, state[key], ref[key], fail)
        for key in ("steps", "last_log"):
            if not _is_count(state[key]):
                fail(key, f"must be a whole number in [0, 2**53), found {_show(state[key])}")
        if type(state["converged"]) is not bool:
            fail("converged", f"must be true or false, found {_show(state['converged'])}")
        wall = state["wall_s"]
        if not _is_finite(wall) or wall < 0:
            fail("wall_s", f"must be a number of seconds >= 0, found {_show(wall)}")
        events = state["events"]
        if not isinstance(events, dict):
            fail("events", f"must be a mapping, found {_show(events)}")
        for k in ref["events"]:
            if k not in events:
                fail(f"events.{k}", "is missing")
        for k, v in events.items():
            if not isinstance(k, str) or not _is_finite(v):
                fail(f"events.{k}", f"must be a finite number, found {_show(v)}")
        _check_like("extra", state["extra"], ref["extra"], fail)
        self._check_extra_state(state["extra"], ref, fail)

    def _check_window(self, w, S: int, A: int, fail) -> None:
        """The online TTD window: lists s, a, r, u of one length below m; s in [0, S), a in [0, A)."""
        if not isinstance(w, dict):
            fail("window", f"must be a mapping of lists s, a, r, u, found {_show(w)}")
        for k in ("s", "a", "r", "u"):
            if k not in w:
                fail(f"window.{k}", "is missing")
            if not isinstance(w[k], (list, tuple)):
                fail(f"window.{k}", f"must be a list, found {_show(w[k])}")
        lengths = {k: len(w[k]) for k in ("s", "a", "r", "u")}
        if len(set(lengths.values())) != 1:
            fail("window", f"lists differ in length ({', '.join(f'{k}: {n}' for k, n in lengths.items())}); "
                           f"they hold one entry per step")
        if lengths["s"] >= self.loss.m:
            fail("window", f"holds {lengths['s']} steps; a TTD window of this run (m = {self.loss.m}) holds at most "
                           f"{self.loss.m - 1}")
        for k, n in (("s", S), ("a", A)):
            for i, x in enumerate(w[k]):
                if type(x) is not int or not 0 <= x < n:
                    fail(f"window.{k}[{i}]", f"must be a whole number in [0, {n}), found {_show(x)}")
        for k in ("r", "u"):
            for i, x in enumerate(w[k]):
                if not _is_finite(x):
                    fail(f"window.{k}[{i}]", f"must be a finite number, found {_show(x)}")

    def _check_extra_state(self, extra: dict, ref: dict, fail) -> None:
        """Checks of the learner's own part (``extra``) beyond its structure; subclasses add theirs."""

    def _extra_state(self) -> dict:
        return {}

    def _write_outputs(self) -> None:
        """Files of the learner's own in the run directory, written when the run ends."""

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
        learner.load_state_dict(run_dir.load_checkpoint(), source=run_dir.checkpoint_file)
        run_dir.truncate_metrics(learner.steps)
        return learner

    # ------------------------------------------------------------------ outputs

    def save_policy(self) -> None:
        from ..export import save_policy

        save_policy(self.run_dir.policy_file, som=self.som, q=self.loss.q.detach(),
                    action_values=self.env.base_env.action_values, advice=self.advice, config=self.cfg,
                    source=str(self.run_dir.path))
        atomic_torch_save({"visits": self.visits.clone(), "steps": self.steps, "counted_from": self.visits_from},
                          self.run_dir.path / VISITS_FILE)


class GreedyTrials:
    """The convergence test of the TTD and DQN learners (protocol §5, §7): after every ``test_every``-th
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
