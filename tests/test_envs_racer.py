"""Racer: torus geometry, RBF observations, the task reward and constructor errors."""

from __future__ import annotations

import numpy as np
import pytest

from envs.racer import MAX_TORUS_DISTANCE, RacerEnv, racer_reward, torus_distance

ONE_COMPONENT = {
    "mu": np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.6]]),
    "sigma": np.full((3, 2), 0.005),
    "n_components": np.array([1, 1, 1]),
}


def test_spaces_match_the_paper():
    env = RacerEnv()
    assert env.observation_space.shape == (120,)
    assert env.action_space.shape == (1,)


def test_torus_distance_wraps_around_both_axes():
    assert torus_distance(np.array([0.95, 0.5]), np.array([0.05, 0.5])) == pytest.approx(0.1)
    assert torus_distance(np.array([0.5, 0.02]), np.array([0.5, 0.98])) == pytest.approx(0.04)
    assert torus_distance(np.array([0.02, 0.02]), np.array([0.98, 0.98])) == pytest.approx(np.hypot(0.04, 0.04))
    assert torus_distance(np.array([0.0, 0.0]), np.array([0.5, 0.5])) == pytest.approx(MAX_TORUS_DISTANCE)


def test_step_moves_at_constant_speed_and_wraps():
    env = RacerEnv()
    env.reset(seed=0)
    env.set_state(position=(0.99, 0.5), heading=0.0)
    env.step(np.array([0.0], dtype=np.float32))
    np.testing.assert_allclose(env._position, [0.01, 0.5], atol=1e-12)
    env.step(np.array([1.0], dtype=np.float32))  # turn left by 0.4 rad, then drive
    assert env._heading == pytest.approx(0.4)
    np.testing.assert_allclose(env._position, [0.01 + 0.02 * np.cos(0.4), 0.5 + 0.02 * np.sin(0.4)], atol=1e-12)


def test_info_distances_are_wrapped_distances_to_the_markers():
    env = RacerEnv()
    env.reset(seed=0)
    env.set_state(position=(0.93, 0.75), heading=0.0)  # drives to (0.95, 0.75): 0.3 from marker 0 across the wrap
    _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    distances = info["reward_components"]["distances"]
    assert distances[0] == pytest.approx(0.3)
    assert distances[1] == pytest.approx(0.2)
    assert distances[2] == pytest.approx(np.hypot(0.45, 0.5))


def test_reward_is_one_on_the_preferred_rings_and_ignores_unused_components():
    env = RacerEnv()
    env.set_task(ONE_COMPONENT)
    assert racer_reward(np.array([0.1, 0.2, 0.3]), env._mu, -1.0 / env._neg_inv_sigma) == pytest.approx(1.0)
    # 0.6 is the second (unused) component of every marker: it must not count.
    assert racer_reward(np.array([0.6, 0.6, 0.6]), env._mu, -1.0 / env._neg_inv_sigma) < 1e-6
    two = {**ONE_COMPONENT, "n_components": np.array([2, 2, 2])}
    env.set_task(two)
    assert racer_reward(np.array([0.6, 0.6, 0.6]), env._mu, -1.0 / env._neg_inv_sigma) == pytest.approx(1.0)


def test_env_reward_matches_the_formula_on_a_hand_built_state():
    env = RacerEnv()
    task = env.sample_tasks(1, seed=3)[0]
    env.set_task(task)
    env.reset(seed=0)
    env.set_state(position=(0.4, 0.6), heading=np.pi / 2)
    _, reward, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    d = torus_distance(np.array([0.4, 0.62]), env.markers)
    expected = np.mean(
        [
            max(np.exp(-((d[k] - task["mu"][k, j]) ** 2) / task["sigma"][k, j]) for j in range(task["n_components"][k]))
            for k in range(3)
        ]
    )
    assert reward == pytest.approx(expected)
    np.testing.assert_allclose(info["reward_components"]["distances"], d)


def test_observation_is_separable_wrapped_rbfs():
    env = RacerEnv()
    observation = env.set_state(position=(0.05, 0.05), heading=0.0)
    assert observation[0] == pytest.approx(1.0)  # centre (0.05, 0.05)
    assert observation[10 * 9 + 0] == pytest.approx(np.exp(-0.5))  # centre (0.95, 0.05), 0.1 away across the wrap
    assert observation[1] == pytest.approx(np.exp(-0.5))  # centre (0.05, 0.15)
    assert observation[100] == pytest.approx(1.0)  # heading 0
    assert observation[119] == pytest.approx(np.exp(-0.5))  # heading 2 pi 19 / 20, one spacing away
    x, y = np.meshgrid((np.arange(10) + 0.5) / 10, (np.arange(10) + 0.5) / 10, indexing="ij")
    position = np.array([0.37, 0.81])
    dx = np.minimum(np.abs(position[0] - x), 1 - np.abs(position[0] - x))
    dy = np.minimum(np.abs(position[1] - y), 1 - np.abs(position[1] - y))
    observation = env.set_state(position=position, heading=1.0)
    np.testing.assert_allclose(observation[:100], np.exp(-(dx**2 + dy**2) / (2 * 0.1**2)).ravel(), rtol=1e-5)


def test_sampled_tasks_follow_the_paper_ranges():
    tasks = RacerEnv().sample_tasks(200, seed=0)
    counts = np.array([t["n_components"] for t in tasks])
    mu = np.array([t["mu"] for t in tasks])
    sigma = np.array([t["sigma"] for t in tasks])
    assert set(np.unique(counts)) == {1, 2}
    assert mu.min() >= 0 and mu.max() <= 0.7
    assert sigma.min() >= 0.001 and sigma.max() <= 0.01


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"speed": -0.1}, "speed must be a finite number > 0"),
        ({"max_components": 0}, "max_components"),
        ({"markers": np.zeros((0, 2))}, "markers must have shape"),
        ({"markers": [(1.5, 0.2)]}, "unit square"),
        ({"mu_range": (0.5, 0.1)}, "mu_range"),
        ({"sigma_range": (0.0, 0.01)}, "sigma_range"),
        ({"n_heading_rbfs": 1}, "n_heading_rbfs"),
        ({"speed": True}, "speed must be a finite number > 0, got True"),
        ({"mu_range": [0.5]}, r"mu_range must be finite numbers \(low, high\)"),
        ({"mu_range": (0.0, 3.0)}, r"low <= high <= 0.707.* \(distances on the unit torus"),
        ({"sigma_range": (0.001, float("inf"))}, "sigma_range must be finite numbers"),
    ],
)
def test_bad_constructor_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RacerEnv(**kwargs)


def test_set_task_rejects_bad_shapes_and_counts():
    env = RacerEnv()
    with pytest.raises(ValueError, match="shape"):
        env.set_task({**ONE_COMPONENT, "mu": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="n_components"):
        env.set_task({**ONE_COMPONENT, "n_components": np.array([0, 1, 3])})
    with pytest.raises(ValueError, match="positive"):
        env.set_task({**ONE_COMPONENT, "sigma": np.zeros((3, 2))})
