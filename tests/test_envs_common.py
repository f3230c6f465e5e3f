"""Checks shared by every registered ``SocialRL/*`` environment: API, spaces, seeding, task protocol, rendering."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from sb3_pearl.tasks import check_task_protocol

ENV_IDS = sorted(envs._ENVIRONMENTS)
EPISODE_STEPS = {env_id: steps for env_id, (_, steps) in envs._ENVIRONMENTS.items()}


def tasks_equal(a, b) -> bool:
    """Structural equality of tasks made of arrays, dicts and lists."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(tasks_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(tasks_equal, a, b))
    return np.array_equal(np.asarray(a), np.asarray(b))


def rollout(env: gym.Env, seed: int, n_steps: int, action_seed: int = 0):
    """Observations and rewards of ``n_steps`` random actions from ``reset(seed)``."""
    actions = np.random.default_rng(action_seed).uniform(-1, 1, size=(n_steps, *env.action_space.shape))
    observations, rewards = [env.reset(seed=seed)[0]], []
    for action in actions.astype(np.float32):
        observation, reward, *_ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
    return np.array(observations), np.array(rewards)


@pytest.fixture(params=ENV_IDS)
def env_id(request) -> str:
    return request.param


def test_gymnasium_and_sb3_env_checkers_pass(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        gymnasium_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env)
    check_task_protocol(env)


def test_spaces_are_float32_boxes_with_normalised_actions(env_id):
    env = gym.make(env_id)
    assert isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.dtype == np.float32
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    observation, _ = env.reset(seed=0)
    assert observation.dtype == np.float32 and env.observation_space.contains(observation)


def test_same_seed_and_actions_give_the_same_trajectory(env_id):
    first, second = gym.make(env_id), gym.make(env_id)
    observations_1, rewards_1 = rollout(first, seed=3, n_steps=60)
    observations_2, rewards_2 = rollout(second, seed=3, n_steps=60)
    np.testing.assert_array_equal(observations_1, observations_2)
    np.testing.assert_array_equal(rewards_1, rewards_2)
    observations_3, _ = rollout(first, seed=4, n_steps=60)
    assert not np.array_equal(observations_1, observations_3)


def test_sample_tasks_is_a_pure_function_of_its_seed_and_picklable(env_id):
    env = gym.make(env_id).unwrapped
    tasks = env.sample_tasks(5, seed=11)
    assert len(tasks) == 5 and env.sample_tasks(0, seed=11) == []
    assert tasks_equal(tasks, gym.make(env_id).unwrapped.sample_tasks(5, seed=11))
    assert not tasks_equal(tasks, env.sample_tasks(5, seed=12))
    assert tasks_equal(tasks, pickle.loads(pickle.dumps(tasks)))
    with pytest.raises(ValueError, match="n must be >= 0"):
        env.sample_tasks(-1, seed=0)


def test_task_persists_across_reset_and_get_task_returns_a_copy(env_id):
    env = gym.make(env_id)
    task = env.unwrapped.sample_tasks(3, seed=5)[2]
    env.unwrapped.set_task(task)
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(5):
            env.step(env.action_space.sample())
        assert tasks_equal(env.unwrapped.get_task(), task)
    copy = env.unwrapped.get_task()
    leaf = copy
    while isinstance(leaf, (dict, list)):
        leaf = leaf[next(iter(leaf))] if isinstance(leaf, dict) else leaf[0]
    leaf[...] = 123  # mutating the copy must not change the env's task
    assert tasks_equal(env.unwrapped.get_task(), task)


def test_the_task_changes_the_reward_not_the_dynamics(env_id):
    env = gym.make(env_id)
    task_a, task_b = env.unwrapped.sample_tasks(2, seed=9)
    env.unwrapped.set_task(task_a)
    observations_a, rewards_a = rollout(env, seed=2, n_steps=40)
    env.unwrapped.set_task(task_b)
    observations_b, rewards_b = rollout(env, seed=2, n_steps=40)
    np.testing.assert_array_equal(observations_a, observations_b)
    assert not np.allclose(rewards_a, rewards_b)


@pytest.mark.parametrize("bad_task", [None, "goal", np.array([np.nan, 0.0]), np.zeros((7, 7))])
def test_set_task_rejects_malformed_tasks(env_id, bad_task):
    env = gym.make(env_id).unwrapped
    with pytest.raises(ValueError):
        env.set_task(bad_task)


def test_info_carries_the_raw_reward_components(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert isinstance(reward, float)
    components = info["reward_components"]
    assert isinstance(components, dict) and components
    for value in components.values():
        assert np.all(np.isfinite(value))


def test_episode_length_is_the_registered_one(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    for step in range(1, EPISODE_STEPS[env_id] + 1):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated
        assert truncated == (step == EPISODE_STEPS[env_id])


def test_rgb_array_render_draws_the_scene(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) >= 4  # background plus several drawn things
    assert gym.make(env_id).unwrapped.render() is None


def test_unknown_render_mode_is_rejected(env_id):
    env_class = load_env_creator(envs._ENVIRONMENTS[env_id][0])
    with pytest.raises(ValueError, match="render_mode"):
        env_class(render_mode="human")
