"""sac_value_check: Monte-Carlo soft returns-to-go against closed forms, and one replayed SAC episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from research.experiments.sac_value_check import (
    entropy_coefficient,
    kept_steps,
    policy_episode,
    returns_to_go,
    standard_error,
    static_episode,
    task_row,
)


class ActionRecorder(gym.Wrapper):
    """Keeps every action the env is stepped with."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.actions: list[np.ndarray] = []

    def step(self, action):
        self.actions.append(np.array(action))
        return self.env.step(action)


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


def test_a_truncated_episode_keeps_the_steps_whose_look_ahead_fits_and_a_terminated_one_all():
    assert kept_steps(1000, terminated=False, lookahead=460) == 540
    assert kept_steps(120, terminated=True, lookahead=460) == 120, "nothing follows a terminal step"
    with pytest.raises(ValueError, match=r"a truncated episode of 200 steps keeps no step .* below 200"):
        kept_steps(200, terminated=False, lookahead=200)


def test_the_standard_error_over_tasks():
    assert standard_error(np.array([1.0, 3.0])) == pytest.approx(1.0), "s.d. sqrt(2) over sqrt(2) tasks"
    assert standard_error(np.array([5.0])) is None


@pytest.fixture(scope="module")
def tiny_sac() -> SAC:
    return SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")


def test_a_replayed_episode_records_the_critics_at_each_sampled_action_and_steps_the_env_unscaled(tiny_sac):
    env = ActionRecorder(gym.make("Pendulum-v1"))
    episode = policy_episode(tiny_sac, env, seed=3)
    assert {len(values) for key, values in episode.items() if key != "terminated"} == {200}, "the time limit"
    assert episode["terminated"] is False
    again = policy_episode(tiny_sac, gym.make("Pendulum-v1"), seed=3)
    for key in episode:
        np.testing.assert_array_equal(episode[key], again[key])
    # The first step: min(Q1, Q2) and |Q1 - Q2| of the action the actor samples under the same seed, and
    # the env stepped with it rescaled from [-1, 1] to Pendulum's torque bounds [-2, 2].
    th.manual_seed(3)
    observation, _ = env.reset(seed=3)
    obs_tensor, _ = tiny_sac.policy.obs_to_tensor(observation)
    with th.no_grad():
        action, log_prob = tiny_sac.actor.action_log_prob(obs_tensor)
        q1, q2 = tiny_sac.critic(obs_tensor, action)
    assert episode["q_values"][0] == pytest.approx(min(q1.item(), q2.item()))
    assert episode["q_disagreements"][0] == pytest.approx(abs(q1.item() - q2.item()))
    assert episode["log_probs"][0] == pytest.approx(log_prob.item())
    np.testing.assert_allclose(env.actions[0], 2.0 * action.numpy()[0], rtol=1e-6)


def test_the_static_episode_steps_the_zero_action(tiny_sac):
    env = ActionRecorder(gym.make("Pendulum-v1"))
    rewards, terminated = static_episode(env, seed=3)
    assert rewards.shape == (200,) and terminated is False
    assert np.all(np.stack(env.actions) == 0.0)


def test_a_task_row_averages_the_kept_steps_only(tiny_sac):
    env = gym.make("Pendulum-v1")
    row = task_row(tiny_sac, env, seed=3, gamma=0.9, alpha=0.5, lookahead=150)
    episode = policy_episode(tiny_sac, env, seed=3)
    soft = returns_to_go(episode["rewards"], 0.9, entropy_bonus=-0.5 * episode["log_probs"])
    assert row["steps_kept"] == 50
    assert row["mean_q"] == pytest.approx(episode["q_values"][:50].mean())
    assert row["mean_soft_return_to_go"] == pytest.approx(soft[:50].mean())
    assert row["return"] == pytest.approx(episode["rewards"].sum())
    with pytest.raises(ValueError, match="keeps no step"):
        task_row(tiny_sac, env, seed=3, gamma=0.9, alpha=0.5, lookahead=200)


def test_the_entropy_coefficient_learnt_or_fixed(tiny_sac):
    assert entropy_coefficient(tiny_sac) == pytest.approx(1.0), "ent_coef 'auto' starts at exp(0)"
    fixed = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, ent_coef=0.1, device="cpu")
    assert entropy_coefficient(fixed) == pytest.approx(0.1)
