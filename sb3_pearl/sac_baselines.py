"""The paper's SAC baselines: one SB3 SAC per meta-test task, trained on that task alone.

- ``sac200``: 200 environment steps per task with many gradient steps per step, then one evaluation
  episode; the paper's "SAC 200", drawn as a level line next to the meta-training curves.
- ``sac``: a long budget per task with PEARL's gradient steps per environment step, evaluated every
  ``eval_freq`` steps; the paper's "SAC needs more than 100x the environment steps" figure.

The tasks are PEARL's meta-test tasks (same ``n_test_tasks`` and ``task_seed``), and
each evaluation episode starts from the state PEARL's meta-test uses (seed ``EVAL_SEED + task index``).
Every task writes ``tasks/task_<i>/result.npz`` when it is done; a resumed run skips those tasks and
restarts an interrupted one. When all tasks are done, ``evaluations.npz`` collects them in
:class:`~sb3_pearl.callbacks.MetaEvalCallback`'s layout (``timesteps`` are steps per task).
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.atomic_files import save_model, savez_atomically
from sb3_pearl.callbacks import EvaluationLog
from sb3_pearl.guards import NonFiniteGuardCallback
from sb3_pearl.run_logger import make_run_logger
from sb3_pearl.run_training import npz_is_complete
from sb3_pearl.tasks import check_task_protocol, derive_task_seeds

# Seed of the meta-test episodes (task i: EVAL_SEED + i), shared with PEARL's meta-tests in train.py.
EVAL_SEED = 0
# The runner's own keys, which select PEARL's meta-test tasks, with their defaults.
TASK_SET_DEFAULTS = {"n_test_tasks": 20, "task_seed": 0, "first_test_tasks": None}
RESULT_FILE = "result.npz"


def split_task_set(hyperparams: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(SAC's constructor arguments, the task-set keys)`` of a SAC baseline's hyperparameters."""
    sac_kwargs = {key: value for key, value in hyperparams.items() if key not in TASK_SET_DEFAULTS}
    task_set = {key: value for key, value in hyperparams.items() if key in TASK_SET_DEFAULTS}
    return sac_kwargs, task_set


def meta_test_tasks(make_env: Callable[[], gym.Env], task_set: dict[str, Any]) -> list:
    """PEARL's meta-test tasks for ``n_test_tasks`` and ``task_seed`` (they do not depend on the training
    tasks), or the first ``first_test_tasks`` of them if that is not None."""
    settings = {**TASK_SET_DEFAULTS, **task_set}
    env = make_env()
    try:
        check_task_protocol(env)
        tasks = list(env.unwrapped.sample_tasks(settings["n_test_tasks"], derive_task_seeds(settings["task_seed"])[1]))
    finally:
        env.close()
    first = settings["first_test_tasks"]
    if first is None:
        return tasks
    if int(first) != first or not 1 <= first <= len(tasks):
        raise ValueError(
            f"first_test_tasks must be null or an integer in [1, n_test_tasks={len(tasks)}], got {first!r}."
        )
    return tasks[: int(first)]


def task_vec_env(make_env: Callable[[], gym.Env], task: Any) -> DummyVecEnv:
    """A one-env VecEnv (with Monitor, for true episode returns) set to ``task``."""
    vec_env = DummyVecEnv([lambda: Monitor(make_env())])
    vec_env.env_method("set_task", task)
    return vec_env


def task_seed(seed: int, task_index: int) -> int:
    """The SAC seed of one task: independent streams per (run seed, task)."""
    return int(np.random.SeedSequence([seed, task_index]).generate_state(1)[0])


