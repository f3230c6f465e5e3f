"""SAC on PEARL's meta-training tasks, told the task (``oracle_sac``) or not (``blind_sac``).

One SB3 SAC is trained on a multi-task env whose every episode runs one of PEARL's meta-training tasks
(same ``n_train_tasks`` and ``task_seed``, so the same tasks). The oracle's observation carries the
task's encoding (:class:`~sb3_pearl.common.task_wrappers.TaskEncodingWrapper`): it is the upper line of the
paper's Fig. 2, what a policy reaches when task inference is perfect. The task-blind SAC sees the bare
observation: the best single policy for the whole task distribution, the line meta-RL must beat by
adapting. Both are evaluated every ``eval_freq`` environment steps on PEARL's meta-test tasks with the
meta-test protocol minus the exploration: one deterministic episode per task from the start state of
seed ``EVAL_SEED + i``. ``evaluations.npz`` has :class:`~sb3_pearl.common.callbacks.EvaluationLog`'s layout,
on the same environment-step axis as PEARL's.

Checkpoints (model, replay buffer, random states) are taken at the first episode end after every
``save_freq`` steps; a resumed run continues from there (not step-for-step identical to an uninterrupted
run: SB3 resets the env when learning restarts).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.common.callbacks import PeriodicEvalCallback
from sb3_pearl.common.evaluation import score_on_tasks
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper, TaskSetWrapper
from sb3_pearl.common.tasks import check_task_protocol, sample_task_sets
from sb3_pearl_zoo.training_job import TrainingJob, train_sb3_model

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
        return sample_task_sets(env, task_set["n_train_tasks"], task_set["n_test_tasks"], task_set["task_seed"])
    finally:
        env.close()


def observed_env(env: gym.Env, observe_task: bool) -> gym.Env:
    """``env`` with the task encoding appended to its observations if ``observe_task``."""
    return TaskEncodingWrapper(env) if observe_task else env


def train_multitask_sac(job: TrainingJob) -> SAC:
    """Train ``oracle_sac`` or ``blind_sac`` in ``job.run_dir`` (or continue it from its checkpoint).

    ``job.kwargs`` are SAC's constructor arguments plus ``n_train_tasks``, ``n_test_tasks`` and
    ``task_seed`` (PEARL's task sets); ``n_timesteps`` counts environment steps over all training tasks,
    ``eval_freq`` and ``save_freq`` (0: none) environment steps between evaluations and checkpoints.
    """
    algo = job.config.algo
    if algo not in MULTITASK_ALGORITHMS:
        raise ValueError(f"Unknown multi-task SAC {algo!r}; allowed: {', '.join(MULTITASK_ALGORITHMS)}.")
    observe_task = algo == "oracle_sac"
    make_env = job.config.make_env
    sac_kwargs, task_set = split_multitask(job.kwargs)
    train_tasks, test_tasks = task_sets(make_env, task_set)
    train_env = DummyVecEnv(
        [lambda: Monitor(observed_env(TaskSetWrapper(make_env(), train_tasks, job.config.seed), observe_task))]
    )
    eval_env = DummyVecEnv([lambda: Monitor(observed_env(make_env(), observe_task))])
    evaluation = PeriodicEvalCallback(
        functools.partial(score_on_tasks, env=eval_env, tasks=test_tasks, seed=job.eval_seed),
        job.config.eval_freq,
        str(job.run_dir),
        verbose=job.verbose,
    )
    model = train_sb3_model(job, lambda: job.build(SAC, train_env, sac_kwargs), evaluation)
    train_env.close()
    eval_env.close()
    return model  # type: ignore[return-value]
