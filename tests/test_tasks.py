"""The task protocol checker and the derived task seeds."""

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.common.tasks import TaskProtocolError, check_task_protocol, derive_task_seeds


def test_protocol_is_found_through_wrappers_and_vec_envs(point_env):
    check_task_protocol(point_env)
    check_task_protocol(gym.wrappers.RecordEpisodeStatistics(point_env))
    check_task_protocol(DummyVecEnv([lambda: gym.make("SocialRL/PointRobot-v0")]))


def test_missing_methods_are_named():
    with pytest.raises(TaskProtocolError, match="'sample_tasks', 'set_task', 'get_task'"):
        check_task_protocol(gym.make("Pendulum-v1"))
    with pytest.raises(TaskProtocolError, match="missing 'sample_tasks'"):
        check_task_protocol(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))


def test_derived_seeds_are_deterministic_and_distinct():
    assert derive_task_seeds(0) == derive_task_seeds(0)
    train_seed, test_seed = derive_task_seeds(0)
    assert train_seed != test_seed
    assert derive_task_seeds(1) != derive_task_seeds(0)
