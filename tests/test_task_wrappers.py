"""The oracle's wrappers: the task encoding is appended exactly, spaces stay consistent, tasks are drawn."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper, TaskSetWrapper
from sb3_pearl.common.tasks import TaskProtocolError


@pytest.fixture(params=envs.ENV_IDS)
def env_id(request) -> str:
    return request.param


def test_encoding_is_appended_exactly_and_the_space_holds_it(env_id):
    base = gym.make(env_id)
    wrapped = TaskEncodingWrapper(gym.make(env_id))
    unwrapped = wrapped.unwrapped
    size = unwrapped.task_encoding_size
    assert wrapped.observation_space.shape == (base.observation_space.shape[0] + size,)
    np.testing.assert_array_equal(wrapped.observation_space.low[:-size], base.observation_space.low)
    for task in unwrapped.sample_tasks(2, seed=3):
        wrapped.unwrapped.set_task(task)
        base.unwrapped.set_task(task)
        observation, _ = wrapped.reset(seed=5)
        base_observation, _ = base.reset(seed=5)
        action = wrapped.action_space.sample()
        next_observation, *_ = wrapped.step(action)
        base_next, *_ = base.step(action)
        encoding = unwrapped.encode_task(task)
        assert encoding.shape == (size,) and encoding.dtype == np.float32
        for ours, theirs in ((observation, base_observation), (next_observation, base_next)):
            assert ours.dtype == np.float32 and wrapped.observation_space.contains(ours)
            np.testing.assert_array_equal(ours[:-size], theirs)
            np.testing.assert_array_equal(ours[-size:], encoding)


def test_distinct_tasks_have_distinct_encodings(env_id):
    env = gym.make(env_id).unwrapped
    encodings = np.stack([env.encode_task(task) for task in env.sample_tasks(20, seed=0)])
    assert len(np.unique(encodings, axis=0)) == 20


def test_racer_encoding_ignores_the_order_of_a_markers_components():
    env = gym.make("SocialRL/Racer-v0").unwrapped
    task = {"mu": np.array([[0.1, 0.5], [0.6, 0.2], [0.3, 0.4]]), "sigma": np.full((3, 2), 0.005),
            "n_components": np.array([2, 2, 1])}  # fmt: skip
    swapped = {**task, "mu": task["mu"][:, ::-1].copy()}
    swapped["mu"][2] = task["mu"][2]  # marker 2 uses only its first component
    np.testing.assert_array_equal(env.encode_task(task), env.encode_task(swapped))
    slots = env.encode_task(task).reshape(3, 2, 3)
    np.testing.assert_allclose(slots[1, :, 1], [0.2, 0.6])  # sorted by mu
    np.testing.assert_array_equal(slots[2, 1], 0)  # the unused slot


def test_non_linear_gaze_encoding_holds_the_mlp():
    env = gym.make("SocialRL/GazeControlNonLinear-v0").unwrapped
    task = env.sample_tasks(1, seed=1)[0]
    encoding = env.encode_task(task)
    first = encoding[: 4 * 6].reshape(4, 6)
    width = task["weights"][0].shape[1]
    np.testing.assert_allclose(first[:3, :width], task["weights"][0], rtol=1e-6)
    np.testing.assert_allclose(first[3, :width], task["biases"][0], rtol=1e-6)
    flags = encoding[-6:].reshape(3, 2)
    n_hidden = len(task["weights"]) - 1
    np.testing.assert_array_equal(flags[:, 0], np.arange(3) < n_hidden)
    np.testing.assert_array_equal(flags[:n_hidden, 1], task["sigmoid"])


def test_task_set_wrapper_draws_from_its_tasks_reproducibly():
    tasks = gym.make("SocialRL/PointRobot-v0").unwrapped.sample_tasks(5, seed=0)

    def drawn(seed: int) -> list[int]:
        env = TaskSetWrapper(gym.make("SocialRL/PointRobot-v0"), tasks, seed=seed)
        indices = []
        for _ in range(30):
            _, info = env.reset()
            indices.append(info["task_index"])
            np.testing.assert_array_equal(env.unwrapped.get_task(), tasks[info["task_index"]])
        return indices

    assert drawn(1) == drawn(1) and drawn(1) != drawn(2)
    assert set(drawn(1)) == set(range(5))


def test_wrappers_reject_envs_they_cannot_serve():
    with pytest.raises(TaskProtocolError, match="task protocol"):
        TaskEncodingWrapper(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="at least one task"):
        TaskSetWrapper(gym.make("SocialRL/PointRobot-v0"), [])

    env = gym.make("SocialRL/PointRobot-v0")
    env.unwrapped.__class__ = type("PlainPointRobot", (env.unwrapped.__class__,), {"encode_task": None})
    with pytest.raises(TaskProtocolError, match="no task encoding"):
        TaskEncodingWrapper(env)
