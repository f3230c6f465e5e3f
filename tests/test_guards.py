"""Non-finite guards: a NaN, an infinity or an overflowing reward stops training with what, where and when."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_config
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl import PEARL
from sb3_pearl.common.atomic_files import save_model
from sb3_pearl.common.guards import NonFiniteError, non_finite_parameters
from sb3_pearl_zoo.experiment import constructor_kwargs, run

BAD_ENV_ID = "SocialRLTest/BadRewardPointRobot-v0"


class RewardTurnsBad(gym.Wrapper):
    """The point robot, whose reward becomes ``value`` from the ``after``-th step on (over all episodes)."""

    def __init__(self, env: gym.Env, value: float, after: int):
        super().__init__(env)
        self.value, self.after, self.steps = value, after, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        return obs, (self.value if self.steps > self.after else reward), terminated, truncated, info


def bad_reward_env(value: float = float("nan"), after: int = 150) -> gym.Env:
    return RewardTurnsBad(gym.make("SocialRL/PointRobot-v0"), value, after)


if BAD_ENV_ID not in gym.registry:
    gym.register(BAD_ENV_ID, entry_point=bad_reward_env)


def tiny_pearl(env: gym.Env) -> PEARL:
    config = tiny_config("rbf_pearl")
    return PEARL(env=DummyVecEnv([lambda: env]), seed=0, **constructor_kwargs(config))


@pytest.mark.parametrize(("value", "shown"), [(float("nan"), "nan"), (float("inf"), "inf"), (-float("inf"), "-inf")])
def test_a_non_finite_reward_stops_collection_naming_it_the_task_and_the_step(value, shown):
    model = tiny_pearl(bad_reward_env(value, after=150))
    with pytest.raises(
        NonFiniteError, match=rf"non-finite reward \({shown}\) came from the env on task .* at timestep 150"
    ):
        model.learn(480)
    assert np.isfinite(model.replay_buffer.rewards).all()  # nothing bad was stored


def test_a_non_finite_observation_is_caught_too():
    class ObservationTurnsNaN(gym.ObservationWrapper):
        def observation(self, observation):
            return np.full_like(observation, np.nan)

    model = tiny_pearl(ObservationTurnsNaN(gym.make("SocialRL/PointRobot-v0")))
    with pytest.raises(NonFiniteError, match=r"non-finite reset observation \(nan at index 0\)"):
        model.learn(480)


def test_an_overflowing_reward_stops_training_at_the_first_non_finite_loss():
    model = tiny_pearl(bad_reward_env(1e30, after=150))  # finite, but the squared critic error overflows
    with pytest.raises(
        NonFiniteError,
        match=r"The critic loss, the KL term and the actor loss became non-finite at gradient step 0 \(timestep 240\)",
    ):
        model.learn(480)


def test_a_non_finite_outer_loss_stops_maml_ppo_with_its_own_causes(maml_model, monkeypatch):
    outer_loss = maml_model._outer_loss

    def turns_nan(*args):
        loss, log_ratio = outer_loss(*args)
        return loss * float("nan"), log_ratio

    monkeypatch.setattr(maml_model, "_outer_loss", turns_nan)
    with pytest.raises(NonFiniteError, match=r"The outer loss became non-finite at gradient step 0 .* inner_lr"):
        maml_model.learn(total_timesteps=1)


def test_a_run_that_diverges_keeps_its_last_good_checkpoint_and_writes_no_model(tmp_path):
    config = tiny_config("rbf_pearl", save_freq=1)
    config.env_id = BAD_ENV_ID
    config.env_kwargs = {"value": 1e30, "after": 250}  # good iterations, then overflowing rewards
    config.n_timesteps = 800
    with pytest.raises(NonFiniteError, match="critic loss"):
        run(config, tmp_path, verbose=0)
    folder = tmp_path / "rbf_pearl" / "SocialRLTest-BadRewardPointRobot-v0_1"
    assert not (folder / "model.zip").exists()
    checkpoint = PEARL.load(folder / "checkpoint" / "model.zip")
    assert 1 <= checkpoint.n_iterations < 8 and non_finite_parameters(checkpoint) == []


def test_a_model_with_non_finite_weights_is_not_saved(tmp_path):
    model = tiny_pearl(gym.make("SocialRL/PointRobot-v0"))
    save_model(model, tmp_path / "model.zip")
    good = (tmp_path / "model.zip").read_bytes()
    with th.no_grad():
        next(model.actor.parameters())[0] = float("nan")
    assert non_finite_parameters(model)[0].startswith("policy.actor")
    with pytest.raises(NonFiniteError, match=r"Refusing to write .*model.zip: non-finite values in policy.actor"):
        save_model(model, tmp_path / "model.zip")
    assert (tmp_path / "model.zip").read_bytes() == good
