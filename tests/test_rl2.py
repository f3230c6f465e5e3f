"""RL2: trials keep the recurrent state across episode ends and reset it between trials; GRU; seeding; bad input;
learning.

Save/load is in test_save_load.py, the seeded meta-test (evaluate_rl2) in test_evaluation.py."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_rl2

from sb3_pearl.rl2 import RL2, GRUWithLSTMInterface, RL2TrialWrapper, evaluate_rl2
from sb3_pearl.rl2.trial import EVALUATE, EXPLORE

ENV_ID = "SocialRL/PointRobot-v0"  # 20-step episodes
EPISODE = 20


def test_a_trial_is_exploration_then_one_episode_with_feedback_in_the_observation():
    trial = RL2TrialWrapper(gym.make(ENV_ID), n_explore_steps=30)
    assert trial.observation_space.shape == (2 + 2 + 2,)  # position, previous action, reward, episode end
    observation, info = trial.reset(seed=1, options={"evaluation_seed": 7})
    np.testing.assert_array_equal(observation[2:], 0)
    phases, ends, rewards, observations = [], [], [], [observation]
    done, step = False, 0
    while not done:
        action = np.full(2, 0.5, dtype=np.float32)
        observation, reward, terminated, truncated, info = trial.step(action)
        phases.append(info["trial_phase"])
        ends.append(observation[-1])
        rewards.append(reward)
        observations.append(observation)
        np.testing.assert_array_equal(observation[2:4], action)
        assert observation[4] == pytest.approx(reward)
        done, step = terminated or truncated, step + 1
    # 30 exploration steps (an inner episode ends at step 20, the second is cut at 30), then one episode,
    # whose time-limit end ends the trial as a termination: nothing is bootstrapped past a trial.
    assert step == 30 + EPISODE and terminated and not truncated
    assert phases == [EXPLORE] * 30 + [EVALUATE] * EPISODE
    assert [i + 1 for i, end in enumerate(ends) if end] == [20, 30, 50]
    assert info["evaluation_length"] == EPISODE and info["evaluation_return"] == pytest.approx(sum(rewards[30:]))
    # The evaluation episode starts from reset(seed=7) of the inner env.
    np.testing.assert_array_equal(observations[30][:2], gym.make(ENV_ID).reset(seed=7)[0])


def test_the_recurrent_state_resets_only_between_trials():
    model = tiny_rl2(n_steps=2 * (30 + EPISODE))
    model.learn(model.n_steps)
    starts = model.rollout_buffer.episode_starts.ravel()
    # SB3 resets the recurrent state where an episode starts: here only where a trial starts, not at the
    # inner episode ends (steps 20 and 30 of each trial).
    assert list(np.flatnonzero(starts)) == [0, 30 + EPISODE]


def test_the_state_carries_over_an_inner_episode_end():
    model = tiny_rl2()
    trial = model.get_env()
    observation = trial.reset()
    state, starts = None, np.ones(1, dtype=bool)
    for _ in range(EPISODE):  # through the first inner episode's end
        action, state = model.predict(observation, state=state, episode_start=starts)
        observation, _, dones, _ = trial.step(action)
        starts = dones
    assert not dones[0] and observation[0, -1] == 1  # the inner episode ended; the trial goes on
    carried, _ = model.predict(observation, state=state, episode_start=starts, deterministic=True)
    fresh, _ = model.predict(observation, state=None, episode_start=np.ones(1, dtype=bool), deterministic=True)
    assert not np.allclose(carried, fresh)


def test_gru_interface_matches_a_plain_gru():
    th.manual_seed(0)
    module = GRUWithLSTMInterface(3, 5, num_layers=2)
    inputs, hidden, cell = th.randn(4, 2, 3), th.randn(2, 2, 5), th.zeros(2, 2, 5)
    output, (new_hidden, new_cell) = module(inputs, (hidden, cell))
    expected_output, expected_hidden = module.gru(inputs, hidden)
    assert th.equal(output, expected_output) and th.equal(new_hidden, expected_hidden) and th.equal(new_cell, cell)
    model = tiny_rl2()
    assert isinstance(model.policy.lstm_actor, GRUWithLSTMInterface)
    assert not any(isinstance(module, th.nn.LSTM) for module in model.policy.modules())
    # The optimizer holds the GRUs' parameters (and nothing else).
    optimised = {id(p) for group in model.policy.optimizer.param_groups for p in group["params"]}
    assert optimised == {id(p) for p in model.policy.parameters()}


def test_same_seed_same_training():
    first = tiny_rl2(seed=3).learn(200)  # one after the other: the seed sets the global generators
    second = tiny_rl2(seed=3).learn(200)
    for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True):
        assert th.equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_explore_steps": 0}, "n_explore_steps must be an integer >= 1"),
        ({"n_train_tasks": 0}, "n_train_tasks must be an integer >= 1"),
    ],
)
def test_bad_arguments_are_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        tiny_rl2(**kwargs)


def test_envs_without_the_task_protocol_are_rejected():
    with pytest.raises(TypeError, match="task protocol"):
        RL2("GRUPolicy", gym.make("Pendulum-v1"))


@pytest.mark.slow
def test_rl2_learns_something_on_the_point_robot():
    """40,000 steps (about 4 minutes on one idle core): measured -24.1 untrained, -21.7 trained, seed 0."""
    th.set_num_threads(1)
    model = RL2(
        "GRUPolicy", gym.make(ENV_ID), seed=0, n_train_tasks=40, n_explore_steps=40, n_steps=600, batch_size=150,
        n_epochs=10, learning_rate=1e-3, policy_kwargs={"lstm_hidden_size": 64, "net_arch": []},
    )  # fmt: skip
    untrained, _ = evaluate_rl2(model, gym.make(ENV_ID), model.test_tasks, seed=0)
    model.learn(40_000)
    trained, _ = evaluate_rl2(model, gym.make(ENV_ID), model.test_tasks, seed=0)
    assert trained.mean() > untrained.mean() + 1.0
