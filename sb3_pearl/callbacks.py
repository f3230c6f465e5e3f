"""Callbacks that act at the end of PEARL's meta-training iterations, e.g. meta-test evaluation."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EventCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.evaluation import evaluate_meta


class IterationCallback(BaseCallback):
    """A callback with an extra event: ``on_iteration_end()``, after each iteration's gradient steps.

    PEARL's iterations (collection on a few tasks, then many gradient steps) have no counterpart among
    SB3's events; PEARL calls this hook on every ``IterationCallback`` inside the callback it is given
    (also inside ``CallbackList`` and ``EventCallback`` children). Return False to stop training.
    A second event, ``on_iteration_logged()``, follows once the iteration's logs are written: there the
    iteration is complete, on disk included (checkpoints are taken there).
    """

    def on_iteration_end(self) -> bool:
        return self._on_iteration_end()

    def _on_iteration_end(self) -> bool:
        return True

    def on_iteration_logged(self) -> None:
        self._on_iteration_logged()

    def _on_iteration_logged(self) -> None:
        pass

    def _on_step(self) -> bool:
        return True


def iteration_callbacks(callback: BaseCallback | None) -> Iterator[IterationCallback]:
    """All :class:`IterationCallback` instances in a (possibly nested) callback."""
    if callback is None:
        return
    if isinstance(callback, IterationCallback):
        yield callback
    if isinstance(callback, CallbackList):
        for child in callback.callbacks:
            yield from iteration_callbacks(child)
    if isinstance(callback, EventCallback):
        yield from iteration_callbacks(callback.callback)


class MetaEvalCallback(IterationCallback):
    """Run the paper's meta-test protocol every ``eval_freq`` iterations and record the results.

    Writes ``evaluations.npz`` in ``log_path`` with SB3's ``EvalCallback`` keys: ``timesteps``
    ``[n_evals]``, ``results`` and ``ep_lengths`` ``[n_evals, n_tasks * n_eval_episodes]`` (so that the
    mean of a row is the meta-test return), plus ``task_returns`` ``[n_evals, n_tasks, n_eval_episodes]``
    and ``iterations`` ``[n_evals]``. Logs ``eval/mean_meta_return`` and ``eval/std_meta_return``.

    :param eval_env: env with the task protocol used for evaluation (not the training env).
    :param eval_freq: iterations between evaluations.
    :param n_explore_steps: exploration steps per task before z is fixed.
    :param n_eval_episodes: evaluation episodes per task.
    :param tasks: tasks to evaluate (default: the model's ``test_tasks``).
    :param log_path: folder of ``evaluations.npz`` (None: nothing written).
    :param posterior: ``"mean"`` or ``"product"``, see :meth:`sb3_pearl.PEARL.adapt`.
    :param seed: seed of the evaluation (task ``i`` uses ``seed + i``), so evaluations are comparable.
    :param verbose: 1 prints each evaluation.
    """

    def __init__(
        self,
        eval_env: gym.Env | VecEnv,
        eval_freq: int = 1,
        n_explore_steps: int = 200,
        n_eval_episodes: int = 1,
        tasks: list[Any] | None = None,
        log_path: str | None = None,
        posterior: str = "mean",
        seed: int | None = 0,
        verbose: int = 1,
    ):
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1 (iterations), got {eval_freq}.")
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_explore_steps = n_explore_steps
        self.n_eval_episodes = n_eval_episodes
        self.tasks = tasks
        self.log_path = log_path
        self.posterior = posterior
        self.seed = seed
        self.evaluations_timesteps: list[int] = []
        self.evaluations_iterations: list[int] = []
        self.evaluations_task_returns: list[np.ndarray] = []
        self.evaluations_task_lengths: list[np.ndarray] = []

    def _on_iteration_end(self) -> bool:
        iteration = self.model.n_iterations
        if iteration % self.eval_freq != 0:
            return True
        tasks = self.model.test_tasks if self.tasks is None else self.tasks
        returns, lengths = evaluate_meta(
            self.model,
            self.eval_env,
            tasks,
            n_explore_steps=self.n_explore_steps,
            n_eval_episodes=self.n_eval_episodes,
            posterior=self.posterior,
            seed=self.seed,
        )
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_iterations.append(iteration)
        self.evaluations_task_returns.append(returns)
        self.evaluations_task_lengths.append(lengths)
        mean_return, std_return = float(returns.mean()), float(returns.mean(axis=1).std())
        self.logger.record("eval/mean_meta_return", mean_return)
        self.logger.record("eval/std_meta_return", std_return)
        if self.verbose >= 1:
            print(
                f"Meta-test at {self.num_timesteps} steps: return {mean_return:.2f} +/- {std_return:.2f} "
                f"over {len(tasks)} tasks"
            )
        if self.log_path is not None:
            self.save()
        return True

    def continue_from(self, path: str, max_timesteps: int) -> int:
        """Take over the evaluations of an earlier ``evaluations.npz`` up to ``max_timesteps`` steps.

        A resumed run calls this so that its ``evaluations.npz`` continues the interrupted run's; the
        evaluations after its checkpoint are dropped, because the resumed run does them again.

        :return: the number of evaluations taken over.
        """
        if not os.path.isfile(path):
            return 0
        with np.load(path) as data:
            kept = data["timesteps"] <= max_timesteps
            self.evaluations_timesteps = [int(step) for step in data["timesteps"][kept]]
            self.evaluations_iterations = [int(iteration) for iteration in data["iterations"][kept]]
            self.evaluations_task_returns = list(data["task_returns"][kept])
            self.evaluations_task_lengths = list(
                data["ep_lengths"][kept].reshape(data["task_returns"][kept].shape).astype(np.int64)
            )
        return len(self.evaluations_timesteps)

    def save(self) -> None:
        """Write ``evaluations.npz`` with everything evaluated so far."""
        assert self.log_path is not None
        os.makedirs(self.log_path, exist_ok=True)
        task_returns = np.stack(self.evaluations_task_returns)
        task_lengths = np.stack(self.evaluations_task_lengths)
        np.savez(
            os.path.join(self.log_path, "evaluations.npz"),
            timesteps=np.array(self.evaluations_timesteps),
            iterations=np.array(self.evaluations_iterations),
            results=task_returns.reshape(len(task_returns), -1),
            ep_lengths=task_lengths.reshape(len(task_lengths), -1),
            task_returns=task_returns,
        )
