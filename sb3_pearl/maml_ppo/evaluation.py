"""MAML-PPO's meta-test: the inner step on each test task's exploration steps, then episodes with theta',
through the shared meta-test loop; and its callback for meta-tests during training."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.common.callbacks import MetaTestCallback
from sb3_pearl.common.evaluation import POLICY, Scores, score_on_tasks
from sb3_pearl.maml_ppo.maml_ppo import MAMLPPO


def evaluate_maml(
    model: MAMLPPO,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 200,
    seed: int | None = None,
    n_eval_episodes: int = 1,
    deterministic: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Meta-test ``model`` on each task: :meth:`MAMLPPO.adapt` from ``n_explore_steps`` steps, then evaluate.

    The model's adaptation state is restored afterwards (during training: theta), so evaluation leaves no
    trace; with a ``seed`` it does not touch the global random state either.

    :param model: a MAML-PPO model.
    :param env: one env (or a VecEnv of one) with the task protocol and the model's spaces.
    :param tasks: the tasks to evaluate, e.g. ``model.test_tasks``.
    :param n_explore_steps: steps with theta before the inner step.
    :param seed: if given, task ``i`` is explored and evaluated with seed ``seed + i``.
    :param n_eval_episodes: episodes per task with theta'.
    :param deterministic: act with the Gaussian's mean in the evaluation episodes.
    :return: ``(returns, lengths)``, each of shape ``[len(tasks), n_eval_episodes]``.
    """
    return score_maml(model, env, tasks, n_explore_steps, seed, n_eval_episodes, deterministic)[POLICY]


def score_maml(
    model: MAMLPPO,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 200,
    seed: int | None = None,
    n_eval_episodes: int = 1,
    deterministic: bool = True,
) -> Scores:
    """:func:`evaluate_maml` as :data:`~sb3_pearl.common.evaluation.Scores`: ``POLICY``'s returns and
    lengths and, where the env reports success, the episodes' successes."""
    saved = model._adapted_parameters
    try:
        return score_on_tasks(model, env, tasks, n_explore_steps, n_eval_episodes, deterministic, seed)
    finally:
        model._adapted_parameters = saved


class MAMLEvalCallback(MetaTestCallback):
    """Run :func:`evaluate_maml` every ``eval_freq`` meta-iterations and record the results.

    :class:`~sb3_pearl.common.callbacks.MetaTestCallback` with MAML's adaptation (the inner step on the
    exploration steps) in place of PEARL's: the same ``evaluations.npz`` layout and logged keys.

    Its arguments are :class:`~sb3_pearl.common.callbacks.MetaTestCallback`'s (``eval_freq`` counts
    meta-iterations, ``n_explore_steps`` the steps with theta per task before the inner step, which needs
    at least one).
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if self.n_explore_steps < 1:
            raise ValueError(f"n_explore_steps must be >= 1 (the inner step's data), got {self.n_explore_steps}.")

    def score_tasks(self, tasks: list[Any]) -> Scores:
        return score_maml(
            self.model,
            self.eval_env,
            tasks,
            n_explore_steps=self.n_explore_steps,
            seed=self.seed,
            n_eval_episodes=self.n_eval_episodes,
        )
