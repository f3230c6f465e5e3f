"""PEARL's MuJoCo task families (envs/mujoco_tasks.py): API, task protocol, the rewards against the simulator's
state, the original's constants, and a tiny PEARL run. Skipped when MuJoCo is not installed."""

from __future__ import annotations

import pickle
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mujoco", reason='the PEARLMujoco/* envs need MuJoCo: pip install -e ".[mujoco]"')

from conftest import TINY_BENCHMARK_PEARL
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs.mujoco_tasks import HORIZON, AntDirEnv, AntGoalEnv, HalfCheetahDirEnv, HalfCheetahVelEnv
from sb3_pearl import PEARL, check_task_protocol
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper

# env id -> (class, observation size, task encoding size)
FAMILIES = {
    "PEARLMujoco/HalfCheetahVel-v0": (HalfCheetahVelEnv, 17, 1),
    "PEARLMujoco/HalfCheetahDir-v0": (HalfCheetahDirEnv, 17, 1),
    "PEARLMujoco/AntDir-v0": (AntDirEnv, 27, 2),
    "PEARLMujoco/AntGoal-v0": (AntGoalEnv, 107, 2),
}


@pytest.fixture(params=sorted(FAMILIES))
def env_id(request) -> str:
    return request.param


def tasks_equal(a, b) -> bool:
    """Equality of task lists whose tasks are numbers or arrays."""
    return len(a) == len(b) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b, strict=True))


def rollout(env: gym.Env, seed: int, n_steps: int, action_seed: int = 0):
    """Observations and rewards of ``n_steps`` random actions from ``reset(seed)`` (stops at an episode end)."""
    actions = np.random.default_rng(action_seed).uniform(-1, 1, size=(n_steps, *env.action_space.shape))
    observations, rewards = [env.reset(seed=seed)[0]], []
    for action in actions.astype(np.float32):
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards)


def test_the_ids_are_registered_with_the_original_horizon():
    assert set(FAMILIES) <= set(envs.BENCHMARK_ENV_IDS)
    assert not set(FAMILIES) & set(envs.ENV_IDS)  # test_envs_common must not need MuJoCo
    for env_id, (env_class, _, _) in FAMILIES.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == HORIZON == 200
        assert gym.envs.registration.load_env_creator(spec.entry_point) is env_class


def test_gymnasium_and_sb3_env_checkers_pass(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        gymnasium_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env)
    check_task_protocol(env)


def test_spaces_are_float32_with_the_documented_sizes(env_id):
    env = gym.make(env_id)
    _, observation_size, _ = FAMILIES[env_id]
    assert env.observation_space.shape == (observation_size,) and env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    observation, _ = env.reset(seed=0)
    assert observation.dtype == np.float32 and env.observation_space.contains(observation)
    observation, *_ = env.step(env.action_space.sample())
    assert observation.dtype == np.float32


def test_episodes_are_truncated_at_the_horizon(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)  # the ant stands: no early termination
    for step in range(1, HORIZON + 1):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated
        assert truncated == (step == HORIZON)


def test_sample_tasks_is_a_pure_function_of_its_seed_and_picklable(env_id):
    env = gym.make(env_id).unwrapped
    tasks = env.sample_tasks(10, seed=11)
    assert len(tasks) == 10 and env.sample_tasks(0, seed=11) == []
    assert tasks_equal(tasks, gym.make(env_id).unwrapped.sample_tasks(10, seed=11))
    assert not tasks_equal(tasks, env.sample_tasks(10, seed=12))
    assert tasks_equal(tasks, pickle.loads(pickle.dumps(tasks)))
    with pytest.raises(ValueError, match="n must be >= 0"):
        env.sample_tasks(-1, seed=0)


def test_set_task_round_trips_persists_across_reset_and_get_task_returns_a_copy(env_id):
    env = gym.make(env_id)
    task = env.unwrapped.sample_tasks(3, seed=5)[2]
    env.unwrapped.set_task(task)
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(5):
            env.step(env.action_space.sample())
        assert tasks_equal([env.unwrapped.get_task()], [task])
    copy = env.unwrapped.get_task()
    if isinstance(copy, np.ndarray):
        copy[...] = 123  # mutating the copy must not change the env's task
    assert tasks_equal([env.unwrapped.get_task()], [task])


def test_the_task_changes_the_reward_not_the_dynamics(env_id):
    env = gym.make(env_id)
    task_a, task_b = env.unwrapped.sample_tasks(2, seed=9)
    env.unwrapped.set_task(task_a)
    observations_a, rewards_a = rollout(env, seed=2, n_steps=30)
    env.unwrapped.set_task(task_b)
    observations_b, rewards_b = rollout(env, seed=2, n_steps=30)
    np.testing.assert_array_equal(observations_a, observations_b)
    assert not np.allclose(rewards_a, rewards_b)


