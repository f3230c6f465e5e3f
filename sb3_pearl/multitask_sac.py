"""SAC on PEARL's meta-training tasks, told the task (``oracle_sac``) or not (``blind_sac``).

One SB3 SAC is trained on a multi-task env whose every episode runs one of PEARL's meta-training tasks
(same ``n_train_tasks`` and ``task_seed``, so the same tasks). The oracle's observation carries the
task's encoding (:class:`~sb3_pearl.task_wrappers.TaskEncodingWrapper`): it is the upper line of the
paper's Fig. 2, what a policy reaches when task inference is perfect. The task-blind SAC sees the bare
observation: the best single policy for the whole task distribution, the line meta-RL must beat by
adapting. Both are evaluated every ``eval_freq`` environment steps on PEARL's meta-test tasks with the
meta-test protocol minus the exploration: one deterministic episode per task from the start state of
seed ``EVAL_SEED + i``. ``evaluations.npz`` has :class:`~sb3_pearl.callbacks.EvaluationLog`'s layout,
on the same environment-step axis as PEARL's.

Checkpoints (model, replay buffer, random states) are taken at the first episode end after every
``save_freq`` steps; a resumed run continues from there (not step-for-step identical to an uninterrupted
run: SB3 resets the env when learning restarts).
"""

from __future__ import annotations

import functools
import pathlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.callbacks import PeriodicEvalCallback
from sb3_pearl.checkpoints import CHECKPOINT_DIR, StepCheckpointCallback
from sb3_pearl.run_training import train_in_run_folder
from sb3_pearl.safe_storage import restore_from_zip
from sb3_pearl.task_wrappers import TaskEncodingWrapper, TaskSetWrapper
from sb3_pearl.tasks import check_task_protocol, derive_task_seeds

MULTITASK_ALGORITHMS = ("oracle_sac", "blind_sac")
# The runner's own keys, which select PEARL's task sets, with their defaults (PEARL's).
MULTITASK_DEFAULTS = {"n_train_tasks": 100, "n_test_tasks": 20, "task_seed": 0}


def split_multitask(hyperparams: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(SAC's constructor arguments, the task-set keys with defaults filled in)``."""
    sac_kwargs = {key: value for key, value in hyperparams.items() if key not in MULTITASK_DEFAULTS}
    task_set = {**MULTITASK_DEFAULTS, **{key: hyperparams[key] for key in MULTITASK_DEFAULTS if key in hyperparams}}
    return sac_kwargs, task_set


def task_sets(make_env: Callable[[], gym.Env], task_set: dict[str, Any]) -> tuple[list, list]:
    """PEARL's meta-training and meta-test tasks for ``n_train_tasks``, ``n_test_tasks`` and ``task_seed``."""
    for key in MULTITASK_DEFAULTS:
        value = task_set[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "task_seed" else 1):
            raise ValueError(f"{key} must be an integer >= {0 if key == 'task_seed' else 1}, got {value!r}.")
    env = make_env()
    try:
        check_task_protocol(env)
        train_seed, test_seed = derive_task_seeds(task_set["task_seed"])
        train_tasks = list(env.unwrapped.sample_tasks(task_set["n_train_tasks"], train_seed))
        test_tasks = list(env.unwrapped.sample_tasks(task_set["n_test_tasks"], test_seed))
    finally:
        env.close()
    return train_tasks, test_tasks


def observed_env(env: gym.Env, observe_task: bool) -> gym.Env:
    """``env`` with the task encoding appended to its observations if ``observe_task``."""
    return TaskEncodingWrapper(env) if observe_task else env


def evaluate_on_tasks(model: SAC, eval_env: DummyVecEnv, tasks: list, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One deterministic episode per task, task ``i`` from ``reset(seed=seed + i)``; ``[n_tasks, 1]`` each."""
    returns = np.zeros((len(tasks), 1))
    lengths = np.zeros((len(tasks), 1), dtype=np.int64)
    for index, task in enumerate(tasks):
        eval_env.env_method("set_task", task)
        eval_env.seed(seed + index)
        episode_returns, episode_lengths = evaluate_policy(
            model, eval_env, n_eval_episodes=1, deterministic=True, return_episode_rewards=True
        )
        returns[index], lengths[index] = episode_returns, episode_lengths
    return returns, lengths


def train_multitask_sac(
    algo: str,
    make_env: Callable[[], gym.Env],
    hyperparams: dict[str, Any],
    n_timesteps: int,
    eval_freq: int,
    save_freq: int,
    seed: int,
    run_dir: pathlib.Path,
    device: str = "auto",
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
    resume: bool = False,
    eval_seed: int = 0,
) -> SAC:
    """Train ``oracle_sac`` or ``blind_sac`` in ``run_dir`` (or continue it from its checkpoint).

    :param hyperparams: SAC's constructor arguments plus ``n_train_tasks``, ``n_test_tasks`` and
        ``task_seed`` (PEARL's task sets).
    :param n_timesteps: environment steps in all (over all training tasks).
    :param eval_freq: environment steps between evaluations on the test tasks.
    :param save_freq: environment steps between checkpoints (0: none).
    """
    if algo not in MULTITASK_ALGORITHMS:
        raise ValueError(f"Unknown multi-task SAC {algo!r}; allowed: {', '.join(MULTITASK_ALGORITHMS)}.")
    observe_task = algo == "oracle_sac"
    sac_kwargs, task_set = split_multitask(hyperparams)
    train_tasks, test_tasks = task_sets(make_env, task_set)
    train_env = DummyVecEnv(
        [lambda: Monitor(observed_env(TaskSetWrapper(make_env(), train_tasks, seed), observe_task))]
    )
    eval_env = DummyVecEnv([lambda: Monitor(observed_env(make_env(), observe_task))])
    evaluation = PeriodicEvalCallback(
        functools.partial(evaluate_on_tasks, eval_env=eval_env, tasks=test_tasks, seed=eval_seed),
        eval_freq,
        str(run_dir),
        verbose=verbose,
    )
    model = train_in_run_folder(
        run_dir,
        make_model=lambda: SAC(env=train_env, seed=seed, device=device, verbose=verbose, **sac_kwargs),
        load_model=lambda path: restore_from_zip(
            SAC(env=train_env, seed=seed, device=device, verbose=verbose, **sac_kwargs), path
        ),
        evaluation=evaluation,
        make_saver=lambda rng_states, run_files: StepCheckpointCallback(
            run_dir / CHECKPOINT_DIR, save_freq, rng_states, run_files=run_files
        ),
        n_timesteps=n_timesteps,
        resume=resume,
        progress=progress,
        verbose=verbose,
        callbacks=callbacks,
    )
    train_env.close()
    eval_env.close()
    return model
