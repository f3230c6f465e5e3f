"""MAML-PPO on the point robot: the inner step, the outer gradient, learning runs, determinism, baselines, bad input.

Save/load is in test_save_load.py, evaluate_maml and MAMLEvalCallback in test_evaluation.py."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import parameters_of, tiny_maml_kwargs
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl import TaskProtocolError
from sb3_pearl.common.tasks import sample_task_sets
from sb3_pearl.maml_ppo import (
    MAMLPPO,
    EpisodeBatch,
    discounted_returns,
    evaluate_maml,
    fit_linear_baseline,
    generalized_advantages,
)

POINT = "SocialRL/PointRobot-v0"
EPISODE = 20  # the point robot's episode length


def random_batch(n_tasks: int = 3, n_episodes: int = 2, n_steps: int = 5, seed: int = 0) -> EpisodeBatch:
    """Synthetic episodes (point-robot shapes); the second task's last episode is cut short."""
    generator = th.Generator().manual_seed(seed)
    mask = th.ones(n_tasks, n_episodes, n_steps)
    mask[1, -1, 3:] = 0
    return EpisodeBatch(
        observations=th.randn(n_tasks, n_episodes, n_steps, 2, generator=generator) * mask.unsqueeze(-1),
        actions=th.randn(n_tasks, n_episodes, n_steps, 2, generator=generator) * mask.unsqueeze(-1),
        rewards=-th.rand(n_tasks, n_episodes, n_steps, generator=generator) * mask,
        log_probs=th.zeros(n_tasks, n_episodes, n_steps),
        mask=mask,
    )


@pytest.fixture
def model(maml_model) -> MAMLPPO:
    """conftest's maml_model, under the name these tests use."""
    return maml_model


# -- the inner step ---------------------------------------------------------------------------------------
def test_adapt_changes_the_action_distribution_without_touching_theta(model, point_env):
    theta = parameters_of(model)
    obs = np.array([[0.3, -0.2], [-0.5, 0.7]], dtype=np.float32)
    before, _ = model.predict(obs, deterministic=True)
    point_env.unwrapped.set_task(np.array([0.8, 0.8]))
    adapted = model.adapt(point_env, n_steps=60, seed=1)
    assert set(adapted) == {name for name in theta if "value" not in name}
    assert all(adapted[name].shape == theta[name].shape for name in adapted)
    assert any(not th.equal(adapted[name], theta[name]) for name in adapted)
    after, _ = model.predict(obs, deterministic=True)
    assert not np.allclose(before, after)
    # Functional update: theta itself is unchanged, and reset_adaptation acts with it again.
    assert all(th.equal(theta[name], parameter) for name, parameter in model.policy.named_parameters())
    model.reset_adaptation()
    assert model.adapted_parameters is None
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], before)


def test_adapt_is_reproducible_and_leaves_the_global_random_state(model, point_env):
    point_env.unwrapped.set_task(np.array([-0.5, 0.2]))
    state = th.get_rng_state()
    first = model.adapt(point_env, n_steps=50, seed=7)
    assert th.equal(state, th.get_rng_state())
    second = model.adapt(point_env, n_steps=50, seed=7)
    assert all(th.equal(first[name], second[name]) for name in first)
    other = model.adapt(point_env, n_steps=50, seed=8)
    assert any(not th.equal(first[name], other[name]) for name in first)


def test_two_inner_steps_are_two_steps_on_the_same_data(point_env):
    batch = random_batch()
    one_step, two_steps = (MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs(n_inner_steps=n)) for n in (1, 2))
    theta = {name: parameter.detach() for name, parameter in one_step._meta_parameters().items()}
    once = one_step._inner_update(theta, batch, one_step._advantages(batch), create_graph=False)
    twice = two_steps._inner_update(theta, batch, two_steps._advantages(batch), create_graph=False)
    for task in range(3):
        task_batch = EpisodeBatch(*(tensor[task : task + 1] for tensor in vars(batch).values()))
        start = {name: value[task] for name, value in once.items()}
        again = one_step._inner_update(start, task_batch, one_step._advantages(task_batch), create_graph=False)
        for name in theta:
            th.testing.assert_close(twice[name][task], again[name][0])
    assert any(not th.allclose(once[name], twice[name]) for name in theta)