@pytest.mark.parametrize("bad_task", [None, "goal", np.array([np.nan, 0.0]), np.zeros((7, 7)), [1.0, 2.0, 3.0]])
def test_set_task_rejects_malformed_tasks(env_id, bad_task):
    env = gym.make(env_id).unwrapped
    with pytest.raises(ValueError):
        env.set_task(bad_task)
    with pytest.raises(ValueError):
        env.encode_task(bad_task)


def test_encode_task_has_a_fixed_length_and_feeds_the_oracle(env_id):
    env = gym.make(env_id)
    _, observation_size, encoding_size = FAMILIES[env_id]
    assert env.unwrapped.task_encoding_size == encoding_size
    for task in env.unwrapped.sample_tasks(4, seed=3):
        encoding = env.unwrapped.encode_task(task)
        assert encoding.shape == (encoding_size,) and encoding.dtype == np.float32
    oracle = TaskEncodingWrapper(env)
    env.unwrapped.set_task(task)
    observation, _ = oracle.reset(seed=0)
    assert observation.shape == (observation_size + encoding_size,)
    np.testing.assert_array_equal(observation[-encoding_size:], env.unwrapped.encode_task(task))


def test_pickling_keeps_the_constructor_arguments_and_the_task():
    env = HalfCheetahVelEnv(goal_velocity_range=(1.0, 2.0), reset_noise_scale=0.05)
    env.set_task(1.25)
    copy = pickle.loads(pickle.dumps(env))
    assert type(copy) is HalfCheetahVelEnv and copy.get_task() == 1.25
    assert copy.goal_velocity_range == (1.0, 2.0) and copy._reset_noise_scale == 0.05
    assert copy._ctrl_cost_weight == 0.05
    goal_env = AntGoalEnv(goal_radius=1.0)
    goal_env.set_task(np.array([0.5, -0.5]))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(goal_env)).get_task(), [0.5, -0.5])


# -- the rewards, from the simulator's state ----------------------------------------------------------------
def actions(env: gym.Env, n: int = 6) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, size=(n, *env.action_space.shape)).astype(np.float32)


def contact_cost(env: gym.Env) -> float:
    return 5e-4 * float(np.sum(np.square(np.clip(env.unwrapped.data.cfrc_ext, -1, 1))))


def check_step_reward(reward: float, info: dict, expected: float) -> None:
    assert isinstance(reward, float)
    assert reward == pytest.approx(expected, rel=1e-6, abs=1e-9)
    assert reward == pytest.approx(sum(info["reward_components"].values()), rel=1e-12, abs=1e-12)
    assert info["reward_forward"] == info["reward_components"]["task"]


@pytest.mark.parametrize("goal_velocity", [0.3, 2.5])
def test_half_cheetah_velocity_reward_is_minus_the_velocity_error_minus_the_control_cost(goal_velocity):
    env = gym.make("PEARLMujoco/HalfCheetahVel-v0")
    env.unwrapped.set_task(goal_velocity)
    env.reset(seed=0)
    data, dt = env.unwrapped.data, env.unwrapped.dt
    assert dt == pytest.approx(0.05)
    for action in actions(env):
        x_before = float(data.qpos[0])
        _, reward, _, _, info = env.step(action)
        velocity = (float(data.qpos[0]) - x_before) / dt
        check_step_reward(reward, info, -abs(velocity - goal_velocity) - 0.05 * np.sum(np.square(action)))


@pytest.mark.parametrize("direction", [1, -1])
def test_half_cheetah_direction_reward_is_the_velocity_along_the_direction_minus_the_control_cost(direction):
    env = gym.make("PEARLMujoco/HalfCheetahDir-v0")
    env.unwrapped.set_task(direction)
    env.reset(seed=0)
    data, dt = env.unwrapped.data, env.unwrapped.dt
    for action in actions(env):
        x_before = float(data.qpos[0])
        _, reward, _, _, info = env.step(action)
        velocity = (float(data.qpos[0]) - x_before) / dt
        check_step_reward(reward, info, direction * velocity - 0.05 * np.sum(np.square(action)))


@pytest.mark.parametrize("angle", [0.0, np.pi, 0.7])
def test_ant_direction_reward_is_the_velocity_along_the_direction_plus_survival_minus_the_costs(angle):
    env = gym.make("PEARLMujoco/AntDir-v0")
    env.unwrapped.set_task(angle)
    env.reset(seed=0)
    torso, dt = env.unwrapped.data.body("torso"), env.unwrapped.dt
    for action in actions(env):
        xy_before = torso.xpos[:2].copy()
        _, reward, terminated, _, info = env.step(action)
        velocity = (torso.xpos[:2] - xy_before) / dt
        forward = np.cos(angle) * velocity[0] + np.sin(angle) * velocity[1]
        survive = 0.0 if terminated else 1.0
        check_step_reward(reward, info, forward + survive - 0.5 * np.sum(np.square(action)) - contact_cost(env))


