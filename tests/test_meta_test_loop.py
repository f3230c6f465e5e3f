"""The one meta-test loop (sb3_pearl.common.evaluation.meta_test): waves, seeds and result shapes."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401
from sb3_pearl.common.evaluation import POLICY, meta_test
from sb3_pearl.common.tasks import TaskProtocolError

POINT = "SocialRL/PointRobot-v0"


def vec_env(width: int) -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.make(POINT) for _ in range(width)])


def recording_wave(calls: list):
    """A wave that scores each sub-env by (its task's first goal coordinate, its seed) and records the call."""

    def evaluate_wave(env, seed):
        tasks = env.env_method("get_task")
        calls.append((len(tasks), seed))
        seeds = [np.nan if seed is None else seed + index for index in range(env.num_envs)]
        returns = np.array([[float(np.ravel(task)[0]), seeds[index]] for index, task in enumerate(tasks)])
        return {POLICY: (returns, np.ones_like(returns, dtype=np.int64))}

    return evaluate_wave


@pytest.mark.parametrize("width", [1, 3, 7])
def test_task_i_gets_seed_plus_i_whatever_the_width(width):
    tasks = gym.make(POINT).unwrapped.sample_tasks(7, 0)
    calls = []
    returns, lengths = meta_test(vec_env(width), tasks, recording_wave(calls), n_eval_episodes=2, seed=100)[POLICY]
    assert returns.shape == lengths.shape == (7, 2)
    np.testing.assert_array_equal(returns[:, 1], 100 + np.arange(7))
    np.testing.assert_array_equal(returns[:, 0], [float(np.ravel(task)[0]) for task in tasks])
    assert [seed for _, seed in calls] == list(range(100, 107, width))


def test_a_partial_last_wave_keeps_only_its_tasks():
    tasks = gym.make(POINT).unwrapped.sample_tasks(5, 1)
    returns, _ = meta_test(vec_env(3), tasks, recording_wave([]), n_eval_episodes=2, seed=None)[POLICY]
    assert returns.shape == (5, 2) and np.isnan(returns[:, 1]).all()


def test_bad_input_is_refused():
    tasks = gym.make(POINT).unwrapped.sample_tasks(2, 0)
    with pytest.raises(ValueError, match="n_eval_episodes must be >= 1, got 0"):
        meta_test(vec_env(1), tasks, recording_wave([]), n_eval_episodes=0)
    with pytest.raises(TaskProtocolError, match="does not implement the task protocol"):
        meta_test(gym.make("Pendulum-v1"), tasks, recording_wave([]))