def test_inner_step_is_the_policy_gradient_step(model):
    batch = random_batch()
    advantages = model._advantages(batch)
    theta = {name: parameter.detach() for name, parameter in model._meta_parameters().items()}
    adapted = model._inner_update(theta, batch, advantages, create_graph=False)
    for task in range(3):
        task_theta = {name: value.clone().requires_grad_(True) for name, value in theta.items()}
        loss = model._inner_loss(
            task_theta,
            *(batch.flat(tensor)[task] for tensor in (batch.observations, batch.actions, advantages, batch.mask)),
        )
        gradients = th.autograd.grad(loss, list(task_theta.values()))
        for (name, value), gradient in zip(theta.items(), gradients, strict=True):
            th.testing.assert_close(adapted[name][task], value - model.inner_lr * gradient)


# -- the outer gradient -------------------------------------------------------------------------------------
def outer_gradient(model: MAMLPPO, pre: EpisodeBatch, post: EpisodeBatch) -> list[th.Tensor]:
    theta = model._meta_parameters()
    loss, _ = model._outer_loss(theta, pre, model._advantages(pre), post, model._advantages(post))
    return list(th.autograd.grad(loss, list(theta.values())))


def reference_outer_gradient(model: MAMLPPO, pre: EpisodeBatch, post: EpisodeBatch) -> list[th.Tensor]:
    """The same gradient without vmap: a loop over tasks with torch.autograd.grad (create_graph for 2nd order)."""
    theta = model._meta_parameters()
    names = list(theta)
    pre_advantages, post_advantages = model._advantages(pre), model._advantages(post)
    total = 0.0
    for task in range(pre.mask.shape[0]):
        pre_data = (pre.flat(tensor)[task] for tensor in (pre.observations, pre.actions, pre_advantages, pre.mask))
        inner = model._inner_loss(theta, *pre_data)
        gradients = th.autograd.grad(inner, list(theta.values()), create_graph=not model.first_order)
        adapted = {name: theta[name] - model.inner_lr * g for name, g in zip(names, gradients, strict=True)}
        log_prob = model._log_prob(adapted, post.flat(post.observations)[task], post.flat(post.actions)[task])
        ratio = (log_prob - post.flat(post.log_probs)[task]).exp()
        advantage, mask = post.flat(post_advantages)[task], post.flat(post.mask)[task]
        clipped = ratio.clamp(1 - model.clip_range, 1 + model.clip_range)
        surrogate = th.minimum(ratio * advantage, clipped * advantage)
        total = total + (surrogate * mask).sum() / mask.sum()
    return list(th.autograd.grad(-total / pre.mask.shape[0], list(theta.values())))


def test_outer_gradient_flows_through_the_inner_step(point_env):
    model = MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs(inner_lr=0.5))
    pre, post = random_batch(seed=0), random_batch(seed=1)
    post.log_probs = post.log_probs - 3.0  # ratios away from 1 on some steps: clipping is exercised
    second = outer_gradient(model, pre, post)
    th.testing.assert_close(second, reference_outer_gradient(model, pre, post), rtol=1e-4, atol=1e-6)
    model.first_order = True
    first = outer_gradient(model, pre, post)
    th.testing.assert_close(first, reference_outer_gradient(model, pre, post), rtol=1e-4, atol=1e-6)
    assert all(th.isfinite(g).all() for g in second + first)
    assert any(g.abs().sum() > 0 for g in second)
    assert any(not th.allclose(s, f) for s, f in zip(second, first, strict=True))


# -- learning runs ------------------------------------------------------------------------------------------
class CountSteps(BaseCallback):
    def __init__(self):
        super().__init__()
        self.steps = 0
        self.rollouts = 0

    def _on_step(self) -> bool:
        self.steps += 1
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts += 1


