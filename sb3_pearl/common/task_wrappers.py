"""Wrappers that turn an env with the task protocol into one multi-task env for a plain SB3 algorithm.

- :class:`TaskSetWrapper` draws one task of a fixed list at every ``reset`` (SAC trained on PEARL's
  meta-training tasks, each episode on one of them).
- :class:`TaskEncodingWrapper` appends the current task's fixed-length encoding to every observation:
  the oracle, a policy that is told the task instead of inferring it. The unwrapped env provides the
  encoding through ``task_encoding_size`` and ``encode_task(task) -> np.ndarray`` (every ``SocialRL``
  env does; see each env's ``encode_task`` for its layout).

Both keep the task protocol reachable (``set_task`` and ``get_task`` pass through to the unwrapped env).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_pearl.common.tasks import TaskProtocolError, check_task_protocol


class TaskSetWrapper(gym.Wrapper):
    """At every ``reset``, set a task drawn uniformly from ``tasks``.

    :param env: an env with the task protocol.
    :param tasks: the tasks to draw from (e.g. PEARL's meta-training tasks).
    :param seed: seed of the draws; they also follow ``reset(seed=...)`` when a seed is given there.
    """

    def __init__(self, env: gym.Env, tasks: Sequence[Any], seed: int | None = None):
        super().__init__(env)
        check_task_protocol(env)
        if len(tasks) == 0:
            raise ValueError("TaskSetWrapper needs at least one task.")
        self.tasks = list(tasks)
        self.task_rng = np.random.default_rng(seed)
        self.task_index = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.task_rng = np.random.default_rng(seed)
        self.task_index = int(self.task_rng.integers(len(self.tasks)))
        self.env.unwrapped.set_task(self.tasks[self.task_index])
        observation, info = self.env.reset(seed=seed, options=options)
        return observation, {**info, "task_index": self.task_index}


class TaskEncodingWrapper(gym.ObservationWrapper):
    """Observation = the env's observation followed by ``encode_task(get_task())`` (encoded at each reset).

    :param env: an env with the task protocol and ``task_encoding_size`` / ``encode_task`` on its
        unwrapped env, and a 1-D ``Box`` observation space.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        check_task_protocol(env)
        unwrapped = env.unwrapped
        if not callable(getattr(unwrapped, "encode_task", None)) or not hasattr(unwrapped, "task_encoding_size"):
            raise TaskProtocolError(
                f"{type(unwrapped).__name__} has no task encoding: an oracle needs the unwrapped env to define "
                "task_encoding_size (int) and encode_task(task) -> np.ndarray of that length."
            )
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"TaskEncodingWrapper needs a 1-D Box observation space, got {space}.")
        self.encoding_size = int(unwrapped.task_encoding_size)
        self._encoding = np.zeros(self.encoding_size, dtype=np.float32)  # set at every reset
        infinite = np.full(self.encoding_size, np.inf, dtype=np.float32)
        self.observation_space = spaces.Box(
            low=np.concatenate([space.low.astype(np.float32), -infinite]),
            high=np.concatenate([space.high.astype(np.float32), infinite]),
            dtype=np.float32,
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # A task holds for whole episodes (set_task acts on the following ones), so it is encoded once per
        # reset, not at every step.
        observation, info = self.env.reset(seed=seed, options=options)
        self._encoding = self.encoding()
        return self.observation(observation), info

    def encoding(self) -> np.ndarray:
        """The current task's encoding, checked against ``task_encoding_size``."""
        unwrapped = self.env.unwrapped
        encoding = np.asarray(unwrapped.encode_task(unwrapped.get_task()), dtype=np.float32)
        if encoding.shape != (self.encoding_size,):
            raise ValueError(
                f"{type(unwrapped).__name__}.encode_task returned shape {encoding.shape}; "
                f"task_encoding_size says ({self.encoding_size},)."
            )
        return encoding

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(observation, dtype=np.float32), self._encoding])
