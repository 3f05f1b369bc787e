"""GA + RL (paper §2–4, protocol §5): the greedy policy runs until a local problem; a GA whose
chromosomes are whole policies solves it from the common start pose; every step feeds TTD."""

from __future__ import annotations

import dataclasses

import torch

from ..files.checkpoint import check_finite, check_like, is_count, is_finite, show
from ..files.runs import atomic_write_text
from ..perception.build import make_learner_env
from ..rules import ga
from ..rules.policy import BoltzmannPolicy, GreedyPolicy
from .local_problems import (OUTCOMES, PROBLEM_FIELDS, PROBLEMS_FILE, RECURRENT_RADIUS, Evaluation, LocalProblem,
                             Pass, end_episode, evaluate_population, first_solver, mark_robot_steps, robot_runs,
                             solver_outcome)
from .tabular import TabularLearner

__all__ = ["GARLLearner", "GA_SEED_OFFSET", "ga_run_config", "LocalProblem", "Pass", "evaluate_population",
           "first_solver", "robot_runs", "mark_robot_steps", "solver_outcome", "PROBLEM_FIELDS", "OUTCOMES",
           "PROBLEMS_FILE", "RECURRENT_RADIUS"]


GA_SEED_OFFSET = 1000
"""The GA env's seed is the run's seed plus this."""

EXPLORE_SEED_OFFSET = 2
"""With ``ga.explore``, the exploring policy's generator's seed is the run's seed plus this (the GA's is plus 1)."""


def ga_run_config(cfg):
    """The config of a run's GA env: chromosomes run from a common start until they fail or solve, so
    their episodes are never truncated."""
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, max_episode_steps=0, room_steps=0))


