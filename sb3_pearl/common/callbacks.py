"""Callbacks of the meta-learners: the iteration hook, the meta-test callbacks and their one log writer
(``evaluations.npz``), and the CPU-time records."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EventCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import check_for_correct_spaces
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.common.atomic_files import savez_atomically
from sb3_pearl.common.evaluation import POLICY, SUCCESS_SUFFIX, Scores, check_meta_test_settings, success_key
from sb3_pearl.common.tasks import check_task_protocol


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


class EvaluationLog:
    """The evaluations of a run so far, written as ``evaluations.npz``.

    SB3's ``EvalCallback`` keys: ``timesteps`` ``[n_evals]``, ``results`` and ``ep_lengths``
    ``[n_evals, n_tasks * n_eval_episodes]`` (the mean of a row is the return over the tasks), plus
    ``task_returns`` ``[n_evals, n_tasks, n_eval_episodes]`` and ``iterations`` ``[n_evals]`` (PEARL's
    iteration count; the number of gradient updates for SB3 algorithms; left out where no single count
    applies, as for the per-task SAC baselines). A PEARL meta-test that also
    scores other z estimates adds ``task_returns_<estimate>`` (same shape) for each of them. Where the env
    reports success (``info["success"]``, Meta-World), ``task_successes`` (and ``task_successes_<estimate>``)
    hold each episode's success, 1 or 0, in the same shape.
    """

    EXTRA_PREFIX = "task_returns_"
    SUCCESS_KEY = "task_successes"

    def __init__(self) -> None:
        self.timesteps: list[int] = []
        self.iterations: list[int | None] = []
        self.task_returns: list[np.ndarray] = []
        self.task_lengths: list[np.ndarray] = []
        self.extra_returns: dict[str, list[np.ndarray]] = {}
        # By estimate; "" is the recorded score's own.
        self.successes: dict[str, list[np.ndarray]] = {}

    def append(
        self,
        timesteps: int,
        iteration: int | None,
        returns: np.ndarray,
        lengths: np.ndarray,
        extra_returns: dict[str, np.ndarray] | None = None,
        successes: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Record one evaluation: ``returns`` and ``lengths`` of shape ``[n_tasks, n_eval_episodes]``, the
        returns of other estimates by name, and the episodes' successes by estimate (``""``: the recorded
        score's own), the same names at every evaluation."""
        extra_returns, successes = extra_returns or {}, successes or {}
        if self.timesteps and set(extra_returns) != set(self.extra_returns):
            raise ValueError(
                f"Every evaluation must score the same estimates: {sorted(self.extra_returns)} before, "
                f"now {sorted(extra_returns)}."
            )
        if self.timesteps and set(successes) != set(self.successes):
            raise ValueError(f"Every evaluation must report success alike: {sorted(self.successes)} before.")
        self.timesteps.append(int(timesteps))
        self.iterations.append(None if iteration is None else int(iteration))
        self.task_returns.append(np.asarray(returns, dtype=float))
        self.task_lengths.append(np.asarray(lengths, dtype=np.int64))
        for name, values in extra_returns.items():
            self.extra_returns.setdefault(name, []).append(np.asarray(values, dtype=float))
        for name, values in successes.items():
            self.successes.setdefault(name, []).append(np.asarray(values, dtype=float))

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
            self.timesteps = [int(step) for step in data["timesteps"][kept]]
            self.iterations = (
                [int(iteration) for iteration in data["iterations"][kept]]
                if "iterations" in data.files
                else [None] * int(kept.sum())
            )
            self.task_returns = list(data["task_returns"][kept])
            self.task_lengths = list(
                data["ep_lengths"][kept].reshape(data["task_returns"][kept].shape).astype(np.int64)
            )
            self.extra_returns = {
                key[len(self.EXTRA_PREFIX) :]: list(data[key][kept])
                for key in data.files
                if key.startswith(self.EXTRA_PREFIX)
            }
            self.successes = {
                key[len(self.SUCCESS_KEY) + 1 :]: list(data[key][kept])
                for key in data.files
                if key.startswith(self.SUCCESS_KEY)
            }
        return len(self.timesteps)

    def record(
        self,
        callback: BaseCallback,
        iteration: int | None,
        scores: Scores,
        recorded: str,
        what: str,
        key: str,
        log_path: str | None,
    ) -> None:
        """Append one evaluation at the callback's step count, log and print it, and write the file to
        ``log_path`` (None: not written).

        :param scores: what the meta-test scored (:data:`sb3_pearl.common.evaluation.Scores`): ``recorded``'s
            returns and lengths, further estimates' returns, and successes under ``success_key(name)``.
        :param recorded: the score that ``results`` and ``task_returns`` hold.
        :param key: logged as ``eval/mean_<key>`` (``eval/mean_<key>_<name>`` for each further estimate,
            ``eval/success_rate`` and ``eval/success_rate_<name>`` where the env reports success).
        """
        returns, lengths = scores[recorded]
        names = [name for name in scores if not name.endswith(SUCCESS_SUFFIX)]
        extra_returns = {name: scores[name][0] for name in names if name != recorded}
        successes = {
            ("" if name == recorded else name): scores[success_key(name)][0]
            for name in names
            if success_key(name) in scores
        }
        self.append(callback.num_timesteps, iteration, returns, lengths, extra_returns, successes)
        record_evaluation(callback, returns, f"{what} at {callback.num_timesteps} steps", key)
        for name, values in extra_returns.items():
            record_evaluation(callback, values, f"  with the {name} estimate", f"{key}_{name}")
        for name, values in successes.items():
            rate = float(values.mean())
            callback.logger.record(f"eval/success_rate{'_' + name if name else ''}", rate)
            if callback.verbose >= 1:
                print(f"  success rate{' with the ' + name + ' estimate' if name else ''}: {rate:.2f}")
        if log_path is not None:
            self.save(log_path)

    def save(self, folder: str) -> None:
        """Write ``folder/evaluations.npz`` with everything evaluated so far."""
        os.makedirs(folder, exist_ok=True)
        task_returns = np.stack(self.task_returns)
        task_lengths = np.stack(self.task_lengths)
        counts = {} if None in self.iterations else {"iterations": np.array(self.iterations)}
        savez_atomically(
            os.path.join(folder, "evaluations.npz"),
            timesteps=np.array(self.timesteps),
            **counts,
            results=task_returns.reshape(len(task_returns), -1),
            ep_lengths=task_lengths.reshape(len(task_lengths), -1),
            task_returns=task_returns,
            **{f"{self.EXTRA_PREFIX}{name}": np.stack(values) for name, values in self.extra_returns.items()},
            **{
                self.SUCCESS_KEY + (f"_{name}" if name else ""): np.stack(values)
                for name, values in self.successes.items()
            },
        )


