"""PEARL's meta-test (the paper's protocol): per task, explore with z from the prior, fix z, run episodes.

The tasks run side by side, one per sub-env of a VecEnv, through the shared loop
(:func:`sb3_pearl.common.evaluation.meta_test`); this module holds what PEARL does on a wave."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.common.evaluation import Scores, SuccessTracker, meta_test, success_key
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR

if TYPE_CHECKING:
    from sb3_pearl.pearl.pearl import PEARL


def evaluate_meta(
    model: PEARL,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 200,
    n_eval_episodes: int = 1,
    posterior: str = DEFAULT_POSTERIOR,
    deterministic: bool = True,
    seed: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Meta-test ``model`` on each task: adapt from ``n_explore_steps`` steps, then evaluate.

    The tasks run side by side, ``num_envs`` at a time: sub-env ``j`` of a wave takes one task, explores
    it with z from the prior (:meth:`sb3_pearl.PEARL.infer_z`), fixes z to that task's posterior and runs
    ``n_eval_episodes`` episodes with it, one policy forward per step for the whole wave. With ``seed``,
    task ``i`` is explored and evaluated with seed ``seed + i`` (its env resets and its own noise
    generator), so the returns do not depend on how many envs the VecEnv has. The policy's z is untouched.

    :param model: a trained PEARL model.
    :param env: an env, or a VecEnv of any width, with the task protocol and the model's spaces.
    :param tasks: the tasks to evaluate, e.g. ``model.test_tasks``.
    :param n_explore_steps: exploration steps with z from the prior before z is fixed.
    :param n_eval_episodes: episodes per task with the adapted z.
    :param posterior: ``"mean"`` (the paper's mean of per-transition means), ``"product"``, ``"sample"`` or
        ``"online"`` (:meth:`sb3_pearl.PEARL.infer_z_estimates`).
    :param deterministic: act with the policy's mean during the evaluation episodes.
    :param seed: if given, task ``i`` is explored and evaluated with seed ``seed + i``.
    :return: ``(returns, lengths)``, each of shape ``[len(tasks), n_eval_episodes]``.
    """
    by_estimate = evaluate_meta_estimates(
        model, env, tasks, (posterior,), n_explore_steps, n_eval_episodes, deterministic, seed
    )
    return by_estimate[posterior]


def evaluate_meta_estimates(
    model: PEARL,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    estimates: Sequence[str],
    n_explore_steps: int = 200,
    n_eval_episodes: int = 1,
    deterministic: bool = True,
    seed: int | None = None,
) -> Scores:
    """:func:`evaluate_meta` with several meta-test z estimates, ``{estimate: (returns, lengths)}``.

    The estimates that read z from the same prior-z exploration share it
    (:meth:`sb3_pearl.PEARL.infer_z_estimates`); each estimate's evaluation episodes start from the same
    seeded states, so the estimates are compared on the same exploration data and the same episodes.
    """

    def evaluate_wave(vec_env: VecEnv, wave_seed: int | None) -> Scores:
        scores: Scores = {}
        for estimate, z in model.infer_z_estimates(vec_env, n_explore_steps, estimates, wave_seed).items():
            tracker = SuccessTracker(vec_env.num_envs, n_eval_episodes)
            returns, lengths = run_episodes(model, vec_env, z, n_eval_episodes, deterministic, wave_seed, tracker)
            scores[estimate] = (returns, lengths)
            if (successes := tracker.result()) is not None:
                scores[success_key(estimate)] = (successes, lengths)
        return scores

    return meta_test(env, tasks, evaluate_wave, n_eval_episodes, seed)


def run_episodes(
    model: PEARL,
    vec_env: VecEnv,
    z: th.Tensor,
    n_episodes: int,
    deterministic: bool,
    seed: int | None,
    successes: SuccessTracker | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``n_episodes`` episodes in every sub-env ``j`` with task variable ``z[j]``, all stepped together.

    With ``seed`` the envs are reset with ``seed + j`` (as ``evaluate_policy`` after ``env.seed``) and a
    stochastic policy draws sub-env ``j``'s noise from a generator seeded ``seed + j``. A sub-env that has
    its episodes keeps stepping until all have, as in SB3's ``evaluate_policy``; those steps are not
    counted. Returns are the Monitor's (``info["episode"]``) where a sub-env has one, else the summed rewards.
    ``successes``, if given, takes every counted step's ``info`` (the episodes' successes, where the env
    reports them).

    :return: ``(returns, lengths)``, each ``[num_envs, n_episodes]``.
    """
    n_envs = vec_env.num_envs
    returns = np.zeros((n_envs, n_episodes))
    lengths = np.zeros((n_envs, n_episodes), dtype=np.int64)
    done_episodes = np.zeros(n_envs, dtype=np.int64)
    running_returns = np.zeros(n_envs)
    running_lengths = np.zeros(n_envs, dtype=np.int64)
    generators = model.env_generators(n_envs, seed)
    if seed is not None:
        vec_env.seed(seed)
    model.policy.set_training_mode(False)
    obs = vec_env.reset()
    while (done_episodes < n_episodes).any():
        with th.no_grad():
            obs_tensor = model.policy.flatten_obs(th.as_tensor(obs, device=model.device))
            scaled_action = model.act(obs_tensor, z, deterministic, generators)
        obs, rewards, dones, infos = vec_env.step(model.policy.unscale_action(scaled_action.cpu().numpy()))
        running_returns += rewards
        running_lengths += 1
        if successes is not None:
            for index in np.flatnonzero(done_episodes < n_episodes):
                successes.step(index, infos[index], bool(dones[index]))
        for index in np.flatnonzero(dones):
            episode = done_episodes[index]
            if episode < n_episodes:
                monitor = infos[index].get("episode")
                returns[index, episode] = monitor["r"] if monitor is not None else running_returns[index]
                lengths[index, episode] = monitor["l"] if monitor is not None else running_lengths[index]
                done_episodes[index] += 1
            running_returns[index], running_lengths[index] = 0.0, 0
    return returns, lengths