class GARLLearner(TabularLearner):
    """Stages (a) greedy until a local problem, (b) GA generations from the common start pose until a
    chromosome reaches ``solve_steps`` or ``max_generations`` pass, (c) a new population, repeated
    until the greedy policy runs ``convergence.window`` steps with no failure.

    The chromosomes of a generation run side by side in a batched env (one copy of the world each),
    in population order as if one after another on one robot: the generation ends at the first
    chromosome that solves the problem, so only it and those before it count as robot time and feed
    TTD, trajectory by trajectory in order. After a solution the robot carries on from where the
    solving chromosome left it (its path included). The GA gives a problem up after
    ``max_generations``, or earlier when its best fitness has not improved for ``patience``
    generations (a start pose no chromosome gets away from); the robot is then put back
    ``env.restart_back`` steps earlier on its path and the greedy policy tries again from there.

    The first population of a local problem is bred from the last evaluated population of the one
    before (stage c, with the Q-values of now), the first of all is random. Options from the
    authors' ICINCO papers (protocol §5): ``ga.replay`` off-line replays of each generation's best
    chromosome through TTD; ``ga.open_steps`` learnt states that keep their greedy action; and ours,
    ``ga.confirm``, a second greedy try before a GA starts, ``ga.passes``, ``ga.elite`` and
    ``ga.rank_bred`` (see :class:`~torch_garl.rules.ga.GAConfig`).

    With ``ga.explore`` (ours, issue 30) the robot explores between greedy trials as the TTD learner
    does: Boltzmann actions with a temperature per state (the ``boltzmann`` settings; its own generator,
    the run's seed plus :data:`EXPLORE_SEED_OFFSET`), TTD updating Q online, a failure restarting the
    robot. Every ``convergence.test_every``-th exploration failure starts a greedy trial, stage (a):
    the greedy policy runs until a local problem, which the GA solves as above; after the problem
    (solved or given up) the robot explores again. The run converges as without it, when a greedy run
    lasts ``convergence.window`` steps without a failure.
    """

    name = "ga_rl"
    LEARNED = (("ttd", "q"), ("extra", "population"), ("extra", "fitness"))  # Q, the last population and its fitness

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)
        self.gcfg = cfg.ga
        self.ga_env = make_learner_env(ga_run_config(cfg), self.som, self.advice, batch_size=(cfg.ga.population,),
                                       seed_offset=GA_SEED_OFFSET)
        self.greedy = GreedyPolicy(self.loss.q)
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)
        self.n_base = self.env.base_env.n_base_actions
        self.population: torch.Tensor | None = None  # the last population evaluated
        self.fitness: torch.Tensor | None = None  # ... and its fitness
        self.explore: BoltzmannPolicy | None = None  # ga.explore: the policy between greedy trials
        if self.gcfg.explore:
            b = cfg.boltzmann
            self.explore = BoltzmannPolicy(self.loss.q, t0=b.t0, decay=b.decay, floor=b.floor,
                                           seed=cfg.seed + EXPLORE_SEED_OFFSET)
        self.phase = "explore" if self.explore is not None else "greedy"
        self.greedy_steps = 0  # greedy steps since the last failure
        self.generation = 0
        self.best = 0.0  # best fitness met on the current local problem
        self.stalled = 0  # generations since it last improved
        self.backed_off = 0  # ga.back_off: times the current problem's common start moved back
        self.pending = False  # ga.confirm: a greedy failure waits for the second try
        self.start: dict | None = None
        self.learnt = torch.zeros(self.som.n_states, dtype=torch.bool)  # states the GA leaves at greedy
        self.events.update(local_problems=0, solved=0, given_up=0, generations=0, ga_steps=0, recurrent=0,
                           adopted_states=0, solution_states=0, solved_by_greedy=0, recurrent_states=0,
                           recurrent_known_states=0, dismissed=0, replay_updates=0, learnt_states=0,
                           ga_failures=0, backed_off=0)
        if self.explore is not None:
            self.events.update(explore_failures=0, greedy_trials=0)
        self.problems: list[LocalProblem] = []  # the local problems met, in order
        self.run_states: list[int] = []  # states of the current greedy run (since the last local problem)
        self.held: torch.Tensor | None = None  # convergence.confirm_steps: the table the greedy run acts by ...
        self.held_greedy: GreedyPolicy | None = None  # ... and its greedy policy

    def _new_population(self) -> torch.Tensor:
        q = self.loss.q.detach()
        advice_prob = ga.p_sm(q, self.n_base) if self.n_actions > self.n_base else None
        return ga.new_population(q, self.population, self.fitness, self.gcfg, self.generator, n_base=self.n_base,
                                 advice_prob=advice_prob, learnt=self.learnt)

    def step(self) -> None:
        """One step of learning (see :meth:`~torch_garl.learners.base.Learner.step`): in the greedy phase one greedy
        step (a failure may open a local problem); in the GA phase one whole generation (:meth:`_generation`);
        with ``ga.explore``, between greedy trials one Boltzmann step (:meth:`after_explore_step`)."""
        if self.phase == "explore":
            self.after_explore_step(self.step_online(self.explore))
            return
        if self.phase == "greedy":
            self.hold_greedy_table()
            self.run_states.append(int(self.td.get("state")))
            self.after_greedy_step(self.step_online(self.greedy if self.held is None else self.held_greedy))
            return
        self._generation()

    def hold_greedy_table(self) -> None:
        """Before a greedy step: with ``convergence.confirm_steps``, a greedy run that has run the window
        clean takes the table as it is now and acts by it until the run ends (:attr:`held`), while TTD
        goes on updating Q from its steps; a run that ended lets it go."""
        c = self.cfg.convergence
        if not c.confirm_steps:
            return
        if self.greedy_steps == 0 and self.held is not None:
            self._hold(None)
        elif self.greedy_steps == c.window:
            self._hold(self.loss.q.detach().clone())

    def _hold(self, table: torch.Tensor | None) -> None:
        self.held = table
        self.held_greedy = None if table is None else GreedyPolicy(table)

    def exported_q(self) -> torch.Tensor:
        """The Q-table the run's policy file holds: with ``convergence.confirm_steps`` a converged run's
        held table (the one that ran the confirming steps clean), else Q as it is."""
        return self.held if self.converged and self.held is not None else self.loss.q.detach()

    def after_explore_step(self, failed: bool) -> None:
        """After an exploration step (``ga.explore``; ``failed``: it failed, and the env has restarted the
        robot): every ``convergence.test_every``-th failure starts a greedy trial."""
        if not failed:
            return
        self.events["explore_failures"] += 1
        if self.events["explore_failures"] % self.cfg.convergence.test_every == 0:
            self.events["greedy_trials"] += 1
            self.phase, self.greedy_steps, self.run_states = "greedy", 0, []
            self.clean_run_ended()

    def after_greedy_step(self, failed: bool) -> None:
        """After a greedy step (``failed``: it failed): the greedy run's count and the convergence test;
        at a failure, a local problem (or, with ``ga.confirm``, first a second greedy try)."""
        self.greedy_steps += 1
        if not failed:
            self.clean_step()
            if self.pending and self.greedy_steps >= self.gcfg.solve_steps:
                self.pending = False  # the second try got through: the failure was noise
            c = self.cfg.convergence
            self.converged = self.greedy_steps >= c.window + c.confirm_steps and self.clean_everywhere()
            if self.converged:
                self.log({"train/greedy_run": self.greedy_steps})
            return
        self.log({"train/greedy_steps": self.greedy_steps, "train/greedy_run": self.greedy_steps})
        self.clean_run_ended()
        if self.gcfg.confirm and not self.pending:  # one more greedy try from the restart pose first
            self.pending, self.greedy_steps = True, 0
            self.events["dismissed"] += 1  # taken back below if the second try fails
            return
        if self.pending:
            self.events["dismissed"] -= 1
        self._start_problem()

    def _start_problem(self) -> None:
        """A local problem: the robot is at its restart pose, the common start of the GA."""
        g = self.gcfg
        self.events["local_problems"] += 1
        self.start = self.env.base_env.snapshot()
        (x, y), heading = self.start["body.xy"][0].tolist(), float(self.start["body.heading"][0])
        near = [p for p in self.problems if p.near(x, y)]
        recent = set(self.run_states[-self.cfg.env.restart_back - self.cfg.env.failure_k:])
        if near:  # near an earlier local problem: did the robot meet it in the states solved there?
            self.events["recurrent"] += 1
            known = {s for p in near for s in p.solution or ()}
            self.events["recurrent_states"] += len(recent)
            self.events["recurrent_known_states"] += len(recent & known)
        self.learnt = ga.learnt_states(self.run_states, g.open_steps, self.som.n_states)
        n_learnt = int(self.learnt.sum())
        self.events["learnt_states"] += n_learnt
        self.problems.append(LocalProblem(step=self.steps, x=x, y=y, heading=heading, greedy_run=len(self.run_states),
                                          recurrent=bool(near), learnt=n_learnt))
        self.run_states = []
        self.population = self._new_population()  # (c) of the problem before, with the Q-values of now
        self.phase, self.generation, self.greedy_steps, self.pending = "ga", 0, 0, False

    def _generation(self) -> None:
        """One generation, as one robot would run it: evaluate the population (:meth:`_evaluate`), then
        learn from it and move on (:meth:`_after_evaluation`)."""
        self._after_evaluation(*self._evaluate())

    def _after_evaluation(self, passes: list[Pass], fitness: torch.Tensor, solved: torch.Tensor) -> None:
        """A generation evaluated (``passes``, fitness [P], solved [P], as :meth:`_evaluate` returns them):
        find the solver (the first chromosome that gets through), feed TTD the chromosome runs up to it,
        record the generation, then move on: solved, given up (or backed off), or a new population for
        the next generation."""
        g = self.gcfg
        first = first_solver(solved)
        ran = g.population if first is None else first + 1  # one robot stops at the first solution
        runs, lengths, cut = robot_runs([ps.executed for ps in passes], ran, self.cfg.convergence.max_steps - self.steps)
        if cut:  # the budget ends inside this generation: what fits is kept, and it solves nothing
            first = None
        mark_robot_steps(passes, runs, lengths)
        fitness = torch.where(torch.arange(g.population) < ran, fitness, torch.zeros_like(fitness))  # unrun: unknown
        self._feed_ttd(passes, runs, lengths, carry=first is not None and g.resume_from == "solution")
        self._replay(passes, fitness)
        self._record(passes, fitness, ran, failed_runs=len(runs) - (first is not None))
        if first is not None:
            self._solved(first, passes)
        elif self.generation >= g.max_generations or (g.patience and self.stalled >= g.patience):
            self._give_up()
        else:
            self.population = self._new_population()

    def _evaluate(self) -> tuple[list[Pass], torch.Tensor, torch.Tensor]:
        """Every chromosome from the common start, and again (``ga.passes`` in all) for those that keep
        getting through; the others run only as far as they fail. Returns the passes, fitness [P] (summed
        over the passes a chromosome got through) and solved [P] bool (it got through every pass)."""
        g = self.gcfg
        evaluation = Evaluation(*evaluate_population(self.ga_env, self.population, self.start, g.solve_steps))
        while evaluation.wants_pass(g.passes):
            evaluation.add(*evaluate_population(self.ga_env, self.population, self.start, g.solve_steps))
        return evaluation.passes, evaluation.fitness, evaluation.solved

    def _feed_ttd(self, passes: list[Pass], runs: list[tuple[int, int]], lengths: list[int], carry: bool) -> None:
        """The chromosome runs one robot made (:func:`robot_runs`), through TTD in order. Each run's episode
        ends where the robot is moved on; the solver's stays open when the robot carries on from it (``carry``)."""
        for k, ((p, i), n) in enumerate(zip(runs, lengths)):
            if not (carry and k == len(runs) - 1):
                end_episode(passes[p].traj, i, n)
        if len(passes) == 1:
            self.loss(passes[0].traj)  # [P, T], masked to the steps one robot ran
        else:
            for p, i in runs:
                self.loss(passes[p].traj[i:i + 1])

    def _replay(self, passes: list[Pass], fitness: torch.Tensor) -> None:
        """``ga.replay``: the generation's best chromosome through TTD again, off-line (no robot time)."""
        if not self.gcfg.replay:
            return
        executed = sum(ps.executed for ps in passes)
        best = int(torch.where(executed > 0, fitness, torch.full_like(fitness, -1.0)).argmax())
        for ps in passes:
            if int(ps.executed[best]):
                self.events["replay_updates"] += self.loss.replay(ps.traj[best:best + 1], self.gcfg.replay)

    def _record(self, passes: list[Pass], fitness: torch.Tensor, ran: int, failed_runs: int) -> None:
        """A generation's robot time (``ran`` chromosomes, ``failed_runs`` of their runs failed), its visits,
        counters and log, and the local problem's record; the best fitness so far for ``ga.patience``."""
        for ps in passes:
            self.count_visits(ps.traj.get("state")[ps.traj.get("mask")])
        n = int(sum(ps.executed for ps in passes).sum())
        self.steps += n
        self.env.base_env.add_room_time(n)  # a world set: this room's robot time, GA included
        self.events["ga_steps"] += n
        self.events["ga_failures"] += failed_runs  # chromosome runs that failed (robot time)
        self.events["generations"] += 1
        self.generation += 1
        self.fitness = fitness
        problem = self.problems[-1]
        problem.generations += 1
        problem.ga_steps += n
        best = float(fitness[:ran].max())
        self.stalled = 0 if best > self.best else self.stalled + 1
        self.best = max(self.best, best)
        self.log({"ga/generation": self.generation, "ga/best_fitness": best,
                  "ga/mean_fitness": float(fitness[:ran].mean()),
                  "train/failures": self.events["local_problems"] + self.events["ga_failures"]})  # robot failures so far

    def _solved(self, first: int, passes: list[Pass]) -> None:
        """Chromosome ``first`` solved the local problem: record by whom and the states it went through
        (how many of them the greedy policy took over), then the robot carries on from the solver's end
        (``ga.resume_from: solution``) or from the common start."""
        g = self.gcfg
        problem = self.problems[-1]
        self.events["solved"] += 1
        problem.outcome = solver_outcome(first, g)
        self.events["solved_by_greedy"] += int(problem.outcome == "greedy")  # the greedy policy itself got through
        # how much of the solution the greedy policy took over: the states the solver went through
        # where argmax Q now picks the solver's action
        states = torch.cat([ps.traj.get("state")[first][ps.traj.get("mask")[first]] for ps in passes]).unique()
        greedy = self.loss.q.detach()[states].argmax(-1)
        self.events["adopted_states"] += int((greedy == self.population[first][states]).sum())
        self.events["solution_states"] += int(len(states))
        problem.solution = states.tolist()
        if g.resume_from == "solution":
            self._move_robot(self._solver_end(first))
        else:  # back to the common start: the greedy policy meets the solved problem again at once
            self._move_robot(self.start)
        self._end_problem()

    def _solver_end(self, first: int) -> dict:
        """Where chromosome ``first`` left the robot at the end of the generation's last pass (a one-row snapshot)."""
        return {k: v[first:first + 1] for k, v in self.ga_env.base_env.snapshot().items()}

    def _give_up(self) -> None:
        """The GA found no solution in time: ``ga.back_off`` tries the problem again from further back
        while it may; else the problem is given up and the greedy policy takes over, ``env.restart_back``
        steps back on the robot's path."""
        g = self.gcfg
        if g.back_off and self.backed_off < g.back_offs:  # the same problem, from further back
            self._back_off()
            return
        self.events["given_up"] += 1
        self.problems[-1].outcome = "given_up"
        base = self.env.base_env
        base.rewind(self.cfg.env.restart_back)
        self.td = self.env.reset(snapshot=base.snapshot())
        self._end_problem()

    def _back_off(self) -> None:
        """``ga.back_off``: the same local problem, its common start ``back_off`` steps further back on the
        robot's path, a fresh search from there (generations, best fitness and patience start again)."""
        base = self.env.base_env
        base.rewind(self.gcfg.back_off)
        self.td = self.env.reset(snapshot=base.snapshot())
        self.start = base.snapshot()
        self.backed_off += 1
        self.events["backed_off"] += 1
        self.generation, self.best, self.stalled = 0, 0.0, 0
        self.population = self._new_population()

    def _move_robot(self, snapshot: dict) -> None:
        """Put the robot where ``snapshot`` has it (the solver's end, or the common start), keeping its own
        count of robot time in the room (:meth:`~torch_garl.rules.env.Nomad200Env.add_room_time`): a snapshot
        of the GA's env, or one taken before the generations, counts less."""
        base = self.env.base_env
        if "room_steps" in snapshot:
            snapshot = {**snapshot, "room_steps": base.room_steps.copy()}
        self.td = self.env.reset(snapshot=snapshot)

    def _end_problem(self) -> None:
        self.log({"ga/local_problems": self.events["local_problems"], "ga/solved": self.events["solved"],
                  "ga/given_up": self.events["given_up"], "ga/generations_used": self.generation})
        self.phase = "explore" if self.explore is not None else "greedy"  # ga.explore: the greedy trial ended
        self.generation, self.greedy_steps = 0, 0
        self.best, self.stalled, self.backed_off = 0.0, 0, 0
        self.start = None
        self.learnt = torch.zeros_like(self.learnt)

    def problem_table(self) -> list[dict]:
        """The local problems met so far, one dict of :data:`PROBLEM_FIELDS` each (numbers as floats,
        outcome by name)."""
        return [{**dict(zip(PROBLEM_FIELDS, p.row())), "outcome": p.outcome} for p in self.problems]

    def _write_outputs(self) -> None:
        """``problems.csv``: one row per local problem (:data:`PROBLEM_FIELDS`, outcome by name)."""
        lines = [",".join(PROBLEM_FIELDS)]
        for r in self.problem_table():
            lines.append(",".join(r["outcome"] if k == "outcome" else f"{r[k]:g}" for k in PROBLEM_FIELDS))
        atomic_write_text(self.run_dir.path / PROBLEMS_FILE, "\n".join(lines) + "\n")

    def _periodic_figures(self) -> dict:
        return {f"ga/{k}": self.events[k] for k in ("local_problems", "solved", "given_up")}

    def _progress_figures(self) -> dict:
        figures = {"min": f"{self.minutes:.1f}", "problems": self.events["local_problems"],
                   "gen": self.events["generations"], "greedy": self.greedy_steps}
        if self.explore is not None:
            figures["explore_fail"] = self.events["explore_failures"]
        return figures

    def _extra_state(self) -> dict:
        ga_base = self.ga_env.base_env
        extra = {} if self.explore is None else {  # (only then: checkpoints of runs without it keep their layout)
            "temperature": self.explore.temperature.clone(), "explore_rng": self.explore.generator.get_state()}
        if self.cfg.convergence.confirm_steps:  # (likewise)
            extra["held"] = None if self.held is None else self.held.clone()
        return extra | {
            "phase": self.phase,
            "greedy_steps": self.greedy_steps,
            "generation": self.generation,
            "best": self.best,
            "stalled": self.stalled,
            "backed_off": self.backed_off,
            "pending": self.pending,
            "learnt": self.learnt,
            "population": self.population,
            "fitness": self.fitness,
            "ga_rng": self.generator.get_state(),
            "ga_env_rng": ga_base.rng_state(),
            "start": None if self.start is None else {k: torch.as_tensor(v) for k, v in self.start.items()},
            "problems": torch.tensor([p.row() for p in self.problems], dtype=torch.float64).reshape(-1, len(PROBLEM_FIELDS)),
            "solutions": {str(j): torch.tensor(p.solution, dtype=torch.long) for j, p in enumerate(self.problems)
                          if p.solution is not None},
            "run_states": torch.tensor(self.run_states, dtype=torch.long),
        }

    def _check_extra_state(self, extra: dict, ref: dict, fail) -> None:
        """The GA part of a checkpoint: phase, population [P, S] of actions in range, fitness [P],
        the start state, the local problems' sites and the counters."""
        S, A = self.loss.q.shape
        P = self.cfg.ga.population
        phases = ("explore", "greedy", "ga") if self.explore is not None else ("greedy", "ga")
        if extra["phase"] not in phases:
            fail("extra.phase", f"must be {' or '.join(map(repr, phases))}, found {show(extra['phase'])}"
                 + ("" if self.explore is not None or extra["phase"] != "explore" else " (ga.explore is off)"))
        if self.explore is not None:
            t = extra.get("temperature")
            if not isinstance(t, torch.Tensor) or t.layout != torch.strided or t.dtype != torch.float32 \
                    or tuple(t.shape) != (S,) or not bool(torch.isfinite(t).all()) or not bool((t >= 0).all()):
                fail("extra.temperature", f"must be finite float32 [{S}] temperatures >= 0 (ga.explore is on), "
                                          f"found {show(t)}")
        if self.cfg.convergence.confirm_steps:
            held = extra.get("held", "missing")
            if held is not None and (not isinstance(held, torch.Tensor) or held.layout != torch.strided
                                     or held.dtype != self.loss.q.dtype or tuple(held.shape) != (S, A)
                                     or not bool(torch.isfinite(held).all())):
                fail("extra.held", f"must be None or a finite {self.loss.q.dtype} [{S}, {A}] table "
                                   f"(convergence.confirm_steps is on), found {show(held)}")
        pop = extra["population"]
        if pop is not None:
            if not isinstance(pop, torch.Tensor) or pop.layout != torch.strided or pop.dtype != torch.int64 \
                    or tuple(pop.shape) != (P, S):
                fail("extra.population", f"must be None or int64 [{P}, {S}] (ga.population x states), "
                                         f"found {show(pop)}")
            if pop.numel() and not (0 <= int(pop.min()) and int(pop.max()) < A):
                fail("extra.population", f"holds actions outside [0, {A})")
        fit = extra["fitness"]
        if fit is not None and (not isinstance(fit, torch.Tensor) or fit.layout != torch.strided
                                or not fit.is_floating_point() or tuple(fit.shape) != (P,)):
            fail("extra.fitness", f"must be None or floats [{P}], found {show(fit)}")
        start = extra["start"]
        if start is not None:
            check_like("extra.start", start, ref["env"], fail)
            check_finite("extra.start", start, fail)
        rows = extra["problems"]
        F = len(PROBLEM_FIELDS)
        if not isinstance(rows, torch.Tensor) or rows.layout != torch.strided or rows.dtype != torch.float64 \
                or rows.dim() != 2 or rows.shape[1] != F or not bool(torch.isfinite(rows).all()):
            fail("extra.problems", f"must be finite float64 [N, {F}] ({', '.join(PROBLEM_FIELDS)}), found {show(rows)}")
        outcome = rows[:, PROBLEM_FIELDS.index("outcome")]
        if not bool(((outcome >= 0) & (outcome < len(OUTCOMES)) & (outcome == outcome.round())).all()):
            fail("extra.problems", f"holds an outcome that is not an index of {', '.join(OUTCOMES)}")
        solutions = extra["solutions"]
        for j, states in solutions.items():
            if not (isinstance(j, str) and j.isdigit() and int(j) < len(rows)):
                fail("extra.solutions", f"must map local problems' indices (0 .. {len(rows) - 1}) to states, "
                                        f"found the key {show(j)}")
            if not isinstance(states, torch.Tensor) or states.layout != torch.strided or states.dtype != torch.int64 \
                    or states.dim() != 1 or (states.numel() and not (0 <= int(states.min()) and int(states.max()) < S)):
                fail(f"extra.solutions.{j}", f"must be int64 [N] states in [0, {S}), found {show(states)}")
        if type(extra["pending"]) is not bool:
            fail("extra.pending", f"must be true or false, found {show(extra['pending'])}")
        if extra["phase"] == "ga" and (pop is None or start is None):
            fail("extra", "is in the GA phase without a population or a start state")
        if extra["phase"] == "ga" and not len(rows):
            fail("extra.problems", "is empty while the run is in the GA phase (its local problem is the last row)")
        for key in ("greedy_steps", "generation", "stalled", "backed_off"):
            if key == "backed_off" and key not in extra:  # an older checkpoint
                continue
            if not is_count(extra[key]):
                fail(f"extra.{key}", f"must be a whole number in [0, 2**53), found {show(extra[key])}")
        if not is_finite(extra["best"]):
            fail("extra.best", f"must be a finite number, found {show(extra['best'])}")

    def _load_extra_state(self, state: dict) -> None:
        self.phase = state["phase"]
        self.greedy_steps = int(state["greedy_steps"])
        self.generation = int(state["generation"])
        self.best = float(state["best"])
        self.stalled = int(state["stalled"])
        self.backed_off = int(state.get("backed_off", 0))  # older checkpoints: no back-off
        self.pending = state["pending"]
        self.learnt = state["learnt"].clone()
        self.population = state["population"]
        self.fitness = state["fitness"]
        self.generator.set_state(state["ga_rng"])
        self.ga_env.base_env.set_rng_state(state["ga_env_rng"])
        self.start = None if state["start"] is None else {k: v.numpy() for k, v in state["start"].items()}
        solutions = {int(j): v.tolist() for j, v in state["solutions"].items()}
        self.problems = [LocalProblem.from_row(row, solutions.get(j)) for j, row in enumerate(state["problems"].tolist())]
        self.run_states = state["run_states"].tolist()
        if self.explore is not None:
            self.explore.temperature.copy_(state["temperature"])
            self.explore.generator.set_state(state["explore_rng"])
        if self.cfg.convergence.confirm_steps:
            self._hold(None if state["held"] is None else state["held"].clone())