def train_on_task(
    algo: str,
    make_env: Callable[[], gym.Env],
    task: Any,
    task_index: int,
    sac_kwargs: dict[str, Any],
    n_timesteps: int,
    eval_freq: int,
    seed: int,
    task_dir: pathlib.Path,
    device: str,
    progress: bool,
    callbacks: list[BaseCallback],
) -> dict[str, np.ndarray]:
    """Train one SAC on one task; return its evaluations (``timesteps``, ``returns`` and ``lengths``)."""
    train_env = task_vec_env(make_env, task)
    eval_env = task_vec_env(make_env, task)
    model = SAC(env=train_env, seed=task_seed(seed, task_index), device=device, **sac_kwargs)
    model.set_logger(make_run_logger(task_dir, verbose=0))
    if algo == "sac200":
        model.learn(n_timesteps, callback=[NonFiniteGuardCallback(), *callbacks], progress_bar=progress)
        eval_env.seed(EVAL_SEED + task_index)
        returns, lengths = evaluate_policy(model, eval_env, n_eval_episodes=1, return_episode_rewards=True)
        result = {
            "timesteps": np.array([n_timesteps]),
            "returns": np.array([returns], dtype=float),
            "lengths": np.array([lengths], dtype=np.int64),
        }
    else:
        eval_env.seed(EVAL_SEED + task_index)
        evaluation = EvalCallback(eval_env, n_eval_episodes=1, eval_freq=eval_freq, log_path=str(task_dir), verbose=0)
        model.learn(n_timesteps, callback=[NonFiniteGuardCallback(), evaluation, *callbacks], progress_bar=progress)
        result = {
            "timesteps": np.asarray(evaluation.evaluations_timesteps),
            "returns": np.asarray(evaluation.evaluations_results, dtype=float),
            "lengths": np.asarray(evaluation.evaluations_length, dtype=np.int64),
        }
    save_model(model, task_dir / "model.zip")
    savez_atomically(task_dir / RESULT_FILE, **result)
    train_env.close()
    eval_env.close()
    return result


def train_sac_baseline(
    algo: str,
    make_env: Callable[[], gym.Env],
    hyperparams: dict[str, Any],
    n_timesteps: int,
    eval_freq: int,
    seed: int,
    run_dir: pathlib.Path,
    device: str = "auto",
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> None:
    """Run ``sac200`` or ``sac`` on every meta-test task, skipping tasks finished by an earlier attempt.

    :param hyperparams: SAC's constructor arguments plus ``n_test_tasks`` and ``task_seed`` (which select
        PEARL's meta-test tasks) and ``first_test_tasks`` (run only the first k).
    :param n_timesteps: environment steps per task.
    :param eval_freq: ``sac``: environment steps between evaluations (``sac200`` evaluates once at the end).
    """
    if algo not in ("sac200", "sac"):
        raise ValueError(f"Unknown SAC baseline {algo!r}; allowed: sac200, sac.")
    sac_kwargs, task_set = split_task_set(hyperparams)
    tasks = meta_test_tasks(make_env, task_set)
    logger: Logger = make_run_logger(run_dir, verbose=verbose)
    results = []
    for index, task in enumerate(tasks):
        task_dir = run_dir / "tasks" / f"task_{index:02d}"
        if npz_is_complete(task_dir / RESULT_FILE, ("timesteps", "returns", "lengths")):
            with np.load(task_dir / RESULT_FILE) as saved:
                results.append({key: saved[key] for key in saved.files})
            continue
        start, cpu_start = time.time(), time.process_time()
        result = train_on_task(
            algo,
            make_env,
            task,
            index,
            sac_kwargs,
            n_timesteps,
            eval_freq,
            seed,
            task_dir,
            device,
            progress,
            list(callbacks or []),
        )
        results.append(result)
        logger.record("task/index", index)
        logger.record("task/final_return", float(result["returns"][-1].mean()))
        logger.record("time/task_seconds", time.time() - start)
        logger.record("time/task_cpu_seconds", round(time.process_time() - cpu_start, 1))
        logger.record("time/total_timesteps", (index + 1) * n_timesteps)
        logger.dump(step=index)
    write_evaluations(run_dir, results)


def write_evaluations(run_dir: pathlib.Path, results: list[dict[str, np.ndarray]]) -> None:
    """``evaluations.npz`` over all tasks (:class:`~sb3_pearl.callbacks.EvaluationLog`, the one writer of
    the file): evaluation ``e`` holds every task's returns at its ``e``-th evaluation."""
    timesteps = results[0]["timesteps"]
    for index, result in enumerate(results):
        if not np.array_equal(result["timesteps"], timesteps):
            raise ValueError(f"Task {index} was evaluated at steps {result['timesteps']}, task 0 at {timesteps}.")
    log = EvaluationLog()
    for evaluation, step in enumerate(timesteps):
        returns = np.stack([result["returns"][evaluation] for result in results])
        lengths = np.stack([result["lengths"][evaluation] for result in results])
        log.append(int(step), None, returns, lengths)
    log.save(str(run_dir))
