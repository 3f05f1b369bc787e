"""GA + RL (paper §2–4, protocol §5): the greedy policy runs until a local problem; a GA whose
chromosomes are whole policies solves it from the common start pose; every step feeds TTD."""

from __future__ import annotations

import dataclasses

import torch

from ..files.checkpoint import check_finite, check_like, is_count, is_finite, show
from ..files.runs import atomic_write_text
from ..perception.build import make_learner_env
from ..rules import ga
from ..rules.ga_collector import GACollector
from ..rules.policy import GreedyPolicy
from .tabular import TabularLearner

__all__ = ["GARLLearner", "evaluate_population", "PROBLEM_FIELDS", "OUTCOMES", "PROBLEMS_FILE"]


def end_episode(traj, row: int, n: int) -> None:
    """Mark step ``n - 1`` of trajectory ``row`` of ``traj`` [P, T] as the end of an episode
    (``done``, ``truncated``): the robot is moved on from there, so TTD flushes its window there."""
    done = traj.get(("next", "done"))
    if not bool(done[row, n - 1]):  # a failure has ended it already
        done[row, n - 1] = True
        traj.get(("next", "truncated"))[row, n - 1] = True


def evaluate_population(env, population: torch.Tensor, start_snapshot: dict, solve_steps: int):
    """Run chromosomes [P, S] side by side in the batched ``env`` (batch [P]) from one start state,
    each until it fails or reaches ``solve_steps``. Returns (trajectories [P, T] with ``mask`` of the
    steps each chromosome executed, fitness [P] = steps before its failure or ``solve_steps``,
    executed steps [P], which chromosomes reached ``solve_steps`` without failing [P] bool): one
    batch of :class:`~torch_garl.rules.ga_collector.GACollector`."""
    gen = GACollector(env, population, start=start_snapshot, solve_steps=solve_steps).rollout()
    return gen["trajectory"], gen["fitness"], gen["executed"], gen["solved"]


# Columns of the per-problem record (one row per local problem, in the order met): where the robot
# time of a run goes. ``outcome``: see OUTCOMES.
PROBLEM_FIELDS = ("step", "x", "y", "heading", "greedy_run", "generations", "ga_steps", "outcome", "recurrent",
                  "learnt")