class MetaTestCallback(IterationCallback):
    """Run a meta-test every ``eval_freq`` iterations of an iterative meta-learner and record the results.

    Writes ``evaluations.npz`` in ``log_path`` (layout: :class:`EvaluationLog`) and logs
    ``eval/mean_meta_return`` and ``eval/std_meta_return``. Subclasses say how the model adapts to a
    task in :meth:`evaluate_tasks` (MAML-PPO: :class:`sb3_pearl.maml_ppo.MAMLEvalCallback`), or score
    several things per meta-test in :meth:`score_tasks` (PEARL's z estimates and successes:
    :class:`sb3_pearl.MetaEvalCallback`).

    :param eval_env: env with the task protocol used for evaluation (not the training env).
    :param eval_freq: iterations between evaluations.
    :param n_explore_steps: exploration steps per task before the model adapts.
    :param n_eval_episodes: evaluation episodes per task.
    :param tasks: tasks to evaluate (default: the model's ``test_tasks``).
    :param log_path: folder of ``evaluations.npz`` (None: nothing written).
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
        seed: int | None = 0,
        verbose: int = 1,
    ):
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1 (iterations), got {eval_freq}.")
        if n_explore_steps < 0:
            raise ValueError(f"n_explore_steps must be >= 0, got {n_explore_steps}.")
        check_meta_test_settings(n_eval_episodes, tasks)
        check_task_protocol(eval_env)
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_explore_steps = n_explore_steps
        self.n_eval_episodes = n_eval_episodes
        self.tasks = tasks
        self.log_path = log_path
        self.seed = seed
        self.evaluations = EvaluationLog()

    def _init_callback(self) -> None:
        """At the start of ``learn()``, before any collection: the eval env must have the model's spaces,
        and there must be tasks to meta-test."""
        check_for_correct_spaces(self.eval_env, self.model.observation_space, self.model.action_space)
        if self.tasks is None and len(self.model.test_tasks) == 0:
            raise ValueError(
                "The model has no test tasks (n_test_tasks=0) and the callback was given none: pass tasks= "
                "or build the model with n_test_tasks >= 1."
            )

    def _on_iteration_end(self) -> bool:
        iteration = self.model.n_iterations
        if iteration % self.eval_freq != 0:
            return True
        tasks = self.model.test_tasks if self.tasks is None else self.tasks
        scores = self.score_tasks(tasks)
        self.evaluations.record(self, iteration, scores, self.recorded, "Meta-test", "meta_return", self.log_path)
        return True

    @property
    def recorded(self) -> str:
        """The name of the score in :meth:`score_tasks` that ``results`` records."""
        return POLICY

    def score_tasks(self, tasks: list[Any]) -> Scores:
        """The meta-test on ``tasks`` as :data:`sb3_pearl.common.evaluation.Scores` (by default
        :meth:`evaluate_tasks` under ``POLICY``)."""
        return {POLICY: self.evaluate_tasks(tasks)}

    def evaluate_tasks(self, tasks: list[Any]) -> tuple[np.ndarray, np.ndarray]:
        """The meta-test on ``tasks``: ``(returns, lengths)``, each ``[n_tasks, n_eval_episodes]``."""
        raise NotImplementedError

    def continue_from(self, path: str, max_timesteps: int) -> int:
        """See :meth:`EvaluationLog.continue_from`."""
        return self.evaluations.continue_from(path, max_timesteps)


def record_evaluation(callback: BaseCallback, returns: np.ndarray, what: str, key: str) -> None:
    """Log ``eval/mean_<key>`` and ``eval/std_<key>`` (over tasks) of an evaluation and print it if verbose."""
    mean_return, std_return = float(returns.mean()), float(returns.mean(axis=1).std())
    callback.logger.record(f"eval/mean_{key}", mean_return)
    callback.logger.record(f"eval/std_{key}", std_return)
    if callback.verbose >= 1:
        print(f"{what}: return {mean_return:.2f} +/- {std_return:.2f} over {len(returns)} tasks")


class PeriodicEvalCallback(BaseCallback):
    """Every ``eval_freq`` environment steps, ``evaluate(model)`` on a task set; writes ``evaluations.npz``.

    For SB3 algorithms (the multi-task SACs, RL2), whose training has no PEARL iterations. The first
    evaluation comes at the first step on or after ``eval_freq`` steps, then every ``eval_freq`` more
    (also when several envs advance the step count together, and after a resume).

    :param evaluate: ``model -> (returns, lengths)``, each ``[n_tasks, n_eval_episodes]``, or ``model ->
        Scores`` with ``POLICY``'s (and, where the env reports success, ``success_key(POLICY)``'s).
    :param eval_freq: environment steps between evaluations.
    :param log_path: folder of ``evaluations.npz`` (layout: :class:`EvaluationLog`).
    :param label: what the printed line and the logged ``eval/mean_<label>`` call the return.
    """

    def __init__(
        self,
        evaluate: Callable[[BaseAlgorithm], tuple[np.ndarray, np.ndarray] | Scores],
        eval_freq: int,
        log_path: str,
        label: str = "test_return",
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1 (environment steps), got {eval_freq}.")
        self.evaluate = evaluate
        self.eval_freq = eval_freq
        self.log_path = log_path
        self.label = label
        self.next_evaluation = eval_freq
        self.evaluations = EvaluationLog()

    def _on_training_start(self) -> None:
        self.next_evaluation = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def continue_from(self, path: str, max_timesteps: int) -> int:
        """See :meth:`EvaluationLog.continue_from`."""
        return self.evaluations.continue_from(path, max_timesteps)

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_evaluation:
            scores = self.evaluate(self.model)
            if isinstance(scores, tuple):  # (returns, lengths) of one score
                scores = {POLICY: scores}
            iteration = getattr(self.model, "_n_updates", 0)
            self.evaluations.record(self, iteration, scores, POLICY, "Test tasks", self.label, self.log_path)
            self.next_evaluation = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        return True


class ProcessTimeCallback(BaseCallback):
    """Log ``time/cpu_seconds``: the CPU time this process has spent since training started.

    Wall time (SB3's ``time/time_elapsed``) grows when other runs share the cores; CPU time measures the
    compute a run took. It counts from this process's start of training (a resumed run counts afresh).
    """

    def _on_training_start(self) -> None:
        self.start = time.process_time()

    def _on_step(self) -> bool:
        self.logger.record("time/cpu_seconds", round(time.process_time() - self.start, 1))
        return True


class PhaseClock:
    """CPU seconds (``time.process_time``) per named phase, logged as ``time/<phase>_s`` and then reset.

    An iterative algorithm wraps each phase of an iteration in ``with clock.phase(name):`` and calls
    :meth:`record` before the iteration's log row is written, so each row says where that iteration's
    compute went. Phases are :data:`PHASES`; each is logged, 0 when it did not run.
    """

    PHASES = ("collect", "train", "eval")

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(self.PHASES, 0.0)

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Count the CPU time of the ``with`` block towards ``name``."""
        if name not in self.seconds:
            raise ValueError(f"Unknown phase {name!r}; allowed: {', '.join(self.PHASES)}.")
        start = time.process_time()
        try:
            yield
        finally:
            self.seconds[name] += time.process_time() - start

    def record(self, logger: Logger) -> None:
        """Log every phase's seconds since the last record, then start counting afresh."""
        for name, seconds in self.seconds.items():
            logger.record(f"time/{name}_s", round(seconds, 3))
        self.seconds = dict.fromkeys(self.PHASES, 0.0)
