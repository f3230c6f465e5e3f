"""The paper's SAC baselines: one SB3 SAC per meta-test task, trained on that task alone.

- ``sac200``: 200 environment steps per task with many gradient steps per step, then one evaluation
  episode; the paper's "SAC 200", drawn as a level line next to the meta-training curves.
- ``sac``: a long budget per task with PEARL's gradient steps per environment step, evaluated every
  ``eval_freq`` steps; the paper's "SAC needs more than 100x the environment steps" figure.

The tasks are PEARL's meta-test tasks (same ``n_test_tasks`` and ``task_seed``), and
each evaluation episode starts from the state PEARL's meta-test uses (seed ``EVAL_SEED + task index``).
Every task writes ``tasks/task_<i>/result.npz`` when it is done; a resumed run skips those tasks and
restarts an interrupted one. When all tasks are done, ``evaluations.npz`` collects them in
:class:`~sb3_pearl.MetaEvalCallback`'s layout (``timesteps`` are steps per task).
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.common.atomic_files import save_model, savez_atomically
from sb3_pearl.common.callbacks import EvaluationLog
from sb3_pearl.common.evaluation import evaluate_on_tasks
from sb3_pearl.common.guards import NonFiniteGuardCallback
from sb3_pearl.common.tasks import check_task_protocol, held_out_task_set
from sb3_pearl.common.validation import check_value, integer
from sb3_pearl_zoo.config_file import record_restart_cpu
from sb3_pearl_zoo.run_logger import make_run_logger
from sb3_pearl_zoo.run_training import npz_is_complete
from sb3_pearl_zoo.training_job import TrainingJob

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
        tasks = held_out_task_set(env, settings["n_test_tasks"], settings["task_seed"])
    finally:
        env.close()
    first = settings["first_test_tasks"]
    if first is None:
        return tasks
    check_value("first_test_tasks", first, integer(1, len(tasks)), note=f" (n_test_tasks={len(tasks)}) or null")
    return tasks[: int(first)]


def task_vec_env(make_env: Callable[[], gym.Env], task: Any) -> DummyVecEnv:
    """A one-env VecEnv (with Monitor, for true episode returns) set to ``task``."""
    vec_env = DummyVecEnv([lambda: Monitor(make_env())])
    vec_env.env_method("set_task", task)
    return vec_env


def task_seed(seed: int, task_index: int) -> int:
    """The SAC seed of one task: independent streams per (run seed, task)."""
    return int(np.random.SeedSequence([seed, task_index]).generate_state(1)[0])


class SeededEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` whose every evaluation starts from ``reset(seed=eval_seed)``: a VecEnv keeps a
    seed for its next reset only, so seeding the eval env once would start only the first evaluation
    from the meta-test's state."""

    def __init__(self, eval_env: DummyVecEnv, eval_seed: int, **kwargs: Any):
        super().__init__(eval_env, **kwargs)
        self.eval_seed = eval_seed

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.seed(self.eval_seed)
        return super()._on_step()


def train_on_task(
    job: TrainingJob, task: Any, task_index: int, sac_kwargs: dict[str, Any], task_dir: pathlib.Path
) -> dict[str, np.ndarray]:
    """Train one SAC on one task; return its evaluations (``timesteps``, ``returns`` and ``lengths``)."""
    make_env, n_timesteps, progress = job.config.make_env, job.config.n_timesteps, job.progress
    callbacks = list(job.callbacks)
    train_env = task_vec_env(make_env, task)
    eval_env = task_vec_env(make_env, task)
    model = SAC(env=train_env, seed=task_seed(job.config.seed, task_index), device=job.config.device, **sac_kwargs)
    model.set_logger(make_run_logger(task_dir, verbose=0))
    if job.config.algo == "sac200":
        model.learn(n_timesteps, callback=[NonFiniteGuardCallback(), *callbacks], progress_bar=progress)
        returns, lengths = evaluate_on_tasks(model, eval_env, [task], seed=job.eval_seed + task_index)
        result = {"timesteps": np.array([n_timesteps]), "returns": returns, "lengths": lengths}
    else:
        evaluation = SeededEvalCallback(
            eval_env,
            job.eval_seed + task_index,
            n_eval_episodes=1,
            eval_freq=job.config.eval_freq,
            log_path=str(task_dir),
            verbose=0,
        )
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


def train_sac_baseline(job: TrainingJob) -> None:
    """Run ``sac200`` or ``sac`` on every meta-test task, skipping tasks finished by an earlier attempt.

    ``job.kwargs`` are SAC's constructor arguments plus ``n_test_tasks`` and ``task_seed`` (which select
    PEARL's meta-test tasks) and ``first_test_tasks`` (run only the first k); ``n_timesteps`` counts
    environment steps per task, ``eval_freq`` (``sac``) those between evaluations (``sac200`` evaluates
    once at the end). Per-task runs resume task by task, without checkpoints.
    """
    algo, make_env, run_dir = job.config.algo, job.config.make_env, job.run_dir
    n_timesteps = job.config.n_timesteps
    if algo not in ("sac200", "sac"):
        raise ValueError(f"Unknown SAC baseline {algo!r}; allowed: sac200, sac.")
    sac_kwargs, task_set = split_task_set(job.kwargs)
    tasks = meta_test_tasks(make_env, task_set)
    logger: Logger = make_run_logger(run_dir, verbose=job.verbose)
    finished = [
        npz_is_complete(run_dir / "tasks" / f"task_{index:02d}" / RESULT_FILE, ("timesteps", "returns", "lengths"))
        for index in range(len(tasks))
    ]
    if job.resume:
        record_restart_cpu(run_dir, continued=any(finished))
    results = []
    for index, task in enumerate(tasks):
        task_dir = run_dir / "tasks" / f"task_{index:02d}"
        if finished[index]:
            with np.load(task_dir / RESULT_FILE) as saved:
                results.append({key: saved[key] for key in saved.files})
            continue
        start, cpu_start = time.time(), time.process_time()
        result = train_on_task(job, task, index, sac_kwargs, task_dir)
        results.append(result)
        logger.record("task/index", index)
        logger.record("task/final_return", float(result["returns"][-1].mean()))
        logger.record("time/task_seconds", time.time() - start)
        logger.record("time/task_cpu_seconds", round(time.process_time() - cpu_start, 1))
        logger.record("time/total_timesteps", (index + 1) * n_timesteps)
        logger.dump(step=index)
    write_evaluations(run_dir, results)


def write_evaluations(run_dir: pathlib.Path, results: list[dict[str, np.ndarray]]) -> None:
    """``evaluations.npz`` over all tasks (:class:`~sb3_pearl.common.callbacks.EvaluationLog`, the one writer of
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
