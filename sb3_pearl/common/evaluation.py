"""The one meta-test loop: every algorithm's evaluation on a task set runs through :func:`meta_test`.

The loop owns what the protocol fixes for every method: the tasks go in waves of the VecEnv's width
(sub-env ``j`` of a wave takes one task), task ``i`` of the set is explored and evaluated with seed
``seed + i``, and the results land in ``[n_tasks, n_eval_episodes]`` arrays. What an algorithm does on a
wave (PEARL: explore with z from the prior and fix z to the posterior; MAML-PPO: an inner policy-gradient
step; RL2: one trial; the SAC baselines: nothing) is the ``evaluate_wave`` function it passes in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_pearl.common.tasks import check_task_protocol

# (returns, lengths) of one wave or of the whole task set, by the name of what was scored (PEARL scores
# several z estimates on the same exploration; the other algorithms score one thing, POLICY).
Scores = dict[str, tuple[np.ndarray, np.ndarray]]
EvaluateWave = Callable[[VecEnv, "int | None"], Scores]
POLICY = "policy"
# Where an env reports success (Meta-World's info["success"], SB3's info["is_success"]), a wave also
# scores each episode's success (1 if any of its steps succeeded, else 0) under success_key(name).
SUCCESS_INFO_KEYS = ("success", "is_success")
SUCCESS_SUFFIX = "/success"


def success_key(name: str) -> str:
    """The key of the episodes' successes of the score ``name`` in a :data:`Scores` dict."""
    return f"{name}{SUCCESS_SUFFIX}"


def step_success(info: dict[str, Any]) -> float | None:
    """1.0 or 0.0 if the step's ``info`` says whether the task succeeded, else None."""
    for key in SUCCESS_INFO_KEYS:
        if key in info:
            return float(bool(info[key]))
    return None


class SuccessTracker:
    """Per sub-env: whether the running episode has succeeded so far, and each finished episode's success.

    :param n_envs: sub-envs tracked.
    :param n_episodes: episodes recorded per sub-env (later ones are ignored).
    """

    def __init__(self, n_envs: int, n_episodes: int):
        self.successes = np.zeros((n_envs, n_episodes))
        self.running = np.zeros(n_envs)
        self.done_episodes = np.zeros(n_envs, dtype=np.int64)
        self.reported = False

    def step(self, index: int, info: dict[str, Any], done: bool) -> None:
        """Take sub-env ``index``'s step (its ``info``, and whether its episode ended there)."""
        success = step_success(info)
        if success is not None:
            self.reported = True
            self.running[index] = max(self.running[index], success)
        if done:
            episode = self.done_episodes[index]
            if episode < self.successes.shape[1]:
                self.successes[index, episode] = self.running[index]
                self.done_episodes[index] += 1
            self.running[index] = 0.0

    def result(self) -> np.ndarray | None:
        """``[n_envs, n_episodes]`` successes, or None if the env never reported any."""
        return self.successes if self.reported else None


def meta_test(
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    evaluate_wave: EvaluateWave,
    n_eval_episodes: int = 1,
    seed: int | None = None,
) -> Scores:
    """Evaluate on every task of ``tasks``, ``num_envs`` tasks at a time.

    :param env: an env (wrapped in a Monitor for true episode returns) or a VecEnv with the task protocol.
    :param tasks: the tasks, e.g. a model's ``test_tasks``.
    :param evaluate_wave: ``(vec_env, wave_seed) -> {name: (returns, lengths)}``, each ``[num_envs,
        n_eval_episodes]``; called once per wave after sub-env ``j`` was set to the wave's task ``j``. With a
        seed, sub-env ``j`` must use ``wave_seed + j`` (that is ``seed + i`` for task ``i``), so that the
        results do not depend on the width. Rows past the wave's last task are ignored.
    :param n_eval_episodes: evaluation episodes per task.
    :param seed: the seed of task 0, or None (unseeded).
    :return: ``{name: (returns, lengths)}``, each of shape ``[len(tasks), n_eval_episodes]``.
    """
    check_meta_test_settings(n_eval_episodes, tasks)
    vec_env = as_monitored_vec_env(env)
    check_task_protocol(vec_env)
    width = vec_env.num_envs
    results: Scores = {}
    for first in range(0, len(tasks), width):
        wave = tasks[first : first + width]
        for env_index, task in enumerate(wave):
            vec_env.env_method("set_task", task, indices=[env_index])
        wave_seed = None if seed is None else seed + first
        for name, (wave_returns, wave_lengths) in evaluate_wave(vec_env, wave_seed).items():
            returns, lengths = results.setdefault(
                name,
                (np.zeros((len(tasks), n_eval_episodes)), np.zeros((len(tasks), n_eval_episodes), dtype=np.int64)),
            )
            returns[first : first + len(wave)] = wave_returns[: len(wave)]
            lengths[first : first + len(wave)] = wave_lengths[: len(wave)]
    return results


