"""Checks shared by every registered ``SocialRL/*`` environment: API, spaces, seeding, task protocol, rendering;
then the env configs: the checkers of ``envs.config`` and how the configured envs take their constants."""

from __future__ import annotations

import dataclasses
import inspect
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs import config as checks
from envs.gaze_control import GazeControlConfig, GazeControlEnv, GazeControlNonLinearConfig, GazeControlNonLinearEnv
from envs.social_navigation import SocialNavigationConfig, SocialNavigationEnv
from sb3_pearl.common.tasks import check_task_protocol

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


# -- the checkers of envs.config ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("check", "expected"),
    [
        (lambda: checks.finite_number("x", 3), 3.0),
        (lambda: checks.finite_number("x", np.float32(0.5), 0, 1), 0.5),
        (lambda: checks.finite_number("x", None, 0, none_means="the default"), None),
        (lambda: checks.probability("p", 1), 1.0),
        (lambda: checks.integer("n", 5.0), 5),
        (lambda: checks.integer("n", np.int64(0), 0), 0),
        (lambda: checks.number_pair("size", [15, 10], 0, low_open=True), (15.0, 10.0)),
        (lambda: checks.integer_pair("grid", np.array([7.0, 7.0])), (7, 7)),
        (lambda: checks.interval("range", [0, 2], 0, 15), (0.0, 2.0)),
        (lambda: checks.interval("range", (2.0, 5.0), 1, integers=True), (2, 5)),
        (lambda: checks.point_in_box("start", [14, 5], (0.3, 0.3), (14.7, 9.7)), (14.0, 5.0)),
        (lambda: checks.one_of("kind", "raw", ("raw", "scaled")), "raw"),
        (lambda: checks.boolean("flag", np.bool_(True)), True),
    ],
)
def test_checkers_return_the_value_normalised(check, expected):
    value = check()
    assert value == expected and type(value) is type(expected)
    if isinstance(value, tuple):
        assert [type(v) for v in value] == [type(v) for v in expected]


@pytest.mark.parametrize(
    ("check", "message"),
    [
        (lambda: checks.finite_number("x", float("nan")), "x must be a finite number, got nan."),
        (lambda: checks.finite_number("x", True), "x must be a finite number, got True."),
        (lambda: checks.finite_number("x", "1"), "x must be a finite number, got '1'."),
        (lambda: checks.finite_number("x", 0.0, 0, low_open=True), "x must be a finite number > 0, got 0.0."),
        (lambda: checks.finite_number("x", -1, 0), "x must be a finite number >= 0, got -1."),
        (
            lambda: checks.finite_number("angle", 200, 0, 180, low_open=True, unit="degrees"),
            "angle must be a finite number in (0, 180] degrees, got 200.",
        ),
        (
            lambda: checks.finite_number("scale", 0, 0, low_open=True, none_means="the diagonal"),
            "scale must be a finite number > 0 or None (the diagonal), got 0.",
        ),
        (lambda: checks.probability("p", 1.5), "p must be a probability in [0, 1], got 1.5."),
        (
            lambda: checks.integer("n", 2.5, why="the scene needs humans"),
            "n must be an integer >= 1 (the scene needs humans), got 2.5.",
        ),
        (lambda: checks.integer("n", True), "n must be an integer >= 1, got True."),
        (lambda: checks.number_pair("size", (1.0,), 0), "size must be two finite numbers >= 0, got (1.0,)."),
        (lambda: checks.number_pair("size", "ab"), "size must be two finite numbers, got 'ab'."),
        (lambda: checks.integer_pair("grid", (0, 7)), "grid must be two integers >= 1, got (0, 7)."),
        (
            lambda: checks.interval("range", (0, 20), 0, 15, why="inside the room"),
            "range must be finite numbers (low, high) with 0 <= low <= high <= 15 (inside the room), got (0, 20).",
        ),
        (
            lambda: checks.interval("range", (1, 0.5), 0, low_open=True),
            "range must be finite numbers (low, high) with 0 < low <= high, got (1, 0.5).",
        ),
        (
            lambda: checks.interval("range", (1, 2.5), 1, integers=True),
            "range must be integers (low, high) with 1 <= low <= high, got (1, 2.5).",
        ),
        (
            lambda: checks.point_in_box("start", (20, 5), (0, 0), (15, 10)),
            "start must be a point (x, y) in [0, 15] x [0, 10], got (20, 5).",
        ),
        (lambda: checks.one_of("kind", "x", ("raw", "scaled")), "kind must be one of raw, scaled, got 'x'."),
        (lambda: checks.boolean("flag", "false"), "flag must be True or False, got 'false'."),
    ],
)
def test_checkers_say_what_was_wrong_and_what_is_allowed(check, message):
    with pytest.raises(ValueError) as error:
        check()
    assert str(error.value) == message


