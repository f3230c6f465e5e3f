"""PEARL's meta-test callback: the paper's protocol every ``eval_freq`` iterations, with a choice of z estimates."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.common.callbacks import MetaTestCallback
from sb3_pearl.common.evaluation import Scores
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR, check_posterior_estimates
from sb3_pearl.pearl.evaluation import evaluate_meta_estimates


class MetaEvalCallback(MetaTestCallback):
    """Run PEARL's meta-test (:func:`sb3_pearl.evaluate_meta`) every ``eval_freq`` iterations and record it.

    Writes ``evaluations.npz`` in ``log_path`` (layout: :class:`sb3_pearl.common.callbacks.EvaluationLog`).
    Logs ``eval/mean_meta_return`` and ``eval/std_meta_return``.

    :param eval_env: env (or VecEnv: the tasks run side by side) with the task protocol used for
        evaluation (not the training env).
    :param eval_freq: iterations between evaluations.
    :param n_explore_steps: exploration steps per task before z is fixed.
    :param n_eval_episodes: evaluation episodes per task.
    :param tasks: tasks to evaluate (default: the model's ``test_tasks``).
    :param log_path: folder of ``evaluations.npz`` (None: nothing written).
    :param posterior: the z estimate of the recorded return (``results``): ``"mean"``, ``"product"``,
        ``"sample"`` or ``"online"``, see :meth:`sb3_pearl.PEARL.infer_z_estimates`.
    :param seed: seed of the evaluation (task ``i`` uses ``seed + i``), so evaluations are comparable.
    :param verbose: 1 prints each evaluation.
    :param extra_posteriors: further estimates scored at each meta-test on the same exploration and
        episodes, saved as ``task_returns_<estimate>`` and logged as ``eval/mean_meta_return_<estimate>``.
    """

    def __init__(
        self,
        eval_env: gym.Env | VecEnv,
        eval_freq: int = 1,
        n_explore_steps: int = 200,
        n_eval_episodes: int = 1,
        tasks: list[Any] | None = None,
        log_path: str | None = None,
        posterior: str = DEFAULT_POSTERIOR,
        seed: int | None = 0,
        verbose: int = 1,
        extra_posteriors: Sequence[str] = (),
    ):
        super().__init__(eval_env, eval_freq, n_explore_steps, n_eval_episodes, tasks, log_path, seed, verbose)
        check_posterior_estimates((posterior, *extra_posteriors))
        if n_explore_steps < 1:
            raise ValueError(f"n_explore_steps must be >= 1: PEARL infers z from them, got {n_explore_steps}.")
        if posterior in extra_posteriors or len(set(extra_posteriors)) != len(extra_posteriors):
            raise ValueError(
                f"extra_posteriors {list(extra_posteriors)} must name each estimate once, the posterior "
                f"{posterior!r} not among them."
            )
        self.posterior = posterior
        self.extra_posteriors = tuple(extra_posteriors)

    @property
    def recorded(self) -> str:
        """``results`` records the ``posterior`` estimate's returns."""
        return self.posterior

    def score_tasks(self, tasks: list[Any]) -> Scores:
        """The meta-test on ``tasks`` with the posterior and every extra estimate, on the same exploration
        and episodes (and their successes where the env reports them)."""
        return evaluate_meta_estimates(
            self.model,
            self.eval_env,
            tasks,
            (self.posterior, *self.extra_posteriors),
            n_explore_steps=self.n_explore_steps,
            n_eval_episodes=self.n_eval_episodes,
            seed=self.seed,
        )
