"""The TTD(λ, m) baseline (paper §5.1, protocol §5): Boltzmann exploration with a temperature per
state, restarts after failures, and a greedy trial after every 10th failure to test convergence."""

from __future__ import annotations

import torch

from ..rules.policy import BoltzmannPolicy, GreedyPolicy
from .base import GreedyTrials
from .tabular import TabularLearner

__all__ = ["TTDLearner"]


class TTDLearner(GreedyTrials, TabularLearner):
    """One robot explores with Boltzmann actions; every step updates Q by TTD (online). After every
    ``convergence.test_every``-th failure a greedy trial runs (Q still updating); it converges when a
    trial controls the robot for ``convergence.window`` steps without a failure. Greedy-trial steps
    are learning steps."""

    name = "ttd"
    LEARNED = (("ttd", "q"), ("extra", "temperature"))  # Q and the per-state temperatures (paper §5.2's argument)

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)
        b = cfg.boltzmann
        self.explore = BoltzmannPolicy(self.loss.q, t0=b.t0, decay=b.decay, floor=b.floor, seed=cfg.seed)
        self.greedy = GreedyPolicy(self.loss.q)
        self.in_trial = False
        self.trial_steps = 0
        self.events.update(failures=0, greedy_trials=0, best_trial=0)
        self.recent: list[int] = []  # boltzmann.reheat: the states of the last reheat_steps steps
        if b.reheat > 0:
            self.events["reheated_states"] = 0

    def step(self) -> None:
        """One step of learning (see :meth:`~torch_garl.learners.base.Learner.step`): one env step, Boltzmann-explored
        or, in a greedy trial, greedy; TTD updates Q online. With ``boltzmann.reheat`` a failure heats the
        states of the failing stretch again (:meth:`reheat`)."""
        self.before_step(int(self.td.get("state")))
        self.after_step(self.step_online(self.greedy if self.in_trial else self.explore))

    def before_step(self, state: int) -> None:
        """Before a step taken in ``state``: with ``boltzmann.reheat``, remember the state."""
        b = self.cfg.boltzmann
        if b.reheat > 0:
            self.recent = (self.recent + [state])[-b.reheat_steps:]

    def after_step(self, failed: bool) -> None:
        """After a step (``failed``: it failed): the greedy trial's or the exploration's count, and a
        reheat after a failure."""
        if self.in_trial:
            self.trial_step(failed, "ttd")
        else:
            self.explored(failed, self.cfg.convergence.test_every)
        if failed and self.cfg.boltzmann.reheat > 0:
            self.reheat()

    def reheat(self) -> None:
        """Ours (``boltzmann.reheat``), what the paper's argument for GA + RL (§5.2) implies a fair TTD
        would do: once the temperatures are low, Boltzmann TTD acts almost greedily and cannot leave a
        policy that fails where the robot now is; so at a failure the temperatures of the states of
        the last ``reheat_steps`` steps are raised to at least ``reheat``, and they explore again there."""
        states = torch.tensor(sorted(set(self.recent)), dtype=torch.long)
        t = self.explore.temperature
        self.events["reheated_states"] += int((t[states] < self.cfg.boltzmann.reheat).sum())
        t[states] = t[states].clamp(min=self.cfg.boltzmann.reheat)

    def _periodic_figures(self) -> dict:
        t = self.explore.temperature
        visited = t < self.cfg.boltzmann.t0
        return {"train/failures": self.events["failures"],
                "ttd/mean_temperature": float(t[visited].mean()) if visited.any() else self.cfg.boltzmann.t0,
                "ttd/states_visited": int(visited.sum())}

    def _progress_figures(self) -> dict:
        return {"min": f"{self.minutes:.1f}", "fail": self.events["failures"],
                "trial": self.trial_steps if self.in_trial else self.events["best_trial"]}

    def _extra_state(self) -> dict:
        extra = {"temperature": self.explore.temperature.clone(), "explore_rng": self.explore.generator.get_state(),
                 "in_trial": self.in_trial, "trial_steps": self.trial_steps}
        if self.cfg.boltzmann.reheat > 0:  # (only then: checkpoints of runs without it keep their layout)
            extra["recent"] = torch.tensor(self.recent, dtype=torch.long)
        return extra

    def _check_extra_state(self, extra: dict, ref: dict, fail) -> None:
        """The temperatures of a checkpoint: finite and >= 0."""
        t = extra["temperature"]
        if not bool(torch.isfinite(t).all()) or not bool((t >= 0).all()):
            fail("extra.temperature", "must be finite and >= 0")
        recent = extra.get("recent")
        if recent is not None and recent.numel() and not (0 <= int(recent.min()) and int(recent.max()) < len(t)):
            fail("extra.recent", f"holds states outside [0, {len(t)})")

    def _load_extra_state(self, state: dict) -> None:
        self.explore.temperature.copy_(state["temperature"])
        self.explore.generator.set_state(state["explore_rng"])
        self.in_trial = bool(state["in_trial"])
        self.trial_steps = int(state["trial_steps"])
        if "recent" in state:
            self.recent = state["recent"].tolist()
