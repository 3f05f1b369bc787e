"""Typed configs: dataclasses are the schema, YAML files in ``configs/`` hold values, and dotted
``key=value`` overrides change them. Every unknown key or wrong type is a :class:`ConfigError`
naming the file, line and key and what was expected.

This module imports no torch (nor anything that does): ``torch-garl config show`` and the argument
checks of every command read the schema without loading torch, so they answer at once. The GA's
options (:class:`GAConfig`) live here for that reason; :mod:`torch_garl.rules.ga` re-exports them.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import re
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml

from .errors import ConfigError
from .sim.nomad import (ACTIONS_DEG, CONTROL_PERIOD, DEFAULT_PROFILE, INCH, LINEAR_VELOCITY, ROBOT_RADIUS,
                        SONAR_CONE_DEG, SONAR_MAX_RANGE, SONAR_MIN_RANGE, SONAR_MOUNT_RADIUS, SONAR_PROFILES, SONAR_RAYS,
                        TARGET_DISTANCE)
from .yamlio import YamlDoc, format_key, read_yaml, short_repr

__all__ = [
    "flat_dict",
    "EnvConfig",
    "TTDConfig",
    "BoltzmannConfig",
    "GAConfig",
    "ConvergenceConfig",
    "AdviceConfig",
    "DQNConfig",
    "LoggingConfig",
    "TestConfig",
    "RunConfig",
    "LearnerInfo",
    "LEARNERS",
    "learner_names",
    "learner_info",
    "from_dict",
    "to_dict",
    "load_config",
    "mapper_config_path",
    "apply_overrides",
    "config_path",
    "available_configs",
    "run_configs",
    "OTHER_CONFIGS",
    "field_comments",
    "describe_config",
]


@dataclass
class EnvConfig:
    """The simulated Nomad 200 and the task (protocol §1, §3)."""

    world: str | list[str] = "training"  # world name (envs/NAME.yaml), path to a world YAML file, or a world set:
    # a list of them or a folder of world files (rooms side by side, a room drawn at each reset; protocol §1)
    profile: Literal["ideal", "noisy"] = DEFAULT_PROFILE  # sonar realism: noisy = specular loss, noise, 1-inch steps, outliers
    linear_velocity: float = LINEAR_VELOCITY  # m/s, constant (paper §5.1)
    control_period: float = CONTROL_PERIOD  # s per action (paper §5.1)
    substeps: int = 3  # pymunk sub-steps per control period
    robot_radius: float = ROBOT_RADIUS  # m, body circle
    actions_deg: list[float] = field(default_factory=lambda: list(ACTIONS_DEG))  # angular velocities of A, deg/s, CCW
    # positive (default -40 .. 40 in steps of 10: up to the drive limit)
    sonar_mount_radius: float = SONAR_MOUNT_RADIUS  # m, transducers from the centre
    sonar_cone_deg: float = SONAR_CONE_DEG  # beam width
    sonar_rays: int = SONAR_RAYS  # rays per beam
    sonar_min_range: float = SONAR_MIN_RANGE  # m
    sonar_max_range: float = SONAR_MAX_RANGE  # m, also the reading when nothing echoes
    specular_deg: float = 40.0  # noisy: a ray hitting a surface farther than this from its normal is lost
    noise_sigma: float = 0.01  # noisy: Gaussian noise, fraction of the range
    quantum: float = INCH  # noisy: readings quantised to this step (m)
    outlier_prob: float = 0.02  # noisy: fraction of readings replaced by max range
    d_right_min: float = 0.25  # r = -1 when d_right is below this (m)
    d_right_max: float = 0.90  # r = -1 when d_right is above this (m)
    d_front_min: float = 0.30  # r = -1 when d_front is below this (m)
    failure_k: int = 3  # consecutive negative reinforcements that make a failure
    reward_shaping: float = 0.0  # ours (issue 22): the learners' reward inside the band is -reward_shaping * |d_right - shaping_target| / (d_right_max - d_right_min) instead of 0; failures and tests keep the paper's r (0: the paper's)
    shaping_target: float = TARGET_DISTANCE  # m, the distance to the right wall that the shaped reward prefers (D* of the proof's controller)
    front_shaping: float = 0.0  # ours (issue 30): where r = 0, the learners' reward also falls by front_shaping * (front_clearance - d_front) / (front_clearance - d_front_min) while d_front < front_clearance: a wall ahead costs before it fails (0: off)
    front_clearance: float = 1.0  # m, the distance ahead below which front_shaping grades the reward
    restart_back: int = 10  # restart this many steps before the failing sequence began
    restart_history: int = 300  # poses kept per robot: how far back repeated restarts can reach
    restart_on_failure: bool = True  # a reset after a failure returns the robot to its restart pose
    max_episode_steps: int = 0  # truncate episodes after this many steps (0: never)
    room_steps: int = 0  # a world set: truncate a robot's episode after this many steps in one room (failures and
    # restarts included), so that the next reset draws a room (0: rooms change only by max_episode_steps)

    def __post_init__(self) -> None:
        if isinstance(self.world, list) and not self.world:
            raise ConfigError("env.world: expected a world or a list of worlds, found []")
        if self.profile not in SONAR_PROFILES:
            raise ConfigError(f"env.profile: expected 'ideal' or 'noisy', found {self.profile!r}")
        check_positive(self, ["linear_velocity", "control_period", "substeps", "robot_radius", "sonar_rays",
                              "sonar_min_range", "sonar_max_range", "failure_k"])
        if not self.actions_deg:
            raise ConfigError("env.actions_deg: expected at least one angular velocity, found []")
        if self.sonar_min_range >= self.sonar_max_range:
            raise ConfigError("env.sonar_min_range must be below env.sonar_max_range")
        if not self.d_right_min < self.d_right_max:
            raise ConfigError("env.d_right_min must be below env.d_right_max")
        if self.reward_shaping < 0:
            raise ConfigError(f"env.reward_shaping: expected 0 (off) or a positive scale, found {self.reward_shaping}")
        if self.front_shaping < 0:
            raise ConfigError(f"env.front_shaping: expected 0 (off) or a positive scale, found {self.front_shaping}")
        if self.front_clearance <= self.d_front_min:
            raise ConfigError(f"env.front_clearance: expected a distance above env.d_front_min "
                              f"({self.d_front_min} m), found {self.front_clearance}")
        if not 0 <= self.outlier_prob <= 1:
            raise ConfigError(f"env.outlier_prob: expected a probability in [0, 1], found {self.outlier_prob}")
        for name in ("restart_back", "restart_history", "max_episode_steps", "room_steps", "noise_sigma", "quantum",
                     "specular_deg"):
            if getattr(self, name) < 0:
                raise ConfigError(f"env.{name}: expected a value >= 0, found {getattr(self, name)}")


@dataclass
class TTDConfig:
    """TTD(λ, m) (paper Table 1, §5.1)."""

    beta: float = 0.35  # learning rate β
    lmbda: float = 0.8  # λ
    gamma: float = 0.95  # discount γ
    m: int = 30  # window length
    q_low: float = -1.0  # Q starts uniform in [q_low, q_high)
    q_high: float = 0.0  # ... its upper end (excluded)
    end_value: Literal["bootstrap", "zero"] = "bootstrap"  # u at the last step of an episode that ends without a
    # failure: bootstrap = max Q(s', .) (ours), zero = 0 (Cichosz's code)
    soft_sigma: float = 0.0  # soft states (ours): updates also move Q of the state map's neighbours within this
    # radius, grid units (0: hard states, the paper's)

    def __post_init__(self) -> None:
        if self.end_value not in ("bootstrap", "zero"):
            raise ConfigError(f"ttd.end_value: expected 'bootstrap' or 'zero', found {self.end_value!r}")
        if not (0 < self.beta <= 1 and 0 <= self.lmbda <= 1 and 0 < self.gamma <= 1):
            raise ConfigError(f"ttd: expected 0 < beta <= 1, 0 <= lmbda <= 1, 0 < gamma <= 1; found beta={self.beta}, "
                              f"lmbda={self.lmbda}, gamma={self.gamma}")
        if self.m < 1:
            raise ConfigError(f"ttd.m: expected an integer >= 1, found {self.m}")
        if not self.q_low < self.q_high:
            raise ConfigError("ttd.q_low must be below ttd.q_high")
        if not (math.isfinite(self.soft_sigma) and self.soft_sigma >= 0):
            raise ConfigError(f"ttd.soft_sigma: expected a radius >= 0 in grid units (0: hard states), found {self.soft_sigma}")


@dataclass
class BoltzmannConfig:
    """Boltzmann exploration with a temperature per state (paper Eq. 4, protocol §5)."""

    t0: float = 1.0  # initial temperature of every state
    decay: float = 0.999  # T(s) <- decay * T(s) at each visit of s
    floor: float = 0.01  # temperatures never drop below this
    reheat: float = 0.0  # ours, off: at a failure, the states of the last reheat_steps steps are heated to >= this
    reheat_steps: int = 13  # ... that many steps back (failure_k + restart_back: the failing stretch)

    def __post_init__(self) -> None:
        if not (self.t0 > 0 and 0 < self.decay <= 1 and 0 < self.floor <= self.t0):
            raise ConfigError(f"boltzmann: expected t0 > 0, 0 < decay <= 1, 0 < floor <= t0; found {self}")
        if not (0 <= self.reheat <= self.t0) or self.reheat_steps < 1:
            raise ConfigError(f"boltzmann.reheat: expected 0 (off) .. t0 ({self.t0:g}) and reheat_steps >= 1, found "
                              f"{self.reheat:g} and {self.reheat_steps}")


@dataclass
class GAConfig:
    """The GA of protocol §5 (paper §5.2)."""

    population: int = 20  # chromosomes per generation
    n_greedy: int = 1  # the greedy chromosome (all that has been learnt)
    n_random: int = 6  # random chromosomes (with P_SM advice actions when advice is on)
    elite: int = 0  # ours: the best chromosomes of the last evaluated generation, carried over unchanged
    # (after the greedy one; they take places of bred ones)
    solve_steps: int = 100  # a local problem is solved by a chromosome that controls the robot this long
    passes: int = 1  # ours: ... this long from the common start this many times running (sonar noise differs)
    max_generations: int = 30  # give the local problem up after this many generations
    patience: int = 5  # ... or once the best fitness has not improved for this many generations (0: never)
    resume_from: str = "solution"  # after a solution the greedy policy goes on from: solution (where the solver
    # ended) or start (the common start pose, so that it meets the solved problem again at once)
    replay: int = 0  # off-line replay (authors' ICINCO papers): after each evaluated generation, the best
    # chromosome's states, actions and reinforcements go through TTD this many more times (no robot time)
    open_steps: int = 40  # learnt states (ICINCO papers): when the greedy policy moved M > K steps before the
    # local problem, only the states of its last K = open_steps moves stay open to the GA; the states of the
    # first M - K keep their greedy action in every chromosome (0: every state open; 40 measured: docs/evidence.md)
    rank_bred: bool = False  # ours: the bred chromosomes run fittest parents first (the sum of their parents'
    # fitness; ties keep the breeding order), so that one robot, which stops at the first solution, tries the
    # likeliest solutions first
    back_off: int = 0  # ours: a local problem the GA gives up is tried again from a common start this many steps
    # further back along the robot's path (a turn that must begin before the restart pose), up to back_offs
    # times, before the greedy policy takes over (0: off, the problem is given up at once)
    back_offs: int = 2  # ... how many times the common start moves back for one local problem
    explore: bool = False  # ours: between greedy trials the robot explores as TTD does (Boltzmann actions, the
    # temperatures of `boltzmann`; a failure restarts it); every convergence.test_every-th exploration failure
    # starts a greedy trial, the greedy phase, whose failure is a local problem for the GA; after the problem
    # the robot explores again (off: the paper's GA + RL, greedy between local problems)
    confirm: bool = False  # a local problem starts a GA only if the greedy policy, restarted, fails again
    # within solve_steps steps (else the failure is taken for sonar noise and the greedy run goes on)
    q_ceiling: float = -1e-6  # Q is clamped below this in Ps (Eq. 3 needs Q < 0)
    crossover_eps: float = 1e-6  # ε in the crossover swap probability
    fitness_eps: float = 1e-3  # added to every fitness in the selection

    def __post_init__(self) -> None:
        if self.population < 1 or self.n_greedy < 0 or self.n_random < 0:
            raise ConfigError(f"ga: population must be >= 1 and n_greedy, n_random >= 0, found "
                              f"{self.population}, {self.n_greedy}, {self.n_random}")
        if self.elite < 0:
            raise ConfigError(f"ga.elite: expected an integer >= 0, found {self.elite}")
        if self.n_greedy + self.elite + self.n_random > self.population:
            raise ConfigError(f"ga: n_greedy + elite + n_random ({self.n_greedy + self.elite + self.n_random}) "
                              f"exceeds the population ({self.population})")
        if self.solve_steps < 1 or self.passes < 1 or self.max_generations < 1 or self.patience < 0:
            raise ConfigError("ga: solve_steps, passes and max_generations must be >= 1, patience >= 0")
        if self.replay < 0 or self.open_steps < 0:
            raise ConfigError(f"ga.replay and ga.open_steps: expected integers >= 0, found {self.replay}, "
                              f"{self.open_steps}")
        if self.back_off < 0 or self.back_offs < 0:
            raise ConfigError(f"ga.back_off and ga.back_offs: expected integers >= 0, found {self.back_off}, "
                              f"{self.back_offs}")
        if self.resume_from not in ("solution", "start"):
            raise ConfigError(f"ga.resume_from: expected 'solution' or 'start', found {self.resume_from!r}")
        if self.q_ceiling >= 0:
            raise ConfigError(f"ga.q_ceiling: expected a negative number, found {self.q_ceiling}")

    @property
    def n_bred(self) -> int:
        return self.population - self.n_greedy - self.elite - self.n_random


@dataclass
class ConvergenceConfig:
    """Convergence and the step budget (protocol §7)."""

    window: int = 2000  # converged when the greedy policy runs this many steps (2000: the paper's 10 min) with no failure
    test_every: int = 10  # TTD: a greedy trial after every test_every-th failure
    max_steps: int = 100000  # budget; a run that has not converged by then is reported as not converged
    every_world: int = 0  # a world set: the converging greedy run must also run this many clean steps in each
    # room (needs env.room_steps or env.max_episode_steps > 0: robots change rooms only when an episode ends); 0: off
    confirm_steps: int = 0  # GA + RL (ours, issue 30): after the window, the greedy run goes on this many steps
    # acting by the table as it was at the window's end (Q still learns), and the run converges only if they are
    # clean too: the exported policy is that table, one that ran them clean itself; 0: off (the paper's test)

    def __post_init__(self) -> None:
        check_positive(self, ["window", "test_every", "max_steps"], prefix="convergence")
        if self.confirm_steps < 0:
            raise ConfigError(f"convergence.confirm_steps: expected a number of steps >= 0, found {self.confirm_steps}")
        if self.every_world < 0:
            raise ConfigError(f"convergence.every_world: expected a number of steps >= 0, found {self.every_world}")


_IMPORT_PATH = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


@dataclass
class AdviceConfig:
    """The support module (protocol §6): one advice block per alpha, each alpha x theta_fuzzy."""

    alphas: list[float] = field(default_factory=list)  # [] = no advice; [1.0] = advice1; [1.7] = advice2
    fuzzy: str = ""  # fuzzy rule file ("" = the shipped configs/fuzzy.yaml)
    blocks: list[str] = field(default_factory=list)  # blocks you write: "module:factory" import paths, each
    # factory called with no arguments (torch_garl.rules.advice.load_advice_block); their actions follow the fuzzy ones

    def __post_init__(self) -> None:
        for i, spec in enumerate(self.blocks):
            if not isinstance(spec, str) or not _IMPORT_PATH.fullmatch(spec):
                raise ConfigError(f"advice.blocks[{i}]: expected an import path 'package.module:factory', "
                                  f"found {spec!r}")


@dataclass
class DQNConfig:
    """TorchRL's stock DQN on the raw sonar (the baseline a user would pick today; issue 7)."""

    hidden: list[int] = field(default_factory=lambda: [64, 64])  # MLP widths from sonar [16] to Q [|A|]
    lr: float = 1e-3  # Adam learning rate
    gamma: float = 0.95  # discount (as TTD's)
    buffer_size: int = 50000  # replay buffer capacity (transitions)
    batch_size: int = 64  # transitions per gradient step
    warmup: int = 500  # steps of random actions before learning starts
    train_every: int = 1  # env steps per gradient step
    target_update: float = 0.01  # soft target-network update rate (tau)
    eps_start: float = 1.0  # epsilon-greedy exploration, decayed linearly ...
    eps_end: float = 0.05  # ... to this epsilon ...
    eps_steps: int = 20000  # ... over this many steps
    test_every: int = 10  # a greedy trial after every test_every-th failure (as the TTD learner)

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ConfigError(f"dqn.hidden: expected a list of positive widths, found {self.hidden}")
        check_positive(self, ["lr", "gamma", "buffer_size", "batch_size", "train_every", "target_update",
                              "eps_steps", "test_every"], prefix="dqn")
        if not 0 <= self.eps_end <= self.eps_start <= 1:
            raise ConfigError("dqn: expected 0 <= eps_end <= eps_start <= 1")