def check_meta_test_settings(n_eval_episodes: int, tasks: Sequence[Any] | None) -> None:
    """Raise a ValueError unless there is at least one evaluation episode and (``tasks`` given) one task."""
    if n_eval_episodes < 1:
        raise ValueError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}.")
    if tasks is not None and len(tasks) == 0:
        raise ValueError("tasks is empty: a meta-test needs at least one task (e.g. model.test_tasks).")


def as_monitored_vec_env(env: gym.Env | VecEnv) -> VecEnv:
    """``env`` itself if it is a VecEnv, else a one-env VecEnv of it under a Monitor (true episode returns)."""
    if isinstance(env, VecEnv):
        return env
    return DummyVecEnv([lambda: env if isinstance(env, Monitor) else Monitor(env)])


def adapt_then_evaluate_policy(
    model: Any,
    n_explore_steps: int,
    n_eval_episodes: int,
    deterministic: bool,
    **adapt_kwargs: Any,
) -> EvaluateWave:
    """The wave of a one-env meta-test: ``model.adapt(env, n_steps, seed, **adapt_kwargs)`` from
    ``n_explore_steps`` steps (none if 0: a policy that does not adapt), then ``n_eval_episodes`` episodes
    with SB3's ``evaluate_policy`` from the wave's seed."""

    def evaluate_wave(vec_env: VecEnv, seed: int | None) -> Scores:
        if vec_env.num_envs != 1:
            raise ValueError(f"This meta-test needs a single env, got a VecEnv of {vec_env.num_envs}.")
        if n_explore_steps > 0:
            model.adapt(vec_env, n_steps=n_explore_steps, seed=seed, **adapt_kwargs)
        if seed is not None:
            vec_env.seed(seed)
        tracker = SuccessTracker(1, n_eval_episodes)
        returns, lengths = evaluate_policy(
            model,
            vec_env,
            n_eval_episodes=n_eval_episodes,
            deterministic=deterministic,
            return_episode_rewards=True,
            callback=lambda step, _: tracker.step(0, step["info"], bool(step["done"])),
        )
        lengths = np.array([lengths], dtype=np.int64)
        scores = {POLICY: (np.array([returns], dtype=float), lengths)}
        if (successes := tracker.result()) is not None:
            scores[success_key(POLICY)] = (successes, lengths)
        return scores

    return evaluate_wave


def score_on_tasks(
    model: Any,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 0,
    n_eval_episodes: int = 1,
    deterministic: bool = True,
    seed: int | None = None,
    **adapt_kwargs: Any,
) -> Scores:
    """:func:`evaluate_on_tasks` as :data:`Scores`: ``POLICY``'s returns and lengths, and (where the env
    reports success) ``success_key(POLICY)``'s episode successes."""
    wave = adapt_then_evaluate_policy(model, n_explore_steps, n_eval_episodes, deterministic, **adapt_kwargs)
    return meta_test(env, tasks, wave, n_eval_episodes, seed)


def evaluate_on_tasks(
    model: Any,
    env: gym.Env | VecEnv,
    tasks: Sequence[Any],
    n_explore_steps: int = 0,
    n_eval_episodes: int = 1,
    deterministic: bool = True,
    seed: int | None = None,
    **adapt_kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """The meta-test of a model with SB3's ``predict`` on one env: per task, adapt (if ``n_explore_steps``;
    the model's ``adapt(env, n_steps, seed, **adapt_kwargs)``), then ``n_eval_episodes`` episodes.

    MAML-PPO adapts; the task-blind and oracle SACs and SAC-200 do not (``n_explore_steps=0``). The caller
    saves and restores whatever adaptation state the model keeps.

    :return: ``(returns, lengths)``, each of shape ``[len(tasks), n_eval_episodes]``.
    """
    return score_on_tasks(model, env, tasks, n_explore_steps, n_eval_episodes, deterministic, seed, **adapt_kwargs)[
        POLICY
    ]
