"""sac_value_check: Monte-Carlo soft returns-to-go against closed forms, and one replayed SAC episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from research.experiments.sac_value_check import entropy_coefficient, policy_episode, returns_to_go, static_episode


def test_the_discounted_return_to_go_is_the_geometric_sum_of_the_rewards_after_each_step():
    rewards = np.array([1.0, 2.0, 4.0])
    np.testing.assert_allclose(returns_to_go(rewards, gamma=0.5), [1 + 0.5 * 2 + 0.25 * 4, 2 + 0.5 * 4, 4])
    np.testing.assert_allclose(returns_to_go(rewards, gamma=0.0), rewards)


def test_the_soft_return_to_go_adds_the_entropy_bonus_of_later_steps_only():
    rewards, bonus = np.array([1.0, 2.0, 4.0]), np.array([10.0, 20.0, 40.0])
    # Q(s_t, a_t) conditions on a_t, so step t's own bonus is not in G_t; those of later steps are.
    expected = [1 + 0.5 * (2 + 20) + 0.25 * (4 + 40), 2 + 0.5 * (4 + 40), 4]
    np.testing.assert_allclose(returns_to_go(rewards, gamma=0.5, entropy_bonus=bonus), expected)
    with pytest.raises(ValueError, match=r"the entropy bonus has shape \(2,\), the rewards \(3,\)"):
        returns_to_go(rewards, gamma=0.5, entropy_bonus=bonus[:2])


@pytest.fixture(scope="module")
def tiny_sac() -> SAC:
    return SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")


def test_a_replayed_episode_records_the_critics_minimum_at_each_sampled_action(tiny_sac):
    env = gym.make("Pendulum-v1")
    episode = policy_episode(tiny_sac, env, seed=3)
    assert {len(values) for values in episode.values()} == {200}, "Pendulum's time limit"
    again = policy_episode(tiny_sac, env, seed=3)
    for key in episode:
        np.testing.assert_array_equal(episode[key], again[key])
    # The first step's Q is min(Q1, Q2) of the action the actor samples under the same seed.
    th.manual_seed(3)
    observation, _ = env.reset(seed=3)
    obs_tensor, _ = tiny_sac.policy.obs_to_tensor(observation)
    with th.no_grad():
        action, log_prob = tiny_sac.actor.action_log_prob(obs_tensor)
        q1, q2 = tiny_sac.critic(obs_tensor, action)
    assert episode["q_values"][0] == pytest.approx(min(q1.item(), q2.item()))
    assert episode["log_probs"][0] == pytest.approx(log_prob.item())
    assert episode["q_disagreements"][0] == pytest.approx(abs(q1.item() - q2.item()))


def test_the_static_episode_and_the_learnt_entropy_coefficient(tiny_sac):
    rewards = static_episode(gym.make("Pendulum-v1"), seed=3)
    assert rewards.shape == (200,) and np.all(rewards <= 0), "Pendulum's reward is a cost"
    assert entropy_coefficient(tiny_sac) == pytest.approx(1.0), "ent_coef 'auto' starts at exp(0)"