@dataclass
class LoggingConfig:
    """Where and how often a run reports."""

    logger: Literal["csv", "tensorboard", "both"] = "csv"  # CSV always; tensorboard (= both) adds TensorBoard
    log_every: int = 1000  # steps between periodic train/... and time/... records
    checkpoint_every: int = 10000  # steps between checkpoints (one is also written at the end and on Ctrl-C)

    def __post_init__(self) -> None:
        check_positive(self, ["log_every", "checkpoint_every"], prefix="logging")


@dataclass
class TestConfig:
    """The test of a final policy (protocol §7): greedy, no learning, from every start pose."""

    world: str = "testing"  # world name or path
    minutes: float = 10.0  # simulated minutes from each start pose

    def __post_init__(self) -> None:
        check_positive(self, ["minutes"], prefix="test")


COMPARE_BATCH = 32
"""The default ``--batch`` of ``compare``, every ``experiment`` and ``train --seeds``: the most runs of one TTD or
GA + RL config stepped as one batched env."""
SEED_MAX = 2**32 - 1  # NumPy's global generator takes seeds 0 .. 2**32 - 1


def check_seed(seed: int, key: str = "seed") -> None:
    """Raise :class:`ConfigError` unless ``seed`` is an integer in 0 .. 2**32 - 1 (what NumPy accepts)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"{key}: expected an integer in 0 .. 2**32 - 1 ({SEED_MAX}), found {short_repr(seed)}")


def check_positive(obj, names: list[str], prefix: str = "env") -> None:
    """Raise :class:`ConfigError` for the first of ``names`` that is not > 0."""
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{prefix}.{name}: expected a value > 0, found {value}")


# ----------------------------------------------------------------------------------------- schema


def _type_name(tp) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is list:
        (arg,) = get_args(tp) or (Any,)
        plural = {int: "integers", float: "numbers", str: "strings", bool: "true or false values"}
        return f"a list of {plural.get(arg, _type_name(arg))}"
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _coerce(tp, value, where: str):
    """Check ``value`` against type ``tp``; return it converted (int -> float where a float is wanted)."""
    origin = get_origin(tp)
    if origin is Literal:
        if value in get_args(tp):
            return value
    elif origin in (typing.Union, types.UnionType):
        for arg in get_args(tp):
            try:
                return _coerce(arg, value, where)
            except ConfigError:
                continue
    elif origin is list:
        (arg,) = get_args(tp) or (Any,)
        if isinstance(value, (list, tuple)):
            return [_coerce(arg, v, f"{where}[{i}]") for i, v in enumerate(value)]
    elif tp is Any:
        return value
    elif tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool) and _finite(value):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif dataclasses.is_dataclass(tp):
        if isinstance(value, dict):
            return value  # handled by from_dict
    raise ConfigError(f"{where}: expected {_type_name(tp)}, found {short_repr(value)}")


def _finite(value) -> bool:
    """A finite number that fits a float (an int of 400 digits does not)."""
    if isinstance(value, int):
        return abs(value) <= sys.float_info.max
    return math.isfinite(value)


@functools.lru_cache(maxsize=None)
def _type_hints(cls) -> dict:
    """``typing.get_type_hints`` of a config dataclass, resolved once a class (every config read asks
    for each of its sections'; callers only read it)."""
    return get_type_hints(cls)


def from_dict(cls, data: Any, doc: YamlDoc | None = None, key: tuple = ()):
    """Build dataclass ``cls`` from a mapping, checking every key and type."""

    def where(k: tuple) -> str:
        if doc is not None:
            return doc.where(k)
        return format_key(k) or "config"

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where(key)}: expected a mapping, found {short_repr(data)}")
    hints = _type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in names:
            raise ConfigError(f"{where(key + (k,))}: unknown key {k!r}; expected one of: {', '.join(sorted(names))}")
    kwargs = {}
    for name, value in data.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, value, doc, key + (name,))
        else:
            kwargs[name] = _coerce(tp, value, where(key + (name,)))
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if doc is None:
            raise
        text = str(exc)
        for name in kwargs:  # a check of one key ("seed: ...", "env.profile: ...") gets its file and line
            dotted = format_key(key + (name,))
            if text.startswith(dotted + ": "):
                raise ConfigError(f"{doc.where(key + (name,))}: {text[len(dotted) + 2:]}") from None
        raise ConfigError(f"{doc.source}: {text}") from None


