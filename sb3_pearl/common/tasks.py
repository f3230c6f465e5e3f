"""The task protocol: how PEARL reaches an environment's reward functions.

Any gymnasium env can be meta-trained if its *unwrapped* env has

- ``sample_tasks(n, seed) -> list[task]``: a pure function of ``seed``;
- ``set_task(task)``: the task for the following episodes, persisting across ``reset()``;
- ``get_task() -> task``.

An env whose benchmark fixes a separate held-out set (Meta-World) may also define
``sample_test_tasks(n, seed) -> list[task]``; the meta-test tasks are then drawn from it.

This module checks the protocol (through gymnasium wrappers and SB3 VecEnvs) and derives the seeds of
the meta-training and meta-test task sets from one ``task_seed``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

TASK_PROTOCOL_METHODS = ("sample_tasks", "set_task", "get_task")
# Optional: a benchmark with its own held-out task set (Meta-World's test tasks) draws the meta-test
# tasks with this method instead of sample_tasks.
TEST_TASKS_METHOD = "sample_test_tasks"


class TaskProtocolError(TypeError):
    """Raised when an environment lacks the task protocol PEARL needs."""


def _missing_methods(target: Any) -> list[str]:
    return [name for name in TASK_PROTOCOL_METHODS if not callable(getattr(target, name, None))]


def check_task_protocol(env: gym.Env | VecEnv) -> None:
    """Raise :class:`TaskProtocolError` naming the protocol methods that ``env`` lacks.

    ``env`` may be a gymnasium env (wrapped or not: the unwrapped env is checked) or an SB3 ``VecEnv``
    (every sub-environment is checked through ``get_attr``, which reaches through wrappers).
    """
    if isinstance(env, VecEnv):
        missing = []
        for name in TASK_PROTOCOL_METHODS:
            try:
                methods = env.get_attr(name)
            except AttributeError:
                missing.append(name)
                continue
            if not all(callable(method) for method in methods):
                missing.append(name)
        description = f"{type(env).__name__} of {env.num_envs} env(s)"
    else:
        missing = _missing_methods(env.unwrapped)
        description = type(env.unwrapped).__name__
    if missing:
        raise TaskProtocolError(
            f"The environment {description} does not implement the task protocol: missing "
            f"{', '.join(repr(m) for m in missing)}. PEARL needs the unwrapped env to define "
            "sample_tasks(n, seed) -> list, set_task(task) and get_task() (see sb3_pearl.common.tasks)."
        )


def derive_task_seeds(task_seed: int) -> tuple[int, int]:
    """Return ``(train_seed, test_seed)``: two distinct seeds derived deterministically from ``task_seed``.

    The meta-training tasks are ``sample_tasks(n_train_tasks, train_seed)`` and the held-out meta-test
    tasks ``sample_tasks(n_test_tasks, test_seed)``; using separate derived seeds keeps the two sets
    different while both remain pure functions of ``task_seed``.
    """
    train_sequence, test_sequence = np.random.SeedSequence(task_seed).spawn(2)
    train_seed = int(train_sequence.generate_state(1, dtype=np.uint32)[0])
    test_seed = int(test_sequence.generate_state(1, dtype=np.uint32)[0])
    return train_seed, test_seed


def sample_task_sets(env: gym.Env | VecEnv, n_train_tasks: int, n_test_tasks: int, task_seed: int) -> tuple[list, list]:
    """The meta-training and meta-test task lists of ``task_seed``: every algorithm's task sets.

    ``env`` is a gymnasium env (its unwrapped env draws) or a VecEnv (its first sub-env draws)."""
    train_seed, test_seed = derive_task_seeds(task_seed)
    return draw_tasks(env, n_train_tasks, train_seed, "train"), draw_tasks(env, n_test_tasks, test_seed, "test")


def held_out_task_set(env: gym.Env | VecEnv, n_test_tasks: int, task_seed: int) -> list:
    """The meta-test tasks of ``task_seed`` alone (they do not depend on the training tasks)."""
    return draw_tasks(env, n_test_tasks, derive_task_seeds(task_seed)[1], "test")


def draw_tasks(env: gym.Env | VecEnv, n_tasks: int, seed: int, name: str) -> list:
    """``sample_tasks(n_tasks, seed)`` of ``env`` (for the ``"test"`` set ``sample_test_tasks`` where the
    env has that optional method), checked to hold ``n_tasks`` tasks."""
    method = TEST_TASKS_METHOD if name == "test" and has_method(env, TEST_TASKS_METHOD) else "sample_tasks"
    if isinstance(env, VecEnv):
        tasks = list(env.env_method(method, n_tasks, seed, indices=0)[0])
    else:
        tasks = list(getattr(env.unwrapped, method)(n_tasks, seed))
    if len(tasks) != n_tasks:
        raise ValueError(f"{method}({n_tasks}, seed) returned {len(tasks)} {name} tasks, expected {n_tasks}.")
    return tasks


def has_method(env: gym.Env | VecEnv, name: str) -> bool:
    """Whether the unwrapped env (a VecEnv's first sub-env) has a method ``name``."""
    if isinstance(env, VecEnv):
        return bool(env.has_attr(name)) and callable(env.get_attr(name, indices=0)[0])
    return callable(getattr(env.unwrapped, name, None))
