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

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)
        b = cfg.boltzmann
        self.explore = BoltzmannPolicy(self.loss.q, t0=b.t0, decay=b.decay, floor=b.floor, seed=cfg.seed)
        self.greedy = GreedyPolicy(self.loss.q)
        self.in_trial = False
        self.trial_steps = 0
        self.events.update(failures=0, greedy_trials=0, best_trial=0)

    def step(self) -> None:
        """One step of learning (see :meth:`~torch_garl.learners.base.Learner.step`): one env step, Boltzmann-explored
        or, in a greedy trial, greedy; TTD updates Q online."""
        if self.in_trial:
            self.trial_step(self.step_online(self.greedy), "ttd")
        else:
            self.explored(self.step_online(self.explore), self.cfg.convergence.test_every)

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
        return {"temperature": self.explore.temperature.clone(), "explore_rng": self.explore.generator.get_state(),
                "in_trial": self.in_trial, "trial_steps": self.trial_steps}

    def _check_extra_state(self, extra: dict, ref: dict, fail) -> None:
        """The temperatures of a checkpoint: finite and >= 0."""
        t = extra["temperature"]
        if not bool(torch.isfinite(t).all()) or not bool((t >= 0).all()):
            fail("extra.temperature", "must be finite and >= 0")

    def _load_extra_state(self, state: dict) -> None:
        self.explore.temperature.copy_(state["temperature"])
        self.explore.generator.set_state(state["explore_rng"])
        self.in_trial = bool(state["in_trial"])
        self.trial_steps = int(state["trial_steps"])