def to_dict(cfg) -> dict:
    """Plain dict of a (nested) dataclass config, for YAML / JSON."""
    return dataclasses.asdict(cfg)


def flat_dict(data: dict, prefix: str = "") -> dict:
    """A nested config dict (:func:`to_dict`) as {"section.key": value}, the form overrides name keys in."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(flat_dict(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def differing_keys(cfg, ref, ignore_seed: bool = True) -> list[str]:
    """The dotted keys (:func:`flat_dict`) whose values differ between configs ``cfg`` and ``ref``,
    sorted; their seeds aside unless ``ignore_seed`` is false (runs of one config, seeds apart)."""
    if ignore_seed:
        cfg, ref = dataclasses.replace(cfg, seed=0), dataclasses.replace(ref, seed=0)
    a, b = flat_dict(to_dict(cfg)), flat_dict(to_dict(ref))
    return sorted(k for k in {*a, *b} if a.get(k) != b.get(k))


def apply_overrides(cfg, overrides: list[str]):
    """Return a copy of ``cfg`` with dotted ``key=value`` overrides applied (values parsed as YAML)."""
    data = to_dict(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value, e.g. ttd.lmbda=0.5")
        dotted, raw = item.split("=", 1)
        parts = dotted.strip().split(".")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except Exception:  # not YAML (or YAML no Python value fits): take the text as it is
            value = raw
        node, tp = data, type(cfg)
        for i, part in enumerate(parts):
            hints = _type_hints(tp) if dataclasses.is_dataclass(tp) else {}
            if part not in hints or not isinstance(node, dict):
                here = ".".join(parts[: i + 1])
                choices = ", ".join(sorted(hints)) if hints else "(none)"
                raise ConfigError(f"override {item!r}: unknown key {here!r}; expected one of: {choices}")
            if i == len(parts) - 1:
                if dataclasses.is_dataclass(hints[part]):
                    raise ConfigError(f"override {item!r}: {dotted} is a section; set one of its keys")
                _coerce(hints[part], value, f"override {dotted}")
                node[part] = value
            else:
                node, tp = node[part], hints[part]
    return from_dict(type(cfg), data)


# ----------------------------------------------------------------------------------------- files


def _config_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    # installed: torch_garl/configs (the wheel maps configs/ there); source checkout: <repo>/configs
    return [d for d in (here / "configs", here.parent / "configs") if d.is_dir()]


OTHER_CONFIGS = {
    "som": "the SOM's config (torch_garl.perception.som.SomConfig; torch-garl som train --config som)",
    "fuzzy": "the fuzzy controller's rules (torch_garl.rules.advice.load_fuzzy_config; a run config's advice.fuzzy)",
}
"""The shipped config files that are not run configs (:class:`RunConfig`), with what each is."""


def available_configs() -> list[str]:
    """Names of the configs shipped with torch_garl (run configs and the others of :data:`OTHER_CONFIGS`)."""
    return sorted({p.stem for d in _config_dirs() for p in d.glob("*.yaml")})


def run_configs() -> list[str]:
    """Names of the shipped run configs (``ttd``, ``ga_rl``, ...): what ``train --config`` and ``compare``
    take by name."""
    return [n for n in available_configs() if n not in OTHER_CONFIGS]


def _shipped(path: Path) -> bool:
    return any(path.resolve().parent == d.resolve() for d in _config_dirs())


def config_path(name_or_path: str | Path) -> Path:
    """Resolve a config name (``ttd``) or path (``configs/ttd.yaml``)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for d in _config_dirs():
        for cand in (d / p.name, d / f"{p.name}.yaml", d / f"{p.stem}.yaml"):
            if cand.exists() and p.suffix in ("", ".yaml", ".yml"):
                return cand
    others = ", ".join(f"{n} ({OTHER_CONFIGS[n].split(' (')[0]})" for n in available_configs() if n in OTHER_CONFIGS)
    raise ConfigError(f"{name_or_path}: config file not found; shipped configs: {', '.join(run_configs())} (run "
                      f"configs)" + (f"; also {others}" if others else ""))