OUTCOMES = ("open", "greedy", "bred", "random", "given_up", "elite")
PROBLEMS_FILE = "problems.csv"  # in the run directory, written when the run ends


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
    """

    name = "ga_rl"
    LEARNED = (("ttd", "q"), ("extra", "population"), ("extra", "fitness"))  # Q, the last population and its fitness

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)
        self.gcfg = cfg.ga
        # chromosomes run from a common start until they fail or solve: their episodes are never truncated
        ga_cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, max_episode_steps=0, room_steps=0))
        self.ga_env = make_learner_env(ga_cfg, self.som, self.advice, batch_size=(cfg.ga.population,), seed_offset=1000)
        self.greedy = GreedyPolicy(self.loss.q)
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)
        self.n_base = self.env.base_env.n_base_actions
        self.population: torch.Tensor | None = None  # the last population evaluated
        self.fitness: torch.Tensor | None = None  # ... and its fitness
        self.phase = "greedy"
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
        self.problems: list[list[float]] = []  # PROBLEM_FIELDS per local problem
        self.solutions: dict[int, list[int]] = {}  # problem index -> the states its solver went through
        self.run_states: list[int] = []  # states of the current greedy run (since the last local problem)

    def _new_population(self) -> torch.Tensor:
        q = self.loss.q.detach()
        advice_prob = ga.p_sm(q, self.n_base) if self.n_actions > self.n_base else None
        return ga.new_population(q, self.population, self.fitness, self.gcfg, self.generator, n_base=self.n_base,
                                 advice_prob=advice_prob, learnt=self.learnt)

    def step(self) -> None:
        """One step of learning (see :meth:`~torch_garl.learners.base.Learner.step`): in the greedy phase one greedy
        step (a failure may open a local problem); in the GA phase one whole generation (:meth:`_generation`)."""
        if self.phase == "greedy":
            self.run_states.append(int(self.td.get("state")))
            failed = self.step_online(self.greedy)
            self.greedy_steps += 1
            if not failed:
                self.clean_step()
                if self.pending and self.greedy_steps >= self.gcfg.solve_steps:
                    self.pending = False  # the second try got through: the failure was noise
                self.converged = self.greedy_steps >= self.cfg.convergence.window and self.clean_everywhere()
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
            return
        self._generation()

    def _start_problem(self) -> None:
        """A local problem: the robot is at its restart pose, the common start of the GA."""
        g = self.gcfg
        self.events["local_problems"] += 1
        self.start = self.env.base_env.snapshot()
        (x, y), heading = self.start["body.xy"][0].tolist(), float(self.start["body.heading"][0])
        near = [j for j, row in enumerate(self.problems) if (x - row[1]) ** 2 + (y - row[2]) ** 2 < 0.25]
        recent = set(self.run_states[-self.cfg.env.restart_back - self.cfg.env.failure_k:])
        if near:  # within 0.5 m of an earlier local problem: did the robot meet it in the states solved there?
            self.events["recurrent"] += 1
            known = {s for j in near for s in self.solutions.get(j, ())}
            self.events["recurrent_states"] += len(recent)
            self.events["recurrent_known_states"] += len(recent & known)
        self.learnt = ga.learnt_states(self.run_states, g.open_steps, self.som.n_states)
        n_learnt = int(self.learnt.sum())
        self.events["learnt_states"] += n_learnt
        self.problems.append([float(self.steps), x, y, heading, float(len(self.run_states)), 0.0, 0.0, 0.0,
                              float(bool(near)), float(n_learnt)])
        self.run_states = []
        self.population = self._new_population()  # (c) of the problem before, with the Q-values of now
        self.phase, self.generation, self.greedy_steps, self.pending = "ga", 0, 0, False

    def _generation(self) -> None:
        """One generation: every chromosome from the common start (``ga.passes`` times for those that
        keep getting through), robot time and TTD for those one robot would have run, in order."""
        g = self.gcfg
        traj, fitness, executed, solved = evaluate_population(self.ga_env, self.population, self.start, g.solve_steps)
        passes = [(traj, executed)]
        for _ in range(1, g.passes):  # a solution gets through every pass; the others run only as far as they fail
            if not solved.any():
                break
            t, f, e, ok = evaluate_population(self.ga_env, self.population, self.start, g.solve_steps)
            e = torch.where(solved, e, torch.zeros_like(e))
            fitness = fitness + torch.where(solved, f, torch.zeros_like(f))
            passes.append((t, e))
            solved = solved & ok
        first = int(solved.nonzero()[0]) if solved.any() else None
        ran = g.population if first is None else first + 1
        # one robot: chromosome i's passes one after another, chromosomes in order, stopping at the first solution
        segments = [(p, i) for i in range(ran) for p in range(len(passes)) if int(passes[p][1][i])]
        budget = self.cfg.convergence.max_steps - self.steps
        lengths = [int(passes[p][1][i]) for p, i in segments]
        if sum(lengths) > budget:  # the budget ends inside this generation: keep what fits, in order
            kept, left = [], budget
            for seg, n in zip(segments, lengths):
                if left > 0:
                    kept.append((seg, min(n, left)))
                left -= n
            segments, lengths = [seg for seg, _ in kept], [n for _, n in kept]
            first = None
        for p, (t, e) in enumerate(passes):  # the masks of the steps one robot ran
            run = torch.zeros_like(e)
            for (q, i), n in zip(segments, lengths):
                if q == p:
                    run[i] = n
            t.set("mask", torch.arange(t.shape[1])[None, :] < run[:, None])
            e.copy_(run)
        carry = first is not None and g.resume_from == "solution"
        # through TTD in order, as on one robot: each segment's episode ends where the robot is moved on,
        # the solver's stays open when the robot carries on from it
        for k, ((p, i), n) in enumerate(zip(segments, lengths)):
            if not (carry and k == len(segments) - 1):
                end_episode(passes[p][0], i, n)
        if len(passes) == 1:
            self.loss(traj)
        else:
            for p, i in segments:
                self.loss(passes[p][0][i:i + 1])
        executed = sum(e for _, e in passes)
        fitness = torch.where(torch.arange(g.population) < ran, fitness, torch.zeros_like(fitness))  # unrun: unknown
        if g.replay:  # off-line: the generation's best chromosome through TTD again (no robot time)
            best = int(torch.where(executed > 0, fitness, torch.full_like(fitness, -1.0)).argmax())
            for t, e in passes:
                if int(e[best]):
                    self.events["replay_updates"] += self.loss.replay(t[best:best + 1], g.replay)
        for t, _ in passes:
            self.count_visits(t.get("state")[t.get("mask")])
        n = int(executed.sum())
        self.steps += n
        self.env.base_env.add_room_time(n)  # a world set: this room's robot time, GA included
        self.events["ga_steps"] += n
        self.events["ga_failures"] += len(segments) - (first is not None)  # chromosome runs that failed (robot time)
        self.events["generations"] += 1
        self.generation += 1
        self.fitness = fitness
        problem = self.problems[-1]
        problem[5] += 1
        problem[6] += n
        best = float(fitness[:ran].max())
        self.stalled = 0 if best > self.best else self.stalled + 1
        self.best = max(self.best, best)
        self.log({"ga/generation": self.generation, "ga/best_fitness": float(fitness[:ran].max()),
                  "ga/mean_fitness": float(fitness[:ran].mean()),
                  "train/failures": self.events["local_problems"] + self.events["ga_failures"]})  # robot failures so far
        if first is not None:
            self.events["solved"] += 1
            by = ("greedy" if first < g.n_greedy else "elite" if first < g.n_greedy + g.elite
                  else "random" if first >= g.population - g.n_random else "bred")
            problem[7] = OUTCOMES.index(by)
            self.events["solved_by_greedy"] += int(by == "greedy")  # the greedy policy itself got through
            # how much of the solution the greedy policy took over: the states the solver went through
            # where argmax Q now picks the solver's action
            states = torch.cat([t.get("state")[first][t.get("mask")[first]] for t, _ in passes]).unique()
            greedy = self.loss.q.detach()[states].argmax(-1)
            self.events["adopted_states"] += int((greedy == self.population[first][states]).sum())
            self.events["solution_states"] += int(len(states))
            self.solutions[len(self.problems) - 1] = states.tolist()
            if g.resume_from == "solution":
                winner = {k: v[first:first + 1] for k, v in self.ga_env.base_env.snapshot().items()}
                self._move_robot(winner)
            else:  # back to the common start: the greedy policy meets the solved problem again at once
                self._move_robot(self.start)
            self._end_problem()
        elif self.generation >= g.max_generations or (g.patience and self.stalled >= g.patience):
            if g.back_off and self.backed_off < g.back_offs:  # the same problem, from further back
                self._back_off()
                return
            self.events["given_up"] += 1
            problem[7] = OUTCOMES.index("given_up")
            base = self.env.base_env
            base.rewind(self.cfg.env.restart_back)
            self.td = self.env.reset(snapshot=base.snapshot())
            self._end_problem()
        else:
            self.population = self._new_population()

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
        self.phase, self.generation, self.greedy_steps = "greedy", 0, 0
        self.best, self.stalled, self.backed_off = 0.0, 0, 0
        self.start = None
        self.learnt = torch.zeros_like(self.learnt)

    def problem_table(self) -> list[dict]:
        """The local problems met so far, one dict of :data:`PROBLEM_FIELDS` each (outcome by name)."""
        rows = [dict(zip(PROBLEM_FIELDS, row)) for row in self.problems]
        for r in rows:
            r["outcome"] = OUTCOMES[int(r["outcome"])]
        return rows

    def _write_outputs(self) -> None:
        """``problems.csv``: one row per local problem (:data:`PROBLEM_FIELDS`, outcome by name)."""
        lines = [",".join(PROBLEM_FIELDS)]
        for r in self.problem_table():
            lines.append(",".join(r["outcome"] if k == "outcome" else f"{r[k]:g}" for k in PROBLEM_FIELDS))
        atomic_write_text(self.run_dir.path / PROBLEMS_FILE, "\n".join(lines) + "\n")

    def _periodic_figures(self) -> dict:
        return {f"ga/{k}": self.events[k] for k in ("local_problems", "solved", "given_up")}

    def _progress_figures(self) -> dict:
        return {"min": f"{self.minutes:.1f}", "problems": self.events["local_problems"],
                "gen": self.events["generations"], "greedy": self.greedy_steps}

    def _extra_state(self) -> dict:
        ga_base = self.ga_env.base_env
        return {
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
            "problems": torch.tensor(self.problems, dtype=torch.float64).reshape(-1, len(PROBLEM_FIELDS)),
            "solutions": {str(j): torch.tensor(v, dtype=torch.long) for j, v in self.solutions.items()},
            "run_states": torch.tensor(self.run_states, dtype=torch.long),
        }

    def _check_extra_state(self, extra: dict, ref: dict, fail) -> None:
        """The GA part of a checkpoint: phase, population [P, S] of actions in range, fitness [P],
        the start state, the local problems' sites and the counters."""
        S, A = self.loss.q.shape
        P = self.cfg.ga.population
        if extra["phase"] not in ("greedy", "ga"):
            fail("extra.phase", f"must be 'greedy' or 'ga', found {show(extra['phase'])}")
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
        if type(extra["pending"]) is not bool:
            fail("extra.pending", f"must be true or false, found {show(extra['pending'])}")
        if extra["phase"] == "ga" and (pop is None or start is None):
            fail("extra", "is in the GA phase without a population or a start state")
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
        self.problems = state["problems"].tolist()
        self.solutions = {int(j): v.tolist() for j, v in state["solutions"].items()}
        self.run_states = state["run_states"].tolist()