def test_learn_counts_every_step_and_logs(model):
    model.set_logger(configure(None, []))
    recorded = {}
    original_record = model.logger.record

    def record(key, value, exclude=None):
        recorded[key] = value
        original_record(key, value, exclude)

    model.logger.record = record
    theta = parameters_of(model)
    counter = CountSteps()
    model.learn(total_timesteps=200, callback=counter)
    # 2 tasks x (2 pre- + 2 post-update episodes) x 20 steps per iteration, until 200 steps are reached.
    assert model.num_timesteps == counter.steps == 320
    assert model.n_iterations == counter.rollouts == 2
    assert model._n_updates == 4
    assert any(not th.equal(theta[name], p) for name, p in model.policy.named_parameters())
    for key in (
        "train/inner_loss",
        "train/outer_loss",
        "train/clip_fraction",
        "train/approx_kl",
        "rollout/pre_update_return",
        "rollout/post_update_return",
    ):
        assert np.isfinite(recorded[key]), key
    assert recorded["time/total_timesteps"] == 320
    assert recorded["time/iterations"] == 2
    # The value head is not trained.
    assert all(th.equal(theta[name], p) for name, p in model.policy.named_parameters() if "value_net" in name)


def test_a_callback_can_stop_training(model):
    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.model.num_timesteps < 50

    model.learn(total_timesteps=1000, callback=StopAt())
    assert model.num_timesteps == 50
    assert model.n_iterations == 0


def test_same_seed_same_parameters(point_env):
    runs = []
    for _ in range(2):
        model = MAMLPPO("MlpPolicy", gym.make(POINT), **tiny_maml_kwargs(seed=3))
        model.learn(total_timesteps=160)
        runs.append(parameters_of(model))
    other = MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs(seed=4))
    other.learn(total_timesteps=160)
    assert all(th.equal(runs[0][name], runs[1][name]) for name in runs[0])
    assert any(not th.equal(runs[0][name], value) for name, value in parameters_of(other).items())


def test_tasks_are_drawn_as_pearl_draws_them(model):
    train_tasks, test_tasks = sample_task_sets(model.env, 4, 2, task_seed=0)
    np.testing.assert_array_equal(np.stack(model.train_tasks), np.stack(train_tasks))
    np.testing.assert_array_equal(np.stack(model.test_tasks), np.stack(test_tasks))
    assert not np.isin(np.stack(model.test_tasks), np.stack(model.train_tasks)).any()


# -- baselines and advantages -------------------------------------------------------------------------------
def test_linear_baseline_fits_returns_that_are_linear_in_its_features():
    batch = random_batch(n_tasks=2, n_episodes=3, n_steps=6)
    time = th.arange(6.0) / 100
    weights = th.tensor([[1.0, -2.0, 0.5, 0.3, 4.0, -1.0, 2.0, 0.7], [0.0, 1.0, 1.0, 0.0, -3.0, 2.0, 0.0, -0.2]])
    obs = batch.observations
    features = th.cat(
        [obs, obs**2, *(t.expand(2, 3, 6).unsqueeze(-1) for t in (time, time**2, time**3, th.ones(6)))], dim=-1
    )
    targets = (features * weights[:, None, None, :]).sum(-1) * batch.mask
    values = fit_linear_baseline(obs, targets, batch.mask, reg_coeff=1e-10)
    th.testing.assert_close(values, targets, rtol=1e-4, atol=1e-4)
    assert (values[batch.mask == 0] == 0).all()


def test_gae_with_lambda_one_is_the_return_minus_the_baseline():
    batch = random_batch()
    returns = discounted_returns(batch.rewards, batch.mask, 0.9)
    # The cut episode's return ends at its last real step.
    th.testing.assert_close(returns[1, -1, 2], batch.rewards[1, -1, 2])
    th.testing.assert_close(returns[0, 0, 3], batch.rewards[0, 0, 3] + 0.9 * batch.rewards[0, 0, 4])
    values = th.randn(batch.rewards.shape) * batch.mask
    advantages = generalized_advantages(batch.rewards, values, batch.mask, 0.9, 1.0)
    th.testing.assert_close(advantages, (returns - values) * batch.mask)
    one_step = generalized_advantages(batch.rewards, values, batch.mask, 0.9, 0.0)
    next_values = th.cat([values[..., 1:], th.zeros_like(values[..., :1])], dim=-1)
    next_values = next_values * th.cat([batch.mask[..., 1:], th.zeros_like(batch.mask[..., :1])], dim=-1)
    th.testing.assert_close(one_step, (batch.rewards + 0.9 * next_values - values) * batch.mask)