def test_ant_goal_reward_is_minus_the_l1_distance_to_the_goal_minus_the_costs():
    env = gym.make("PEARLMujoco/AntGoal-v0")
    goal = np.array([1.5, -2.0])
    env.unwrapped.set_task(goal)
    observation, _ = env.reset(seed=0)
    torso = env.unwrapped.data.body("torso")
    for action in actions(env):
        observation, reward, _, _, info = env.step(action)
        distance = np.sum(np.abs(torso.xpos[:2] - goal))
        check_step_reward(reward, info, -distance - 0.1 * np.sum(np.square(action)) - contact_cost(env))
        assert info["reward_components"]["survive"] == 0.0
    np.testing.assert_allclose(observation[:2], env.unwrapped.data.qpos[:2], rtol=1e-6)  # it sees its position


# -- the task distributions ---------------------------------------------------------------------------------
def test_goal_velocities_are_uniform_in_the_range():
    velocities = np.array(HalfCheetahVelEnv().sample_tasks(2000, seed=0))
    assert velocities.min() >= 0.0 and velocities.max() < 3.0
    assert velocities.mean() == pytest.approx(1.5, abs=0.1)
    narrow = HalfCheetahVelEnv(goal_velocity_range=(1.0, 1.5)).sample_tasks(100, seed=0)
    assert min(narrow) >= 1.0 and max(narrow) < 1.5
    with pytest.raises(ValueError, match="goal_velocity_range"):
        HalfCheetahVelEnv(goal_velocity_range=(2.0, 1.0))


@pytest.mark.parametrize(("env_class", "directions"), [(HalfCheetahDirEnv, {1, -1}), (AntDirEnv, {0.0, np.pi})])
def test_forward_backward_tasks_are_balanced(env_class, directions):
    env = env_class()
    for seed in range(20):
        assert set(env.sample_tasks(2, seed=seed)) == directions  # two tasks: one of each direction
    tasks = env.sample_tasks(7, seed=0)
    assert sorted(tasks.count(d) for d in directions) == [3, 4]
    assert len({tuple(env.sample_tasks(4, seed=seed)) for seed in range(20)}) > 1  # the seed shuffles them


def test_ant_directions_are_uniform_on_the_circle_without_forward_backward():
    angles = np.array(AntDirEnv(forward_backward=False).sample_tasks(2000, seed=0))
    assert angles.min() >= 0 and angles.max() < 2 * np.pi
    assert np.abs(np.mean(np.exp(1j * angles))) < 0.1
    np.testing.assert_allclose(AntDirEnv().encode_task(np.pi / 2), [0.0, 1.0], atol=1e-7)


def test_ant_goals_are_uniform_in_the_disc():
    goals = np.array(AntGoalEnv().sample_tasks(4000, seed=0))
    radii = np.hypot(goals[:, 0], goals[:, 1])
    assert radii.max() <= 3.0
    assert np.mean(radii < 1.5) == pytest.approx(0.25, abs=0.03)  # uniform in area: a quarter within half the radius
    assert np.abs(goals.mean(axis=0)).max() < 0.1


def test_the_original_reward_weights_are_the_defaults():
    assert HalfCheetahVelEnv()._ctrl_cost_weight == HalfCheetahDirEnv()._ctrl_cost_weight == 0.05
    ant_dir, ant_goal = AntDirEnv(), AntGoalEnv()
    assert (ant_dir._ctrl_cost_weight, ant_dir._contact_cost_weight, ant_dir._healthy_reward) == (0.5, 5e-4, 1.0)
    assert ant_dir._terminate_when_unhealthy and ant_dir._healthy_z_range == (0.2, 1.0)
    assert (ant_goal._ctrl_cost_weight, ant_goal._contact_cost_weight, ant_goal._healthy_reward) == (0.1, 5e-4, 0.0)
    assert not ant_goal._terminate_when_unhealthy
    with pytest.raises(TypeError, match="forward_reward_weight is not used"):
        gym.make("PEARLMujoco/AntDir-v0", forward_reward_weight=2.0)


# -- without MuJoCo, and with PEARL -------------------------------------------------------------------------
def test_making_one_without_mujoco_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` now fails as if it were not installed
    monkeypatch.delitem(sys.modules, "envs.mujoco_tasks")
    with pytest.raises(ImportError, match=r'pip install -e "\.\[mujoco\]"'):
        gym.make("PEARLMujoco/HalfCheetahVel-v0")


def test_a_tiny_pearl_run_learns_on_each_family(env_id):
    model = PEARL("RBFContextPolicy", gym.make(env_id), **TINY_BENCHMARK_PEARL)
    model.learn(total_timesteps=60)
    assert model.num_timesteps >= 60