def mapper_config_path(name_or_path: str | Path) -> Path:
    """Resolve a state mapper's SOM config: a path, or the name of one shipped in ``configs/mappers/``
    (``general``, ``paper880``, ...)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for d in _config_dirs():
        cand = d / "mappers" / f"{p.stem}.yaml"
        if p.suffix in ("", ".yaml", ".yml") and cand.exists():
            return cand
    shipped = sorted({c.stem for d in _config_dirs() for c in (d / "mappers").glob("*.yaml")})
    raise ConfigError(f"{name_or_path}: mapper config not found; shipped mappers: {', '.join(shipped)}")


def load_config(cls, path: str | Path, overrides: list[str] = ()):
    """Read YAML file ``path`` into dataclass ``cls``, then apply ``overrides``. An empty file (or one
    of comments only) is refused: it would silently stand for every default."""
    resolved = config_path(path)
    if cls is RunConfig and resolved.stem in OTHER_CONFIGS and _shipped(resolved):
        raise ConfigError(f"{resolved}: {OTHER_CONFIGS[resolved.stem]}, not a run config; shipped run configs: "
                          f"{', '.join(run_configs())}")
    doc = read_yaml(resolved, ConfigError)
    if doc.data is None:
        first = dataclasses.fields(cls)[0]
        example = f"{first.name}: {getattr(cls(), first.name)}"
        raise ConfigError(f"{resolved}: the config file is empty (no keys); expected a mapping of settings, "
                          f"e.g. {example!r}")
    cfg = from_dict(cls, doc.data, doc)
    return apply_overrides(cfg, list(overrides)) if overrides else cfg


# ----------------------------------------------------------------------------------------- learners


@dataclass(frozen=True)
class LearnerInfo:
    """What the schema knows of a learner (no torch): its name in a config's ``learner:`` key, the name
    tables give it, the config sections it never reads, and whether it sees the world through the state
    mapper. Its loop (a class) registers in :mod:`torch_garl.learners` under the same name, and its
    shipped config is ``configs/NAME.yaml``."""

    name: str  # the config's ``learner:`` value, a run's ``learner`` in its summary
    display: str  # what reports and tables call it
    unread: tuple[str, ...] = ()  # sections of RunConfig it never reads: a run is the same whatever they hold
    mapper: bool = True  # it learns over the state mapper's states (False: raw sonar, no mapper)
    batched: bool = False  # the new runs of one config go as one batched env (learners/batch.py), not one by one


LEARNERS: dict[str, LearnerInfo] = {info.name: info for info in (
    LearnerInfo("ttd", "TTD", unread=("ga", "dqn"), batched=True),
    LearnerInfo("ga_rl", "GA + RL", unread=("boltzmann", "dqn"), batched=True),
    LearnerInfo("dqn", "DQN", unread=("ga", "boltzmann"), mapper=False, batched=True),
)}
"""The registered learners by name, in the order reports list them. A new learner is a row here and
its class in :data:`torch_garl.learners.LEARNER_CLASSES`."""


def learner_names() -> tuple[str, ...]:
    """The names of the registered learners (:data:`LEARNERS`), in order: ``('ttd', 'ga_rl', 'dqn')``."""
    return tuple(LEARNERS)


def learner_info(name: str) -> LearnerInfo:
    """The registered learner ``name``; a :class:`ConfigError` naming the registered ones if there is none."""
    try:
        return LEARNERS[name]
    except (KeyError, TypeError):
        raise ConfigError(_unknown_learner(name)) from None


def _unknown_learner(name) -> str:
    return (f"learner: expected one of {', '.join(repr(n) for n in LEARNERS)} (the registered learners), "
            f"found {short_repr(name)}")


@dataclass
class RunConfig:
    """Everything a learning run needs; ``configs/ttd.yaml`` and ``configs/ga_rl.yaml`` hold values."""

    learner: str = "ttd"  # which learning loop
    seed: int = 0  # seeds everything: torch, numpy, the env, the policy, the GA
    committee: int = 1  # ours (issue 30): K > 1 makes the run a committee: K runs of this config (TTD or GA + RL) with
    # seeds K * seed .. K * seed + K - 1, batched (OUT/members/seed-N), and as its policy their majority vote
    # (torch_garl/learners/committee.py); 1: one run
    som: str = "default"  # state mapper: a shipped SOM ("default": the paper's; "general") or a path to a SOM file
    env: EnvConfig = field(default_factory=EnvConfig)
    ttd: TTDConfig = field(default_factory=TTDConfig)
    boltzmann: BoltzmannConfig = field(default_factory=BoltzmannConfig)
    ga: GAConfig = field(default_factory=GAConfig)
    convergence: ConvergenceConfig = field(default_factory=ConvergenceConfig)
    advice: AdviceConfig = field(default_factory=AdviceConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    test: TestConfig = field(default_factory=TestConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.learner, str) or self.learner not in LEARNERS:
            raise ConfigError(_unknown_learner(self.learner))
        check_seed(self.seed)
        if isinstance(self.committee, bool) or not isinstance(self.committee, int) or self.committee < 1:
            raise ConfigError(f"committee: expected a number of member runs >= 1 (1: one run), found "
                              f"{short_repr(self.committee)}")
        if self.committee > 1:
            if not LEARNERS[self.learner].mapper:
                raise ConfigError(f"committee: a committee votes tabular greedy policies (learner: ttd or ga_rl), "
                                  f"found learner {self.learner}")
            check_seed(self.committee * self.seed + self.committee - 1,
                       key=f"seed: the last member's seed ({self.committee} x seed + {self.committee - 1})")
        if self.convergence.confirm_steps and self.learner != "ga_rl":
            raise ConfigError(f"convergence.confirm_steps: GA + RL's greedy runs only (learner: ga_rl), found learner "
                              f"{self.learner}")

# ----------------------------------------------------------------------------------------- description


def field_comments(cls) -> dict[str, str]:
    """The one-line comment of each field of dataclass ``cls``, read from its source (``name: type =
    default  # comment``, continued by comment-only lines below it); {} where the source is missing."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    comments: dict[str, str] = {}
    last = None
    for line in lines:
        m = re.match(r"\s+(\w+)\s*:[^#]*?(?:#\s?(.*))?$", line)
        if m and m.group(1) in names:
            last = m.group(1)
            comments[last] = (m.group(2) or "").strip()
            continue
        m = re.match(r"\s+#\s?(.*)$", line)
        if m and last is not None:
            comments[last] = f"{comments[last]} {m.group(1).strip()}".strip()
        else:
            last = None
    return comments


def describe_config(cfg) -> list[tuple[str, Any, Any, str]]:
    """Rows ``(dotted key, value, default, comment)`` of the (nested) dataclass config ``cfg``, in
    field order; a section gives one row (key, None, None, its docstring's first line) before its keys."""
    rows: list[tuple[str, Any, Any, str]] = []

    def walk(obj, prefix: str) -> None:
        cls = type(obj)
        default = cls()
        comments = field_comments(cls)
        for f in dataclasses.fields(cls):
            value = getattr(obj, f.name)
            key = f"{prefix}{f.name}"
            if dataclasses.is_dataclass(value):
                doc = (type(value).__doc__ or "").strip().splitlines()
                rows.append((key, None, None, doc[0] if doc else ""))
                walk(value, key + ".")
            else:
                rows.append((key, value, getattr(default, f.name), comments.get(f.name, "")))

    walk(cfg, "")
    return rows
