"""A run's configuration as plain values: what ``config.yml`` stores and every trainer reads."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import envs  # noqa: F401  (registers SocialRL/*-v0)
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR

# Seed of the meta-test episodes (task i: EVAL_SEED + i), the same for every algorithm's meta-tests.
EVAL_SEED = 0
DEFAULT_EXPLORE_STEPS = 200  # the paper's meta-test exploration: 200 steps with z from the prior


@dataclasses.dataclass
class RunConfig:
    """Everything a run needs, as plain values (what ``config.yml`` stores under these names).

    :param algo: one of :data:`ALGORITHMS`.
    :param env_id: a registered gymnasium id whose env has the task protocol.
    :param seed: the run's seed.
    :param scale: ``"cpu"`` or ``"paper"``, the hyperparameter scale the values were resolved at.
    :param n_timesteps: PEARL: meta-training environment steps; SAC baselines: steps per test task.
    :param eval_freq: PEARL: iterations between meta-tests; ``sac``: steps between evaluations.
    :param save_freq: PEARL: iterations between checkpoints (0: none).
    :param hyperparams: the algorithm's constructor arguments, ``policy`` and ``policy_kwargs`` included.
    :param env_kwargs: keyword arguments of ``gym.make``.
    :param n_envs: PEARL: training envs, i.e. how many of an iteration's tasks collect side by side (one
        policy forward per step for all of them); 1 for every other algorithm. It changes the random
        streams, so it is part of what a run is.
    :param n_explore_steps: meta-test exploration steps with z from the prior.
    :param eval_posterior: the meta-test's z estimate: ``"product"`` (PEARL's posterior mean, the default),
        ``"mean"`` (the paper's), ``"sample"`` or ``"online"``, see :meth:`sb3_pearl.PEARL.infer_z_estimates`.
    :param eval_also: PEARL: further z estimates each meta-test also scores, on the same exploration and
        episodes (``evaluations.npz`` key ``task_returns_<estimate>``).
    :param device: torch device.
    :param frozen_encoder: PEARL: the run folder whose encoder this run copies and keeps frozen, or None.
    """

    algo: str
    env_id: str
    seed: int
    scale: str
    n_timesteps: int
    eval_freq: int
    save_freq: int
    hyperparams: dict[str, Any]
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    n_envs: int = 1
    n_explore_steps: int = DEFAULT_EXPLORE_STEPS
    eval_posterior: str = DEFAULT_POSTERIOR
    eval_also: list[str] = dataclasses.field(default_factory=list)
    device: str = "auto"
    frozen_encoder: str | None = None

    def make_env(self) -> gym.Env:
        """A fresh instance of the run's env."""
        return gym.make(self.env_id, **self.env_kwargs)

    def make_vec_env(self, n_envs: int) -> VecEnv:
        """``n_envs`` fresh instances of the run's env, each under a Monitor, in one DummyVecEnv (unseeded:
        the algorithm seeds it)."""
        return make_vec_env(self.env_id, n_envs=n_envs, env_kwargs=self.env_kwargs, vec_env_cls=DummyVecEnv)
