"""The point robot: dynamics, reward, task protocol and bad arguments."""

import gymnasium as gym
import numpy as np
import pytest

from envs.point_robot import PointRobotEnv


def test_reward_is_minus_distance_after_a_clipped_move():
    env = PointRobotEnv()
    env.set_task(np.array([1.0, 1.0]))
    env.reset(seed=0)
    env._position = np.array([0.0, 0.0])
    obs, reward, terminated, truncated, info = env.step(np.array([5.0, -0.5]))
    np.testing.assert_allclose(obs, [0.1, -0.05], rtol=1e-6)
    expected = -np.hypot(0.9, 1.05)
    assert reward == pytest.approx(expected)
    assert info["reward_components"]["distance"] == pytest.approx(-expected)
    assert not terminated and not truncated


def test_episode_lasts_20_steps_and_task_persists_across_reset():
    env = gym.make("SocialRL/PointRobot-v0")
    goal = env.unwrapped.sample_tasks(1, seed=3)[0]
    env.unwrapped.set_task(goal)
    for _ in range(2):
        env.reset()
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            done = terminated or truncated
        assert steps == 20
        np.testing.assert_array_equal(env.unwrapped.get_task(), goal)


def test_sample_tasks_is_a_pure_function_of_the_seed():
    env = PointRobotEnv()
    first, again, other = env.sample_tasks(5, 1), env.sample_tasks(5, 1), env.sample_tasks(5, 2)
    np.testing.assert_array_equal(np.stack(first), np.stack(again))
    assert not np.allclose(np.stack(first), np.stack(other))
    assert np.all(np.abs(np.stack(first)) <= 1.0)


def test_bad_arguments_are_errors():
    with pytest.raises(ValueError, match="max_step must be a finite number > 0"):
        PointRobotEnv(max_step=-0.1)
    for value in (True, "0.1"):
        with pytest.raises(ValueError, match=f"max_step must be a finite number > 0, got {value!r}"):
            PointRobotEnv(max_step=value)
    with pytest.raises(ValueError, match="shape \\(2,\\)"):
        PointRobotEnv().set_task(np.zeros(3))
    with pytest.raises(ValueError, match="render_mode"):
        PointRobotEnv(render_mode="human")
