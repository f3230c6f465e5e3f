"""RL2's trial: exploration steps and one evaluation episode on one task, as a single SB3 episode.

RL2 learns to adapt inside its recurrent state, so the state must survive the episode boundaries of a
trial and reset between trials. SB3 (and sb3-contrib's ``RecurrentPPO``) reset the recurrent state
whenever an episode ends; this wrapper therefore presents a whole trial as one episode: the inner
env's episode ends are hidden (the inner env is reset in place, the same task kept) and reported to the
policy through the observation instead. A trial follows the paper's meta-test protocol, the same in
training and evaluation:

1. **explore**: ``n_explore_steps`` steps; inner episodes that end are reset, and the last one is cut
   after the ``n_explore_steps``-th step (as PEARL's adaptation does);
2. **evaluate**: one complete inner episode from a fresh reset; when it ends, the trial ends, as a
   termination even where the inner episode was truncated by its time limit: the trial is RL2's
   meta-episode, nothing after it counts, so no value is bootstrapped past it (a truncation would make
   PPO add the value of a state that, with its "episode just ended" flag, looks like the start of a new
   inner episode).

The observation is ``[inner observation, previous action, previous reward, inner episode just ended]``
(zeros for the first step of a trial). With ``tasks`` given, every trial draws one of them uniformly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_pearl.common.tasks import check_task_protocol
from sb3_pearl.common.validation import SIZE, check_value

EXPLORE = "explore"
EVALUATE = "evaluate"


class RL2TrialWrapper(gym.Wrapper):
    """One RL2 trial per episode: ``n_explore_steps`` exploration steps, then one evaluation episode.

    :param env: an env with the task protocol, a 1-D ``Box`` observation space and a ``Box`` action space.
    :param n_explore_steps: exploration steps before the evaluation episode (the paper's 200).
    :param tasks: if given, each trial runs a task drawn uniformly from them; otherwise the env's
        current task (``set_task`` through the wrapper reaches the unwrapped env).
    :param seed: seed of the task draws.

    ``reset(seed=s, options={"evaluation_seed": e})`` starts the exploration from ``reset(seed=s)`` and
    the evaluation episode from ``reset(seed=e)`` of the inner env (the meta-test's start states). The
    info of every step has ``trial_phase`` (the phase the step belonged to); the last step's info also has
    ``evaluation_return`` and ``evaluation_length``. :attr:`phase` is the phase of the next step.
    """

    def __init__(
        self, env: gym.Env, n_explore_steps: int = 200, tasks: Sequence[Any] | None = None, seed: int | None = None
    ):
        super().__init__(env)
        check_task_protocol(env)
        check_value("n_explore_steps", n_explore_steps, SIZE)
        observation_space, action_space = env.observation_space, env.action_space
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"RL2 needs a 1-D Box observation space, got {observation_space}.")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"RL2 needs a 1-D Box action space, got {action_space}.")
        if tasks is not None and len(tasks) == 0:
            raise ValueError("tasks must hold at least one task (or be None to keep the env's task).")
        self.n_explore_steps = int(n_explore_steps)
        self.tasks = None if tasks is None else list(tasks)
        self.task_rng = np.random.default_rng(seed)
        self.action_dim = action_space.shape[0]
        unbounded = np.full(self.action_dim + 2, np.inf, dtype=np.float32)
        self.observation_space = spaces.Box(
            low=np.concatenate([observation_space.low.astype(np.float32), -unbounded]),
            high=np.concatenate([observation_space.high.astype(np.float32), unbounded]),
            dtype=np.float32,
        )
        self.phase = EXPLORE
        self.explore_steps = 0
        self.evaluation_seed: int | None = None
        self.evaluation_return = 0.0
        self.evaluation_length = 0

    def _observe(self, observation: np.ndarray, action: np.ndarray, reward: float, episode_ended: bool) -> np.ndarray:
        extra = np.array([reward, float(episode_ended)], dtype=np.float32)
        return np.concatenate([np.asarray(observation, dtype=np.float32), np.asarray(action, np.float32), extra])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        self.evaluation_seed = options.pop("evaluation_seed", None)
        if self.tasks is not None:
            self.env.unwrapped.set_task(self.tasks[int(self.task_rng.integers(len(self.tasks)))])
        observation, info = self.env.reset(seed=seed, options=options or None)
        self.phase, self.explore_steps = EXPLORE, 0
        self.evaluation_return, self.evaluation_length = 0.0, 0
        return self._observe(observation, np.zeros(self.action_dim), 0.0, False), {**info, "trial_phase": EXPLORE}

    def step(self, action: np.ndarray):
        observation, reward, terminated, truncated, info = self.env.step(action)
        info = {**info, "trial_phase": self.phase}
        inner_ended = terminated or truncated
        if self.phase == EVALUATE:
            self.evaluation_return += float(reward)
            self.evaluation_length += 1
            if inner_ended:
                info.update(evaluation_return=self.evaluation_return, evaluation_length=self.evaluation_length)
                return self._observe(observation, action, reward, True), reward, True, False, info
            return self._observe(observation, action, reward, False), reward, False, False, info
        self.explore_steps += 1
        if self.explore_steps >= self.n_explore_steps:
            # The exploration is over: the evaluation episode starts from a fresh reset.
            self.phase = EVALUATE
            observation, _ = self.env.reset(seed=self.evaluation_seed)
            return self._observe(observation, action, reward, True), reward, False, False, info
        if inner_ended:
            observation, _ = self.env.reset()
        return self._observe(observation, action, reward, inner_ended), reward, False, False, info
