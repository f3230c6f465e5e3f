"""The paper's meta-test protocol: per task, explore with z from the prior, fix z, run episodes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_pearl.tasks import check_task_protocol

if TYPE_CHECKING:
    from sb3_pearl.pearl.pearl import PEARL


def evaluate_meta(
    model: PEARL,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 200,
    n_eval_episodes: int = 1,
    posterior: str = "mean",
    deterministic: bool = True,
    seed: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Meta-test ``model`` on each task: ``adapt`` from ``n_explore_steps`` steps, then evaluate.

    The policy's z is restored afterwards, so evaluation during training leaves no trace.

    :param model: a trained PEARL model.
    :param env: one env (or a VecEnv of one) with the task protocol and the model's spaces.
    :param tasks: the tasks to evaluate, e.g. ``model.test_tasks``.
    :param n_explore_steps: exploration steps with z from the prior before z is fixed.
    :param n_eval_episodes: episodes per task with the adapted z.
    :param posterior: ``"mean"`` (the paper's mean of per-transition means) or ``"product"``.
    :param deterministic: act with the policy's mean during the evaluation episodes.
    :param seed: if given, task ``i`` is explored and evaluated with seed ``seed + i``.
    :return: ``(returns, lengths)``, each of shape ``[len(tasks), n_eval_episodes]``.
    """
    saved_z = model.policy.z.clone()
    try:
        return adapt_and_evaluate(
            model, env, tasks, n_explore_steps, n_eval_episodes, deterministic, seed, posterior=posterior
        )
    finally:
        model.policy.set_z(saved_z)


def adapt_and_evaluate(
    model: Any,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int,
    n_eval_episodes: int,
    deterministic: bool,
    seed: int | None,
    **adapt_kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """The meta-test loop of any model with ``adapt(env, n_steps, seed, **adapt_kwargs)`` (PEARL, MAML-PPO).

    Per task: set it, adapt from ``n_explore_steps`` steps, then ``n_eval_episodes`` episodes with SB3's
    ``evaluate_policy`` (task ``i`` explored and evaluated with seed ``seed + i`` if ``seed`` is given).
    The caller saves and restores whatever adaptation state the model keeps.
    """
    if n_eval_episodes < 1:
        raise ValueError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}.")
    if isinstance(env, VecEnv):
        vec_env = env
    else:
        # Monitor records the true episode returns, as SB3's evaluate_policy expects.
        vec_env = DummyVecEnv([lambda: env if isinstance(env, Monitor) else Monitor(env)])
    if vec_env.num_envs != 1:
        raise ValueError(f"The meta-test needs a single env, got a VecEnv of {vec_env.num_envs}.")
    check_task_protocol(vec_env)
    returns = np.zeros((len(tasks), n_eval_episodes))
    lengths = np.zeros((len(tasks), n_eval_episodes), dtype=np.int64)
    for index, task in enumerate(tasks):
        vec_env.env_method("set_task", task)
        task_seed = None if seed is None else seed + index
        model.adapt(vec_env, n_steps=n_explore_steps, seed=task_seed, **adapt_kwargs)
        if task_seed is not None:
            vec_env.seed(task_seed)
        episode_returns, episode_lengths = evaluate_policy(
            model,
            vec_env,
            n_eval_episodes=n_eval_episodes,
            deterministic=deterministic,
            return_episode_rewards=True,
        )
        returns[index], lengths[index] = episode_returns, episode_lengths
    return returns, lengths
