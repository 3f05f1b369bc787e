"""Putting the env together: the one module that knows the env, the SOM and the advice blocks at once.

:func:`make_env` is the user's one-line constructor; :func:`make_learner_env` and
:func:`make_advice_blocks` build a run's env from its config; :func:`build_default_som` rebuilds
the SOM shipped with torch_garl from data the env collects.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import torch
from torchrl.envs import Compose, TransformedEnv

from ..config import EnvConfig, RunConfig
from ..rules.advice import load_advice_block, load_fuzzy_config, make_advice
from ..rules.env import AdviceFn, Nomad200Env, ShapedReward, env_config
from .datasets import collect_sonar
from .som import SomConfig, SonarToState, TwoLayerSOM, check_env_match, load_som, save_som

__all__ = ["make_env", "make_learner_env", "make_advice_blocks", "build_default_som"]


def make_env(world: str | None = None, batch_size: Sequence[int] = (), profile: str | None = None, seed: int = 0,
             som="default", advice: Sequence[AdviceFn] = (), config: EnvConfig | None = None, **overrides):
    """The env in one line: a :class:`~torch_garl.rules.env.Nomad200Env` with the SOM's ``state`` on it.

    The env is wrapped in ``TransformedEnv(env, SonarToState(som))`` and gains the observation
    ``state`` (the RL state, 0 .. n_states - 1); with ``som=None`` it is the bare ``Nomad200Env``.
    ``make_env()`` is ``make_env("training", batch_size=(), profile="noisy", seed=0)``.

    Args:
        world (str or Path, optional): a world name (``torch-garl worlds``), a world YAML file, or a list
            or folder of them (a world set). Defaults to ``config``'s world, else ``"training"``.
        batch_size (sequence of int, optional): ``()`` for one robot or ``(B,)``. Defaults to ``()``.
        profile (str, optional): the sonar, ``"ideal"`` or ``"noisy"``. Defaults to ``config``'s, else
            :data:`~torch_garl.sim.nomad.DEFAULT_PROFILE` (``"noisy"``, as in the configs and commands).
        seed (int, optional): seeds the env's private generator. Defaults to ``0``.
        som (str, Path, TwoLayerSOM or None, optional): ``"default"`` (the SOM shipped with
            torch_garl), another shipped name (``"general"``), a SOM file, a ``TwoLayerSOM``, or
            ``None`` for the bare env. Defaults to ``"default"``.
        advice (sequence of AdviceFn, optional): advice blocks; each adds one action to A*. Defaults
            to none.
        config (EnvConfig, optional): the env's config; ``world`` and ``profile``, when given, replace
            its own. Defaults to ``EnvConfig()``.

    Keyword Args:
        **overrides: further :class:`~torch_garl.config.EnvConfig` fields (e.g. ``failure_k=5``), each
            replacing the config's.

    Examples:
        >>> from torch_garl import make_env
        >>> env = make_env("training", batch_size=(3,), seed=1)
        >>> td = env.reset()
        >>> td["state"].shape, td["sonar"].shape
        (torch.Size([3]), torch.Size([3, 16]))
        >>> bare = make_env(som=None, failure_k=5)  # the bare Nomad200Env: no state
        >>> type(bare).__name__, "state" in bare.reset().keys(), bare.config.failure_k
        ('Nomad200Env', False, 5)
    """
    cfg = env_config(world, profile, config, **overrides)
    mapper = None if som is None else load_som(som)
    _check_mapper(mapper, cfg)
    env = Nomad200Env(cfg, batch_size=batch_size, seed=seed, advice=advice)
    if mapper is None:
        return env
    return TransformedEnv(env, SonarToState(mapper))


def _check_mapper(mapper, env_cfg: EnvConfig) -> None:
    """Refuse an env config that ``mapper`` (a :class:`TwoLayerSOM`, another mapper or None) would misread."""
    if isinstance(getattr(mapper, "config", None), SomConfig):
        check_env_match(mapper.config, env_cfg)


def make_advice_blocks(cfg: RunConfig) -> list:
    """The run's advice blocks, in A* order: alpha x theta_fuzzy for each of ``advice.alphas``, then
    the blocks named by import path in ``advice.blocks``."""
    blocks = make_advice(tuple(cfg.advice.alphas), load_fuzzy_config(cfg.advice.fuzzy or None)) if cfg.advice.alphas else []
    return blocks + [load_advice_block(spec) for spec in cfg.advice.blocks]


def make_learner_env(cfg: RunConfig, som, advice: list, batch_size=(), seed_offset: int = 0,
                     world: str | list[str] | None = None, shaped: bool = True,
                     seeds: Sequence[int] | None = None) -> TransformedEnv:
    """The run's env: ``Nomad200Env`` (+ advice actions) with the SOM transform adding ``state`` (and, with
    ``env.reward_shaping`` or ``env.front_shaping`` and ``shaped``, :class:`~torch_garl.rules.env.ShapedReward` after it; a test
    env passes ``shaped=False``: tests score the paper's r). With ``seeds`` (one a robot of ``batch_size``),
    each robot is the robot of a one-robot env of its seed: its own generator, the float64 sonar cast and
    its state mapped as alone (the seeds of a study in one batch); with G ``seeds`` for B robots (G
    dividing B), each group of B/G robots is the batch of a B/G-robot env of its seed, its states mapped
    as that env maps them (the GA generations of several runs in one batch)."""
    env_cfg = cfg.env if world is None else dataclasses.replace(cfg.env, world=world)
    _check_mapper(som, env_cfg)
    env = Nomad200Env(env_cfg, batch_size=batch_size, seed=cfg.seed + seed_offset, advice=advice,
                      seeds=None if seeds is None else [s + seed_offset for s in seeds])
    group = None if seeds is None else env.group_size
    state = SonarToState(som, alone=group == 1, group=group if group != 1 else None)
    if shaped and (env_cfg.reward_shaping > 0 or env_cfg.front_shaping > 0):  # ours: the learners' reward graded in the band
        graded = ShapedReward(env_cfg.reward_shaping, env_cfg.shaping_target, env_cfg.d_right_min, env_cfg.d_right_max,
                              env_cfg.front_shaping, env_cfg.front_clearance, env_cfg.d_front_min)
        return TransformedEnv(env, Compose(state, graded))
    return TransformedEnv(env, state)


def build_default_som(out: str | Path | None = None, steps: int = 20000, seed: int = 0,
                      config: SomConfig | None = None) -> TwoLayerSOM:
    """Collect ``steps`` readings in the training world (the scripted wall follower with bursts of
    random actions, noisy profile; :func:`~torch_garl.perception.datasets.collect_sonar` defaults) and train a SOM
    of ``config`` (default: the paper's two layers, the shipped ``default``; ``configs/mappers/general.yaml``
    gives the shipped ``general``) on them, its seed ``seed``; deterministic in ``seed``."""
    sonar, _ = collect_sonar("training", steps, robots=16, profile="noisy", seed=seed)
    config = SomConfig(seed=seed) if config is None else dataclasses.replace(config, seed=seed)
    som = TwoLayerSOM(config).fit(torch.as_tensor(sonar))
    if out is not None:
        save_som(som, out, meta={"data": f"collect_sonar('training', {steps}, robots=16, profile='noisy', "
                                         f"seed={seed})"})
    return som