# -- the configured envs ------------------------------------------------------------------------------------
# (env id, env class, config class, some non-default constants)
CONFIGURED = [
    (
        "SocialRL/SocialNavigation-v0",
        SocialNavigationEnv,
        SocialNavigationConfig,
        {"n_humans": 3, "observation": "scaled", "clip_social": True, "goal_y_range": [2, 8]},
    ),
    (
        "SocialRL/GazeControl-v0",
        GazeControlEnv,
        GazeControlConfig,
        {"n_people_range": [3, 4], "movement_penalty": "action", "landmark_grid": (5, 6)},
    ),
    (
        "SocialRL/GazeControlNonLinear-v0",
        GazeControlNonLinearEnv,
        GazeControlNonLinearConfig,
        {
            "hidden_layers_range": (2, 2),
            "sigmoid_probability": 0.3,
            "jitter_std": (0.02, 0.0),
            "task_encoding": "values",
        },
    ),
]


@pytest.fixture(params=CONFIGURED, ids=[env_id for env_id, *_ in CONFIGURED])
def configured(request):
    return request.param


def test_the_constructor_takes_exactly_the_config_fields_with_the_config_defaults(configured):
    env_id, env_class, config_class, _ = configured
    assert load_env_creator(envs._ENVIRONMENTS[env_id][0]) is env_class
    # What gymnasium.make and the training scripts' env_arguments see: the class's signature.
    parameters = inspect.signature(env_class).parameters
    fields = dataclasses.fields(config_class)
    assert list(parameters) == [field.name for field in fields] + ["render_mode", "config"]
    assert all(parameter.kind is inspect.Parameter.KEYWORD_ONLY for parameter in parameters.values())
    defaults = config_class()
    for field in fields:
        assert parameters[field.name].default == field.default == getattr(defaults, field.name), field.name
    assert parameters["render_mode"].default is None and parameters["config"].default is None
    assert env_class().config == defaults


def test_an_env_built_from_a_config_equals_one_built_from_keywords(configured):
    env_id, env_class, config_class, constants = configured
    from_keywords = env_class(**constants)
    config = config_class(**constants)
    from_config = env_class(config=config)
    through_make = gym.make(env_id, config=config)
    overriding = env_class(config=config_class(), **constants)  # keywords replace the config's fields
    for env in (from_config, through_make.unwrapped, overriding):
        assert env.config == from_keywords.config == config
    assert from_config.config is config
    assert tasks_equal(from_keywords.sample_tasks(3, seed=4), from_config.sample_tasks(3, seed=4))
    expected = rollout(from_keywords, seed=6, n_steps=40)
    for env in (from_config, through_make, overriding):
        observations, rewards = rollout(env, seed=6, n_steps=40)
        np.testing.assert_array_equal(observations, expected[0])
        np.testing.assert_array_equal(rewards, expected[1])
    assert not np.array_equal(expected[0], rollout(env_class(), seed=6, n_steps=40)[0])


def test_configs_are_frozen_normalised_values(configured):
    _, _, config_class, constants = configured
    config = config_class(**constants)
    name = next(iter(constants))
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(config, name, constants[name])
    as_lists = {key: list(value) if isinstance(value, tuple) else value for key, value in constants.items()}
    assert config_class(**as_lists) == config and hash(config_class(**as_lists)) == hash(config)
    assert dataclasses.replace(config, **{name: getattr(config_class(), name)}) != config
    assert pickle.loads(pickle.dumps(config)) == config


def test_a_config_of_another_class_or_an_unknown_keyword_is_refused(configured):
    _, env_class, config_class, _ = configured
    other = GazeControlConfig() if config_class is not GazeControlConfig else GazeControlNonLinearConfig()
    with pytest.raises(TypeError, match=f"config must be a {config_class.__name__}, got {type(other).__name__}"):
        env_class(config=other)
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['n_robots'\]"):
        env_class(n_robots=2)
