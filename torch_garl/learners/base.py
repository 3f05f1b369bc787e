"""What every learner shares: the seeded env and SOM, TorchRL loggers, checkpoints that resume
exactly, Ctrl-C / SIGTERM handling, the summary; the greedy trials of the TTD and DQN learners."""

from __future__ import annotations

import logging
import random
import signal
import threading
import time
from contextlib import contextmanager
from typing import Callable

import numpy as np
import torch

from ..config import RunConfig
from ..errors import CheckpointError, ConfigError
from ..files.checkpoint import check_finite, check_like, is_count, is_finite, show
from ..files.runs import RunDir
from ..perception.build import make_advice_blocks, make_learner_env
from ..perception.som import load_som
from ..sim.nomad import steps_to_minutes

__all__ = ["Learner", "GreedyTrials", "seed_everything"]

log = logging.getLogger(__name__)

Progress = Callable[[int, dict], None]  # (steps so far, figures to show)


def seed_everything(seed: int) -> None:
    """The one seeding block: Python, NumPy and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)



LATER_EVENTS = frozenset({"ga_failures", "backed_off"})
"""Event counters added after checkpoints were first written: one missing from a checkpoint counts from 0."""



@contextmanager
def stop_signals(handler):
    """Ctrl-C and SIGTERM call ``handler`` (a learner's or a batch's ``_on_signal``) while the block
    runs, in the main thread (elsewhere signals cannot be caught); the old handlers come back after.
    A run's loop and its ending (the checkpoint, the summary) both lie inside: a signal may come more
    than once (a second Ctrl-C; a pool worker whose parent process dies gets SIGTERM once for each of
    the parent's threads that exits after its parent thread, Linux's ``PR_SET_PDEATHSIG``), and one that
    came while the run saves would otherwise end the process half-way, the summary unwritten."""
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)

class Learner:
    """Base of every learner: the run loop, logging, Ctrl-C / SIGTERM, the summary and the checkpoint's
    common part (env snapshot, generators, counters). Subclasses implement :meth:`step` (one step
    or one generation), :meth:`save_policy`, :meth:`_extra_state` / :meth:`_load_extra_state` and
    their part of the summary; :class:`~torch_garl.learners.tabular.TabularLearner` adds the Q-table.

    :meth:`run` learns to the end; :meth:`step` takes one step of it by hand (a test, a notebook), and
    :meth:`stop` asks a running :meth:`run` to stop at the next step, as Ctrl-C does.

    :attr:`reward_sum` is the reward of every learning step so far (robot time: the learner's env's
    reward, shaped where ``env.reward_shaping`` is on), logged as ``train/reward_sum`` with the periodic
    figures; subclasses add each step's reward to it."""

    name = "learner"
    LEARNED: tuple[tuple[str, ...], ...] = ()
    """Where what the learner learns lies in :meth:`state_dict` (key paths): what ``train --from``
    copies into a new run, and nothing else (subclasses name theirs)."""

    def __init__(self, cfg: RunConfig, run_dir: RunDir | None = None, progress: Progress | None = None):
        self.cfg = cfg
        self.run_dir = run_dir
        self.progress = progress
        seed_everything(cfg.seed)
        self.som = load_som(cfg.som)
        self.advice = make_advice_blocks(cfg)
        self.env = make_learner_env(cfg, self.som, self.advice)
        self.n_actions = self.env.base_env.n_actions
        self.rooms = self.env.base_env.world.n_parts  # W: 1, or the rooms of a world set
        self.clean_room_steps = np.zeros(self.rooms, dtype=np.int64)  # the clean greedy run's steps per room
        self.reward_sum = 0.0  # the reward summed over every learning step (robot time)
        if cfg.convergence.every_world and self.rooms > 1 and not (cfg.env.room_steps or cfg.env.max_episode_steps):
            raise ConfigError("convergence.every_world needs env.room_steps (or env.max_episode_steps) > 0 with a "
                              "world set: a robot changes rooms only when its episode ends (a failure restarts it in "
                              "the same room)")
        self._init_model()
        self.steps = 0
        self.converged = False
        self.wall_s = 0.0
        self.events: dict[str, int] = {}
        self.origin: dict | None = None  # the run this one started from (``train --from``), for the summary
        self.td = self.env.reset()
        self._stop = False
        self._loggers = run_dir.loggers(cfg.logging.logger) if run_dir is not None else []
        self._last_log = 0
        self._last_ckpt = 0

    def _init_model(self) -> None:
        """Build what the learner learns (a tabular learner's Q-table), after the env and before its
        first reset."""

    # ------------------------------------------------------------------ shared steps

    @property
    def minutes(self) -> float:
        return steps_to_minutes(self.steps, self.cfg.env.control_period)

    @property
    def done(self) -> bool:
        return self.converged or self.steps >= self.cfg.convergence.max_steps

    def log(self, values: dict, step: int | None = None) -> None:
        step = self.steps if step is None else step
        for logger in self._loggers:
            for k, v in values.items():
                logger.log_scalar(k, float(v), step=step)

    def periodic(self, t0: float) -> None:
        """After each step of :meth:`run` (begun at ``time.perf_counter()`` ``t0``): the periodic figures,
        checkpoint and progress, each when it is due."""
        cfg = self.cfg.logging
        if self.steps - self._last_log >= cfg.log_every:
            self._last_log = self.steps
            wall = self.wall_s + time.perf_counter() - t0
            self.log({"train/steps": self.steps, "train/minutes": self.minutes, "train/reward_sum": self.reward_sum,
                      "time/wall_s": wall, "time/steps_per_s": self.steps / max(wall, 1e-9),
                      **self._periodic_figures()})
        if self.run_dir is not None and self.steps - self._last_ckpt >= cfg.checkpoint_every:
            self.checkpoint(t0)
        if self.progress is not None:
            self.progress(self.steps, self._progress_figures())

    def _periodic_figures(self) -> dict:
        return {}

    def _progress_figures(self) -> dict:
        return {"min": f"{self.minutes:.1f}"}

    def clean_step(self) -> None:
        """Count a step of the greedy run without a failure in the room it was taken in (world sets
        with ``convergence.every_world`` only)."""
        if self.cfg.convergence.every_world:
            self.clean_room_steps[self.env.base_env.step_room[0]] += 1

    def clean_everywhere(self) -> bool:
        """Whether the greedy run has spent ``convergence.every_world`` clean steps in every room (always
        true when that is 0)."""
        return bool((self.clean_room_steps >= self.cfg.convergence.every_world).all())

    def clean_run_ended(self) -> None:
        """The greedy run ended (a failure, or a trial's end): its room counts start again."""
        self.clean_room_steps[:] = 0

    # ------------------------------------------------------------------ run

    def step(self) -> None:  # pragma: no cover - abstract
        """One step of learning: one env step (TTD, DQN, GA + RL's greedy phase) or, in GA + RL's GA
        phase, one whole generation (its robot time and TTD updates counted). :meth:`run` calls it until
        the run is done; called by hand it takes no notice of :attr:`done` or :meth:`stop`."""
        raise NotImplementedError

    def stop(self) -> None:
        """Ask :meth:`run` to stop after the step it is taking (as Ctrl-C and SIGTERM do): it then saves
        a checkpoint and returns a summary with ``stopped`` (the run resumes from there). Safe to call
        from a progress callback or a signal handler."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        """Whether :meth:`stop` has been asked for (by a call, Ctrl-C or SIGTERM)."""
        return self._stop

    def _on_signal(self, signum, frame) -> None:
        log.warning("signal %s: stopping at the next step and saving a checkpoint", signum)
        self.stop()

    def run(self) -> dict:
        """Learn until converged, out of budget, or stopped by Ctrl-C / SIGTERM (then a checkpoint
        is saved and the summary says ``stopped``). Returns the summary."""
        t0 = time.perf_counter()
        with stop_signals(self._on_signal):  # (the ending too: a signal then must not cut its checkpoint and summary short)
            while not self.done and not self._stop:
                self.step()
                self.periodic(t0)
            self.wall_s += time.perf_counter() - t0
            return self.finish()

    def finish(self) -> dict:
        """End the run where it stands (:meth:`run` does when it is done or stopped; :attr:`wall_s`
        already counts its time): the last checkpoint and, unless stopped, the final figures and the
        policy; then the outputs and the summary, which it returns."""
        stopped = self._stop and not self.done
        summary = self.summary(stopped=stopped)
        if self.run_dir is not None:
            self.checkpoint(None)
            if not stopped:
                self.log({"train/steps": self.steps, "train/minutes": self.minutes, "train/reward_sum": self.reward_sum,
                          "time/wall_s": self.wall_s, "time/steps_per_s": self.steps / max(self.wall_s, 1e-9)})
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
            **({"from": self.origin} if self.origin is not None else {}),
        }

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        base = self.env.base_env
        snap = {k: torch.as_tensor(v) for k, v in base.snapshot().items()}
        return {
            "learner": self.name,
            "env": snap,
            "env_rng": base.rng_state(),
            "steps": self.steps,
            "converged": self.converged,
            "wall_s": self.wall_s,
            "events": dict(self.events),
            "last_log": self._last_log,
            "torch_rng": torch.get_rng_state(),
            "clean_room_steps": torch.from_numpy(self.clean_room_steps.copy()),
            "reward_sum": self.reward_sum,
            "extra": self._extra_state(),
        }

    def load_state_dict(self, state: dict, source=None) -> None:
        """Continue from ``state`` (a :meth:`state_dict`, e.g. read from a checkpoint file ``source``).

        Everything is checked against this run first -- the keys, each tensor's shape and dtype (the
        env snapshot, the generators' states, the learner's own part: e.g. the Q-table [S, |A*|] and
        the TTD window of a tabular learner, the temperatures), the counters -- and
        only then loaded, so a checkpoint that does not fit is a :class:`CheckpointError` naming
        ``source`` and the key before anything of the learner changes."""
        where = "the checkpoint" if source is None else str(source)
        self._check_state(state, where)
        try:
            self._load_state(state)
        except CheckpointError as exc:
            msg = str(exc)
            raise CheckpointError(msg if where in msg else f"{where}: {msg}") from None
        except (KeyError, RuntimeError, ValueError, TypeError, AttributeError, IndexError, OverflowError) as exc:
            raise CheckpointError(f"{where}: checkpoint does not fit this run: {type(exc).__name__}: "
                                  f"{str(exc)[:200]}") from None
        self._last_ckpt = self.steps

    def _load_state(self, state: dict) -> None:
        """Load a checked :meth:`state_dict` (the common part, then :meth:`_load_extra_state`)."""
        base = self.env.base_env
        base.set_rng_state(state["env_rng"])
        self.td = self.env.reset(snapshot={k: v.numpy() for k, v in state["env"].items()})
        self.steps = int(state["steps"])
        self.converged = bool(state["converged"])
        self.wall_s = float(state["wall_s"])
        loaded = {k: int(v) if float(v).is_integer() else float(v) for k, v in state["events"].items()}
        self.events = {**{k: 0 for k in self.events if k in LATER_EVENTS}, **loaded}  # older checkpoints: counted from 0
        self._last_log = int(state["last_log"])
        torch.set_rng_state(state["torch_rng"])
        if "clean_room_steps" in state:
            self.clean_room_steps[:] = state["clean_room_steps"].numpy()
        else:  # older checkpoints (one world) lack it
            self.clean_room_steps[:] = 0
        self.reward_sum = float(state.get("reward_sum", 0.0))  # older checkpoints: summed from here on
        self._load_extra_state(state["extra"])

    # ------------------------------------------------------------------ learning on from another run

    @classmethod
    def learned_of(cls, state: dict, where: str = "the checkpoint") -> dict:
        """What a run has learned, from its :meth:`state_dict` (e.g. its final checkpoint): the entries
        of :data:`LEARNED`, keyed ``"a.b"``; a :class:`CheckpointError` naming ``where`` if one is missing."""
        out = {}
        for path in cls.LEARNED:
            value = state
            for k in path:
                if not isinstance(value, dict) or k not in value:
                    raise CheckpointError(f"{where}: checkpoint key {'.'.join(path)!r} is missing")
                value = value[k]
            out[".".join(path)] = value
        return out

    def learned_state(self) -> dict:
        """What this run has learned so far (:meth:`learned_of` of its :meth:`state_dict`)."""
        return self.learned_of(self.state_dict())

    def adopt(self, learned: dict, where: str = "the source run") -> None:
        """Start from another run's learned state (:meth:`learned_of`): it replaces this run's in its
        own :meth:`state_dict`, which is then checked as a checkpoint is and loaded. Everything else
        (counters, generators, the env and the robot, logs) stays this run's. A part that does not fit
        (another state count or action set) is a :class:`CheckpointError` naming ``where`` and the key,
        before anything of the learner changes."""
        state = self.state_dict()
        for path in self.LEARNED:
            key = ".".join(path)
            if key not in learned:
                raise CheckpointError(f"{where}: checkpoint key {key!r} is missing")
            node = state
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = learned[key]
        self.load_state_dict(state, source=where)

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
            raise CheckpointError(f"{where}: the checkpoint is of a {show(learner)} run, not {self.name!r}")
        ref = self.state_dict()
        optional = self._optional_keys(state)
        for key in ref:
            if key not in state and key not in optional:
                fail(key, "is missing")
        self._check_model_state(state, ref, fail)
        check_like("env", state["env"], ref["env"], fail)
        check_finite("env", state["env"], fail)
        for key in ("env_rng", "torch_rng"):
            check_like(key, state[key], ref[key], fail)
        if "clean_room_steps" in state:
            rooms = state["clean_room_steps"]
            check_like("clean_room_steps", rooms, ref["clean_room_steps"], fail)
            if bool((rooms < 0).any()):
                fail("clean_room_steps", "holds negative counts")
        if "reward_sum" in state and not is_finite(state["reward_sum"]):
            fail("reward_sum", f"must be a finite number, found {show(state['reward_sum'])}")
        for key in ("steps", "last_log"):
            if not is_count(state[key]):
                fail(key, f"must be a whole number in [0, 2**53), found {show(state[key])}")
        if type(state["converged"]) is not bool:
            fail("converged", f"must be true or false, found {show(state['converged'])}")
        wall = state["wall_s"]
        if not is_finite(wall) or wall < 0:
            fail("wall_s", f"must be a number of seconds >= 0, found {show(wall)}")
        events = state["events"]
        if not isinstance(events, dict):
            fail("events", f"must be a mapping, found {show(events)}")
        for k in ref["events"]:
            if k not in events and k not in LATER_EVENTS:
                fail(f"events.{k}", "is missing")
        for k, v in events.items():
            if not isinstance(k, str) or not is_finite(v):
                fail(f"events.{k}", f"must be a finite number, found {show(v)}")
        check_like("extra", state["extra"], ref["extra"], fail)
        self._check_extra_state(state["extra"], ref, fail)

    def _optional_keys(self, state: dict) -> set:
        """Keys of :meth:`state_dict` that a checkpoint may lack (older ones, from before they were kept)."""
        return {"clean_room_steps", "reward_sum"}

    def _check_model_state(self, state: dict, ref: dict, fail) -> None:
        """Checks of what the learner learns (a tabular learner's Q-table and TTD window), run before the
        env's; ``ref`` is a fresh :meth:`state_dict` of this run."""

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

    def save_policy(self) -> None:  # pragma: no cover - abstract
        """Write the final policy to the run's ``policy.pt``."""
        raise NotImplementedError


class GreedyTrials:
    """The convergence test of the TTD and DQN learners (protocol §5, §7): after every ``test_every``-th
    exploration failure a greedy trial runs; it converges the run when it lasts
    ``convergence.window`` steps without a failure (and, with ``convergence.every_world``,
    that many clean steps in every room of a world set). Mixed into a :class:`Learner`."""

    in_trial: bool = False
    trial_steps: int = 0

    def explored(self, failed: bool, test_every: int) -> None:
        """Count an exploration step's failure; every ``test_every``-th starts a greedy trial."""
        if failed:
            self.events["failures"] += 1
            if self.events["failures"] % test_every == 0:
                self.in_trial = True

    def trial_step(self, failed: bool, namespace: str) -> None:
        """Account one step of the running greedy trial (``failed``: the step failed). With a world set
        and ``convergence.every_world``, a trial that has run the window clean goes on until it has
        also run that many clean steps in every room."""
        self.trial_steps += 1
        if not failed:
            self.clean_step()
        if failed or (self.trial_steps >= self.cfg.convergence.window and self.clean_everywhere()):
            self.events["greedy_trials"] += 1
            self.events["best_trial"] = max(self.events["best_trial"], self.trial_steps)
            self.log({f"{namespace}/greedy_trial_steps": self.trial_steps, "train/greedy_run": self.trial_steps,
                      "train/failures": self.events["failures"]})
            self.converged = not failed
            self.in_trial = False
            self.trial_steps = 0
            self.clean_run_ended()
