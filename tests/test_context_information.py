"""The context-information probe: reward matching over replays, its checks, and the oracle told other tasks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import POINT_ROBOT, train_cli
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from envs.point_robot import PointRobotEnv
from research.experiments.context_information import (
    GUESSES,
    best_matches,
    candidate_rewards,
    check_same_test_tasks,
    description_r_squared,
    evaluate_run,
    explore,
    nearest_in_description,
    oracle_returns,
)
from sb3_pearl import PEARL
from sb3_pearl.common.evaluation import POLICY, score_on_tasks
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper
from sb3_pearl_zoo.experiment import EVAL_SEED, read_config


class GoalPullsTheRobot(PointRobotEnv):
    """A point robot whose goal also moves it: dynamics that depend on the task."""

    def step(self, action):
        self._position = self._position + 0.01 * (self._goal - self._position)
        return super().step(action)


def test_the_candidate_with_the_least_squared_reward_error_is_matched():
    observed = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    candidates = np.array(
        [
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.9], [1.0, 1.0, 1.0]],
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.9], [1.0, 1.0, 1.0]],
        ]
    )
    np.testing.assert_array_equal(best_matches(observed, candidates), [1, 0])


def test_nearest_description_weighs_dimensions_by_their_training_spread():
    """Dimension 1 spreads 100 times wider, so a distance of 5 along it is nearer than 0.5 along dimension 0."""
    train_y = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 100.0], [1.0, 100.0], [0.5, 5.0]])
    test_y = np.array([[0.0, 5.0]])
    assert nearest_in_description(train_y, test_y).tolist() == [0]
    assert nearest_in_description(train_y, np.array([[0.5, 6.0]])).tolist() == [4]


def test_description_r_squared_is_one_for_the_truth_and_zero_for_the_training_mean():
    rng = np.random.default_rng(0)
    train_y, test_y = rng.normal(size=(50, 3)), rng.normal(size=(10, 3))
    assert description_r_squared(train_y, test_y, test_y) == pytest.approx(1.0)
    mean = np.repeat(train_y.mean(axis=0, keepdims=True), len(test_y), axis=0)
    assert description_r_squared(train_y, test_y, mean) == pytest.approx(0.0)


@pytest.fixture(scope="module")
def trained_runs(tmp_path_factory):
    """A tiny RBF-PEARL run and a tiny oracle SAC on the same point-robot test tasks."""
    folder = tmp_path_factory.mktemp("context_information")
    assert train_cli(folder, "rbf_pearl") == 0
    assert train_cli(folder, "oracle_sac") == 0
    return folder / "rbf_pearl" / "SocialRL-PointRobot-v0_1", folder / "oracle_sac" / "SocialRL-PointRobot-v0_1"


@pytest.fixture(scope="module")
def exploration(trained_runs):
    """``(config, model, test tasks, the meta-test's exploration of them)`` of the tiny RBF-PEARL run."""
    run_dir, _ = trained_runs
    config = read_config(run_dir)
    model = PEARL.load(run_dir / "model.zip", env=config.make_env(), device="cpu")
    tasks = list(model.test_tasks)
    return config, model, tasks, explore(model, config.make_env, tasks, 20, "product")


def test_a_replay_reproduces_the_exploration_and_matches_its_own_task(exploration):
    config, model, tasks, explored = exploration
    assert explored["actions"].shape == (2, 20, 2) and explored["rewards"].shape == (2, 20)

    env = config.make_env()
    candidates = [model.train_tasks[0], tasks[1], model.train_tasks[1]]
    found = candidate_rewards(env, candidates, tasks[1], EVAL_SEED + 1, explored["actions"][1], explored["rewards"][1])

    np.testing.assert_allclose(found[1], explored["rewards"][1], rtol=1e-6)
    assert best_matches(explored["rewards"][1:], found[None]).tolist() == [1]


def test_a_replay_that_does_not_reproduce_the_exploration_stops(exploration):
    config, _, tasks, explored = exploration
    env = config.make_env()
    with pytest.raises(SystemExit, match="does not reproduce its rewards"):
        candidate_rewards(env, tasks, tasks[0], EVAL_SEED + 1, explored["actions"][0], explored["rewards"][0])


def test_dynamics_that_depend_on_the_task_stop_the_replay():
    env = gym.wrappers.TimeLimit(GoalPullsTheRobot(), max_episode_steps=20)
    tasks = env.unwrapped.sample_tasks(2, seed=0)
    actions = np.zeros((5, 2), dtype=np.float32)
    env.unwrapped.set_task(tasks[0])
    env.reset(seed=3)
    rewards = np.array([env.step(action)[1] for action in actions])
    with pytest.raises(SystemExit, match="dynamics depend on the task"):
        candidate_rewards(env, tasks, tasks[0], 3, actions, rewards)


def test_the_oracle_told_the_truth_scores_its_own_evaluation(trained_runs):
    """``true`` is the oracle's evaluation protocol (score_on_tasks); a claimed task changes what it sees."""
    run_dir, oracle_dir = trained_runs
    config = read_config(run_dir)
    model = PEARL.load(run_dir / "model.zip", env=config.make_env(), device="cpu")
    tasks = list(model.test_tasks)
    oracle = SAC.load(oracle_dir / "model.zip", device="cpu")
    eval_env = DummyVecEnv([lambda: Monitor(TaskEncodingWrapper(config.make_env()))])
    expected = score_on_tasks(oracle, eval_env, tasks, seed=EVAL_SEED)[POLICY][0][:, 0]

    returns = oracle_returns(oracle_dir, config.make_env, tasks, {"swapped": tasks[::-1]})

    np.testing.assert_allclose(returns["true"], expected)
    assert returns["swapped"] != returns["true"]


def test_an_oracle_on_other_test_tasks_is_refused(tmp_path, trained_runs):
    run_dir, _ = trained_runs
    assert train_cli(tmp_path, "oracle_sac", "-params", "task_seed:1") == 0
    config = read_config(run_dir)
    model = PEARL.load(run_dir / "model.zip", env=config.make_env(), device="cpu")
    with pytest.raises(SystemExit, match="other test tasks"):
        check_same_test_tasks(config.make_env(), tmp_path / "oracle_sac" / "SocialRL-PointRobot-v0_1", model.test_tasks)
    with pytest.raises(SystemExit, match="needs an oracle SAC"):
        check_same_test_tasks(config.make_env(), run_dir, model.test_tasks)


def test_a_run_gets_every_guess_scored(trained_runs):
    run_dir, oracle_dir = trained_runs
    result = evaluate_run(run_dir, "encoding", trusted=False, oracle_dir=oracle_dir)

    assert set(result["guesses"]) == set(GUESSES) and set(result["r_squared"]) == set(GUESSES)
    assert all(len(indices) == 2 and all(0 <= i < 4 for i in indices) for indices in result["guesses"].values())
    assert set(result["returns"]) == {"true", *GUESSES, "pearl_own_z"}
    assert len(result["match_error_ratio"]) == 2
    assert result["env_id"] == POINT_ROBOT
