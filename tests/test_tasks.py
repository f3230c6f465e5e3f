"""The task protocol checker and the derived task seeds."""

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.common.tasks import (
    TaskProtocolError,
    check_task_protocol,
    derive_task_seeds,
    held_out_task_set,
    sample_task_sets,
)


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


class HeldOutSetEnv(gym.Wrapper):
    """The point robot with a benchmark-style held-out set: test tasks come from ``sample_test_tasks``."""

    def sample_test_tasks(self, n: int, seed: int) -> list:
        return [("held-out", seed, index) for index in range(n)]


@pytest.mark.parametrize("vectorised", [False, True])
def test_an_env_with_its_own_test_set_gives_the_meta_test_tasks(vectorised):
    def make():
        env = gym.make("SocialRL/PointRobot-v0")
        env.unwrapped.sample_test_tasks = HeldOutSetEnv.sample_test_tasks.__get__(env.unwrapped)
        return env

    env = DummyVecEnv([make]) if vectorised else make()
    train, test = sample_task_sets(env, 3, 2, task_seed=0)
    train_seed, test_seed = derive_task_seeds(0)
    assert test == [("held-out", test_seed, 0), ("held-out", test_seed, 1)]
    expected_train = gym.make("SocialRL/PointRobot-v0").unwrapped.sample_tasks(3, train_seed)
    assert [list(task) for task in train] == [list(task) for task in expected_train]
    assert held_out_task_set(env, 2, task_seed=0) == test


def test_without_a_test_set_both_sets_come_from_sample_tasks():
    env = gym.make("SocialRL/PointRobot-v0")
    train, test = sample_task_sets(env, 2, 2, task_seed=0)
    test_seed = derive_task_seeds(0)[1]
    assert [list(task) for task in test] == [list(task) for task in env.unwrapped.sample_tasks(2, test_seed)]
    assert len(train) == 2
