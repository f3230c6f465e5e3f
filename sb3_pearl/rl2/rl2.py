"""RL2 (Duan et al. 2016): a recurrent policy trained with PPO across trials, adapting in its hidden state.

Built on sb3-contrib's ``RecurrentPPO``, which already trains a recurrent actor-critic with PPO on
sequences and resets the recurrent state when an episode ends. What RL2 adds is written here: the
trial (:class:`~sb3_pearl.rl2.trial.RL2TrialWrapper`, which keeps the state across the episodes of a
trial by presenting the trial as one episode, and feeds back the previous action, reward and episode
end), a GRU policy (:class:`~sb3_pearl.rl2.policies.GRUActorCriticPolicy`), PEARL's training and test
task sets, and the meta-test: :func:`evaluate_rl2` rolls the state over the exploration steps of a test
task and scores the evaluation episode that follows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_pearl.common.evaluation import POLICY, Scores, meta_test
from sb3_pearl.common.tasks import check_task_protocol, sample_task_sets
from sb3_pearl.common.validation import RL2_RULES, check_arguments
from sb3_pearl.rl2.policies import GRUActorCriticPolicy
from sb3_pearl.rl2.trial import EVALUATE, RL2TrialWrapper


class RL2(RecurrentPPO):
    """RL2 on an env with the task protocol: PPO on trials of PEARL's meta-training tasks.

    Every episode SB3 sees is one trial on one training task drawn uniformly: ``n_explore_steps`` steps
    (inner episodes reset as they end), then one inner episode; the GRU's state persists over the whole
    trial and resets at the next. The trial env is built here from ``env``; ``RL2.load(path, env=env)``
    takes the same plain env. Takes every ``RecurrentPPO`` argument (``n_steps``, ``batch_size``,
    ``n_epochs``, ``gamma``, ``gae_lambda``, ``clip_range``, ``ent_coef``, ``learning_rate``, ...) plus:

    :param policy: ``"GRUPolicy"`` (RL2's, default name) or ``"MlpLstmPolicy"`` (sb3-contrib's LSTM).
    :param env: a gymnasium env (or env id) with the task protocol; one trial env is built on it.
    :param n_train_tasks: meta-training tasks (100), drawn as PEARL draws them.
    :param n_test_tasks: meta-test tasks (20), PEARL's for the same ``task_seed``.
    :param task_seed: seed of both task sets (0).
    :param n_explore_steps: exploration steps of a trial before its evaluation episode (200, the paper's).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "GRUPolicy": GRUActorCriticPolicy,
        "MlpLstmPolicy": RecurrentActorCriticPolicy,
    }

    def __init__(
        self,
        policy: str | type[RecurrentActorCriticPolicy],
        env: gym.Env | str | None,
        n_train_tasks: int = 100,
        n_test_tasks: int = 20,
        task_seed: int = 0,
        n_explore_steps: int = 200,
        **kwargs: Any,
    ):
        given = {
            "n_train_tasks": n_train_tasks,
            "n_test_tasks": n_test_tasks,
            "task_seed": task_seed,
            "n_explore_steps": n_explore_steps,
            **{name: value for name, value in kwargs.items() if name in RL2_RULES},
        }
        check_arguments(given, RL2_RULES, source="RL2")
        self.n_train_tasks = int(n_train_tasks)
        self.n_test_tasks = int(n_test_tasks)
        self.task_seed = int(task_seed)
        self.n_explore_steps = int(n_explore_steps)
        self.train_tasks: list = []
        self.test_tasks: list = []
        trial_env = None
        if env is not None:
            env = gym.make(env) if isinstance(env, str) else env
            if isinstance(env, VecEnv):
                raise ValueError(
                    "RL2 takes one gymnasium env (or an env id) and builds its trial env on it, not a VecEnv."
                )
            check_task_protocol(env)
            self.train_tasks, self.test_tasks = sample_task_sets(
                env, self.n_train_tasks, self.n_test_tasks, self.task_seed
            )
            trial_env = self.trial_env(env, kwargs.get("seed"))
        super().__init__(policy, trial_env, **kwargs)

    def trial_env(self, env: gym.Env, seed: int | None = None) -> RL2TrialWrapper:
        """``env`` as this model's training trial env (trials on its training tasks, drawn with ``seed``)."""
        return RL2TrialWrapper(env, self.n_explore_steps, tasks=self.train_tasks, seed=seed)

    @classmethod
    def load(cls, path: Any, env: gym.Env | str | None = None, **kwargs: Any) -> RL2:  # type: ignore[override]
        """Load a saved RL2; with ``env`` (a plain env with the task protocol) training can continue on it."""
        model = super().load(path, env=None, **kwargs)
        if env is not None:
            model.set_env(model.trial_env(gym.make(env) if isinstance(env, str) else env, model.seed))
        return model


def evaluate_rl2(
    model: RL2,
    env: gym.Env,
    tasks: Sequence[Any],
    n_explore_steps: int | None = None,
    seed: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The meta-test protocol for RL2: per task, a trial of ``n_explore_steps`` steps, then one episode.

    The exploration acts stochastically (the policy's own exploration), the evaluation episode
    deterministically, with the hidden state carried from the first step to the last. With ``seed``,
    task ``i`` explores from ``reset(seed=seed + i)`` and is evaluated from the same start state as
    PEARL's meta-test, and the action noise is seeded without touching the global random state.

    :return: ``(returns, lengths)`` of the evaluation episodes, each of shape ``[len(tasks), 1]``.
    """
    explore_steps = model.n_explore_steps if n_explore_steps is None else n_explore_steps
    trial = RL2TrialWrapper(env, explore_steps)
    devices = [model.device] if model.device.type == "cuda" else []

    def evaluate_trial(_: VecEnv, task_seed: int | None) -> Scores:
        with th.random.fork_rng(devices=devices, enabled=task_seed is not None):
            if task_seed is not None:
                th.manual_seed(task_seed)
            observation, _ = trial.reset(seed=task_seed, options={"evaluation_seed": task_seed})
            state, episode_start, done = None, np.ones(1, dtype=bool), False
            while not done:
                action, state = model.predict(
                    observation, state=state, episode_start=episode_start, deterministic=trial.phase == EVALUATE
                )
                observation, _, terminated, truncated, info = trial.step(action)
                episode_start = np.zeros(1, dtype=bool)
                done = terminated or truncated
        return {POLICY: (np.array([[info["evaluation_return"]]]), np.array([[info["evaluation_length"]]]))}

    # The trial steps the env itself; the one-env VecEnv only carries each task to it.
    return meta_test(DummyVecEnv([lambda: trial]), tasks, evaluate_trial, seed=seed)[POLICY]
