"""The Meta-World ML1 adapter (envs/metaworld_ml1.py): API, the train/test task split, the task rebuilding
Meta-World's own task, success in info, and a tiny PEARL run. Skipped when Meta-World is not installed."""

from __future__ import annotations

import pickle
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("metaworld", reason='the MetaWorldML1/* envs need Meta-World: pip install -e ".[metaworld]"')

from conftest import TINY_BENCHMARK_PEARL
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs.metaworld_ml1 import HORIZON, MetaWorldML1Env, ml1_benchmark
from sb3_pearl import PEARL, check_task_protocol
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper

# gym.make's passive checker warns about Meta-World's hidden goal, whose bounds are [0, 0].
pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space maximum and minimum values are equal")

ENV_IDS = ["MetaWorldML1/reach-v3", "MetaWorldML1/push-v3", "MetaWorldML1/pick-place-v3"]
REACH = "MetaWorldML1/reach-v3"


@pytest.fixture(scope="module")
def reach() -> gym.Env:
    """One reach env shared by the module's tests (each sets the task it needs)."""
    return gym.make(REACH)


def actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 4)).astype(np.float32)


def test_the_ids_are_registered_with_meta_worlds_horizon():
    assert set(ENV_IDS) <= set(envs.BENCHMARK_ENV_IDS)
    assert not set(ENV_IDS) & set(envs.ENV_IDS)  # test_envs_common must not need Meta-World
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == HORIZON == 500
        assert spec.kwargs == {"env_name": env_id.split("/")[1]}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_env_checkers_pass(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        warnings.filterwarnings("ignore", message=".*Box observation space maximum and minimum values are equal.*")
        gymnasium_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env)
    check_task_protocol(env)
    assert env.observation_space.shape == (39,) and env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Box(-1, 1, (4,), np.float32)
    observation, _ = env.reset(seed=0)
    assert observation.dtype == np.float32 and env.observation_space.contains(observation)
    np.testing.assert_array_equal(observation[-3:], 0.0)  # ML1 hides the goal


def test_an_episode_is_truncated_at_500_steps_with_success_in_every_info(reach):
    reach.unwrapped.set_task(("train", 0))
    reach.reset(seed=0)
    for step, action in enumerate(actions(HORIZON), start=1):
        _, reward, terminated, truncated, info = reach.step(action)
        assert isinstance(reward, float) and 0.0 <= reward <= 10.0
        assert type(info["success"]) is float and info["success"] in (0.0, 1.0)
        assert not terminated
        assert truncated == (step == HORIZON)


@pytest.mark.parametrize("task", [("train", 3), ("test", 11)])
def test_steering_the_hand_to_the_tasks_goal_succeeds(reach, task):
    """The task's encoding ends with its goal: driving the hand there gives success 1 and the top reward."""
    reach.unwrapped.set_task(task)
    observation, _ = reach.reset(seed=0)
    goal = reach.unwrapped.encode_task(task)[3:]
    for _ in range(100):
        action = np.zeros(4, dtype=np.float32)
        action[:3] = np.clip(10.0 * (goal - observation[:3]), -1, 1)  # the observation starts with the hand
        observation, reward, _, _, info = reach.step(action)
        if info["success"] == 1.0:
            break
    assert info["success"] == 1.0 and reward == pytest.approx(10.0)


def test_sample_tasks_draws_training_tasks_and_sample_test_tasks_test_tasks(reach):
    env = reach.unwrapped
    train = env.sample_tasks(10, seed=11)
    test = env.sample_test_tasks(10, seed=11)
    assert all(split == "train" for split, _ in train) and all(split == "test" for split, _ in test)
    assert all(type(index) is int for _, index in train + test)
    assert train == gym.make(REACH).unwrapped.sample_tasks(10, seed=11)  # pure functions of the seed
    assert train != env.sample_tasks(10, seed=12) and test != env.sample_test_tasks(10, seed=12)
    assert pickle.loads(pickle.dumps(train)) == train
    assert len(set(env.sample_tasks(50, seed=0))) == 50  # all 50 before any repeats
    many = env.sample_test_tasks(120, seed=0)
    assert len(many) == 120 and set(many) == {("test", i) for i in range(50)}
    assert env.sample_tasks(0, seed=0) == [] == env.sample_test_tasks(0, seed=0)
    with pytest.raises(ValueError, match="n must be >= 0"):
        env.sample_test_tasks(-1, seed=0)