def test_advantages_are_normalised_per_task(model):
    batch = random_batch()
    advantages = model._advantages(batch)
    for task in range(3):
        real = advantages[task][batch.mask[task] > 0]
        assert abs(real.mean().item()) < 1e-5
        assert real.std(unbiased=False).item() == pytest.approx(1.0, abs=1e-4)


# -- bad input ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"meta_batch_size": 5}, r"meta_batch_size \(5\) exceeds n_train_tasks \(4\)"),
        ({"inner_lr": 0.0}, "inner_lr must be a finite number > 0, got 0.0"),
        ({"inner_lr": -0.1}, "inner_lr must be a finite number > 0"),
        ({"n_inner_episodes": 0}, "n_inner_episodes must be an integer >= 1, got 0"),
        ({"n_outer_epochs": 1.5}, "n_outer_epochs must be an integer >= 1"),
        ({"clip_range": 0.0}, "clip_range must be a finite number <= 1 and > 0, got 0.0"),
        ({"gamma": 1.5}, "gamma must be a finite number <= 1 and > 0, got 1.5"),
        ({"gae_lambda": -0.5}, "gae_lambda must be a finite number >= 0 and <= 1, got -0.5"),
        ({"learning_rate": -1.0}, "learning_rate must be a finite number > 0 or a schedule, got -1.0"),
        ({"n_test_tasks": -1}, "n_test_tasks must be an integer >= 0"),
        ({"policy_kwargs": {"use_sde": True}}, "diagonal Gaussian"),
    ],
)
def test_bad_arguments(point_env, overrides, message):
    with pytest.raises(ValueError, match=message):
        MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs(**overrides))


def test_unknown_policy(point_env):
    with pytest.raises(ValueError, match="Unknown policy 'ContextPolicy'; allowed: MlpPolicy"):
        MAMLPPO("ContextPolicy", point_env, **tiny_maml_kwargs())


def test_env_without_task_protocol():
    with pytest.raises(TaskProtocolError, match="missing 'sample_tasks', 'set_task', 'get_task'"):
        MAMLPPO("MlpPolicy", gym.make("Pendulum-v1"), **tiny_maml_kwargs())


def test_discrete_actions_are_rejected():
    with pytest.raises(ValueError, match="continuous Box action space"):
        MAMLPPO("MlpPolicy", gym.make("CartPole-v1"), **tiny_maml_kwargs())


def test_bad_adapt_arguments(model, point_env):
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1, got 0"):
        model.adapt(point_env, n_steps=0)
    with pytest.raises(ValueError, match="spaces do not match"):
        model.adapt(gym.make("MountainCarContinuous-v0"), n_steps=5)


# -- learning -------------------------------------------------------------------------------------------------
def unadapted_returns(model: MAMLPPO, tasks: list, seed: int) -> np.ndarray:
    """One deterministic episode per task with theta, from the same resets as evaluate_maml's episodes."""
    env = DummyVecEnv([lambda: Monitor(gym.make(POINT))])
    returns = []
    for index, task in enumerate(tasks):
        env.env_method("set_task", task)
        env.seed(seed + index)
        returns.append(evaluate_policy(model, env, n_eval_episodes=1, return_episode_rewards=True)[0][0])
    return np.array(returns)


def test_adaptation_learns_on_the_point_robot():
    # 20 meta-iterations of 10 tasks x (5 + 5) episodes: 40k steps, about 15 s on one core. Measured with
    # seed 0: untrained -23.4, adapted -11.5, unadapted -16.5 (random -24, task-blind -16, oracle -6);
    # seeds 1 and 2: adapted above unadapted by 5.2 and 3.9.
    model = MAMLPPO(
        "MlpPolicy",
        gym.make(POINT),
        meta_batch_size=10,
        n_inner_episodes=5,
        n_train_tasks=50,
        learning_rate=3e-3,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32], log_std_init=-0.5),
    )
    untrained, _ = evaluate_maml(model, gym.make(POINT), model.test_tasks, n_explore_steps=200, seed=0)
    model.learn(total_timesteps=40_000)
    adapted, _ = evaluate_maml(model, gym.make(POINT), model.test_tasks, n_explore_steps=200, seed=0)
    unadapted = unadapted_returns(model, model.test_tasks, seed=0)
    assert adapted.mean() > untrained.mean() + 5
    assert adapted.mean() > unadapted.mean() + 2