def test_a_task_is_meta_worlds_task_of_that_split_and_index(reach):
    """Same observations and rewards as Meta-World's env given the benchmark's Task itself."""
    benchmark = ml1_benchmark("reach-v3", 0)  # metaworld.ML1("reach-v3", seed=0), built once
    for split, index in (("train", 7), ("test", 7)):
        reach.unwrapped.set_task((split, index))
        native = benchmark.train_classes["reach-v3"]()
        native.set_task((benchmark.train_tasks if split == "train" else benchmark.test_tasks)[index])
        observation, _ = reach.reset(seed=0)
        native_observation, _ = native.reset()
        np.testing.assert_array_equal(observation, native_observation.astype(np.float32))
        for action in actions(5):
            observation, reward, *_ = reach.step(action)
            native_observation, native_reward, *_ = native.step(action)
            np.testing.assert_array_equal(observation, native_observation.astype(np.float32))
            assert reward == native_reward
        goal = reach.unwrapped._env._target_pos
        np.testing.assert_allclose(reach.unwrapped.encode_task((split, index))[-3:], goal, rtol=1e-6)


def test_train_and_test_tasks_differ_and_the_task_persists_across_reset(reach):
    env = reach.unwrapped
    assert not np.allclose(env.encode_task(("train", 3)), env.encode_task(("test", 3)))
    env.set_task(("test", 3))
    first, _ = reach.reset(seed=0)
    for seed in (1, 2):
        for action in actions(5):
            reach.step(action)
        assert env.get_task() == ("test", 3)
        observation, _ = reach.reset(seed=seed)
        np.testing.assert_array_equal(observation, first)  # resets are deterministic given the task
    env.set_task(["train", np.int64(3)])  # a list or numpy index is normalised
    assert env.get_task() == ("train", 3) and type(env.get_task()[1]) is int


@pytest.mark.parametrize(
    "bad_task",
    [None, "goal", ("val", 0), ("train", 50), ("test", -1), ("train", 1.5), ("train", True), np.zeros((7, 7))],
)
def test_set_task_rejects_malformed_tasks(reach, bad_task):
    with pytest.raises(ValueError, match="A Meta-World ML1 task is"):
        reach.unwrapped.set_task(bad_task)
    with pytest.raises(ValueError, match="A Meta-World ML1 task is"):
        reach.unwrapped.encode_task(bad_task)


def test_encode_task_has_a_fixed_length_and_feeds_the_oracle(reach):
    env = reach.unwrapped
    assert env.task_encoding_size == 6
    for task in env.sample_tasks(3, seed=0) + env.sample_test_tasks(3, seed=0):
        encoding = env.encode_task(task)
        assert encoding.shape == (6,) and encoding.dtype == np.float32
    env.set_task(("test", 5))
    observation, _ = TaskEncodingWrapper(reach).reset(seed=0)
    assert observation.shape == (45,)
    np.testing.assert_array_equal(observation[-6:], env.encode_task(("test", 5)))


def test_pickling_keeps_the_constructor_arguments_and_the_task():
    env = MetaWorldML1Env("reach-v3", benchmark_seed=0)
    env.set_task(("test", 9))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.get_task() == ("test", 9) and copy.env_name == "reach-v3"
    np.testing.assert_array_equal(copy.reset(seed=0)[0], env.reset(seed=0)[0])


def test_the_benchmark_seed_picks_the_goals_and_bad_arguments_are_refused():
    assert ml1_benchmark("reach-v3", 0) is ml1_benchmark("reach-v3", 0)  # built once per process
    other = MetaWorldML1Env("reach-v3", benchmark_seed=1)
    assert not np.allclose(other.encode_task(("train", 0)), MetaWorldML1Env("reach-v3").encode_task(("train", 0)))
    with pytest.raises(ValueError, match="env_name must be one of"):
        MetaWorldML1Env("reach-v2")
    with pytest.raises(ValueError, match="benchmark_seed must be an integer >= 0"):
        MetaWorldML1Env("reach-v3", benchmark_seed=-1)


def test_making_one_without_metaworld_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "metaworld", None)  # `import metaworld` now fails as if it were not installed
    monkeypatch.delitem(sys.modules, "envs.metaworld_ml1")
    with pytest.raises(ImportError, match=r'pip install -e "\.\[metaworld\]"'):
        gym.make(REACH)


def test_a_tiny_pearl_run_learns_on_reach(reach):
    model = PEARL("RBFContextPolicy", reach, **TINY_BENCHMARK_PEARL)
    model.learn(total_timesteps=60)
    assert model.num_timesteps >= 60
    # PEARL meta-trains on the benchmark's training goals and meta-tests on its held-out ones.
    assert all(split == "train" for split, _ in model.train_tasks)
    assert all(split == "test" for split, _ in model.test_tasks)


def test_a_meta_test_on_reach_records_the_success_rate(reach, tmp_path):
    from sb3_pearl import MetaEvalCallback

    model = PEARL("RBFContextPolicy", reach, **TINY_BENCHMARK_PEARL)
    callback = MetaEvalCallback(gym.make(REACH), eval_freq=1, n_explore_steps=10, log_path=str(tmp_path), verbose=0)
    model.learn(total_timesteps=60, callback=callback)
    with np.load(tmp_path / "evaluations.npz") as data:
        successes = data["task_successes"]
        assert successes.shape == data["task_returns"].shape
        assert set(np.unique(successes)) <= {0.0, 1.0}
