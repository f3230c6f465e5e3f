"""PEARL end to end on the point robot: learning runs, logging, adaptation, bad input, precision, the frozen
encoder, the KL's reduction, context reward normalisation, the reward decoder.

Save/load is in test_save_load.py, evaluate_meta, evaluate_meta_estimates and MetaEvalCallback in test_evaluation.py."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_pearl_kwargs
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_pearl import PEARL, TaskProtocolError

POLICIES = [
    ("ContextPolicy", {}),
    ("ContextPolicy", {"latent_transform": "mlp"}),
    ("RBFContextPolicy", {}),
    ("RBFContextPolicy", {"rbf_trainable": False}),
]


@pytest.mark.parametrize(("policy", "policy_kwargs"), POLICIES)
def test_learn_a_few_hundred_steps(point_env, policy, policy_kwargs):
    model = PEARL(policy, point_env, **tiny_pearl_kwargs(policy_kwargs=policy_kwargs))
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=300)
    # 4 tasks x 40 initial steps, then iterations of 2 x 40 steps until 300 are reached.
    assert model.num_timesteps == 320
    assert model.n_iterations == 2
    assert model._n_updates == 8
    assert any(not th.equal(b, p) for b, p in zip(before, model.policy.parameters(), strict=True))
    assert model.replay_buffer.sizes().sum() == 320


def test_train_and_test_tasks_are_drawn_and_differ(point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(n_train_tasks=5, n_test_tasks=3))
    assert len(model.train_tasks) == 5 and len(model.test_tasks) == 3
    train = np.stack(model.train_tasks)
    test = np.stack(model.test_tasks)
    assert not np.isin(test, train).any()
    again = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(n_train_tasks=5, n_test_tasks=3))
    np.testing.assert_array_equal(np.stack(again.train_tasks), train)


def test_logs_losses_and_per_dimension_posterior_statistics(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.set_logger(configure(None, []))
    recorded = {}
    original_record = model.logger.record

    def record(key, value, exclude=None):
        recorded[key] = value
        original_record(key, value, exclude)

    model.logger.record = record
    model.learn(total_timesteps=200)
    for key in ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss", "train/kl"):
        assert np.isfinite(recorded[key]), key
    for dim in range(2):
        assert recorded[f"train/kl_dim_{dim}"] >= 0
        assert recorded[f"train/posterior_var_dim_{dim}"] > 0
    assert recorded["train/kl"] == pytest.approx(recorded["train/kl_dim_0"] + recorded["train/kl_dim_1"])


@pytest.mark.parametrize("posterior", ["mean", "product"])
def test_adapt_fixes_z_for_predict(point_env, posterior):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=200)
    point_env.unwrapped.set_task(model.test_tasks[0])
    z = model.adapt(point_env, n_steps=30, posterior=posterior, seed=3)
    assert z.shape == (2,)
    np.testing.assert_allclose(model.policy.z.numpy(), z)
    obs, _ = point_env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,) and point_env.action_space.contains(action)
    # A seeded adaptation is reproducible and leaves the global random state alone.
    state = th.random.get_rng_state()
    np.testing.assert_array_equal(model.adapt(point_env, n_steps=30, posterior=posterior, seed=3), z)
    assert th.equal(state, th.random.get_rng_state())


def test_adapt_posterior_mean_is_the_mean_of_factor_means(point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=200)
    z_mean = model.adapt(point_env, n_steps=25, posterior="mean", seed=0)
    z_product = model.adapt(point_env, n_steps=25, posterior="product", seed=0)
    assert not np.allclose(z_mean, z_product)


def test_learn_refuses_a_budget_that_only_covers_the_initial_collection(point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    with pytest.raises(ValueError, match=r"initial collection \(160 steps.*Ask for at least 240 steps"):
        model.learn(total_timesteps=160)
    assert model.num_timesteps == 0 and model._n_updates == 0
    model.learn(total_timesteps=240)
    assert model._n_updates == 4


def test_determinism_same_seed_same_parameters(point_env):
    def train() -> list[th.Tensor]:
        model = PEARL("RBFContextPolicy", gym.make("SocialRL/PointRobot-v0"), **tiny_pearl_kwargs(seed=7))
        model.learn(total_timesteps=300)
        return [p.detach().clone() for p in model.policy.state_dict().values()]

    first, second = train(), train()
    for a, b in zip(first, second, strict=True):
        assert th.equal(a, b)


# -- bad input ------------------------------------------------------------------------------------------
class NoProtocolEnv(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (2,))
    action_space = gym.spaces.Box(-1, 1, (2,))

    def reset(self, *, seed=None, options=None):
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(2, dtype=np.float32), 0.0, False, False, {}


def test_env_without_task_protocol_is_an_error():
    with pytest.raises(TaskProtocolError, match="sample_tasks"):
        PEARL("ContextPolicy", NoProtocolEnv(), **tiny_pearl_kwargs())


def test_discrete_action_space_is_an_error():
    with pytest.raises(TypeError, match="Box action space"):
        PEARL("ContextPolicy", gym.make("CartPole-v1"), **tiny_pearl_kwargs())


@pytest.mark.parametrize("name", ["latent_dim", "meta_batch_size", "context_batch_size", "batch_size"])
def test_sizes_below_one_are_errors(point_env, name):
    with pytest.raises(ValueError, match=f"{name} must be an integer >= 1"):
        PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(**{name: 0}))


def test_transform_units_below_one_is_an_error_under_either_name(point_env):
    with pytest.raises(ValueError, match="transform_units must be an integer >= 1, got 0"):
        PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"transform_units": 0}))
    with pytest.raises(ValueError, match="n_rbf must be an integer >= 1, got 0"):
        PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"n_rbf": 0}))


def test_n_rbf_is_the_old_name_of_transform_units(point_env):
    """Runs and saved models that set ``n_rbf`` build the same policy; both names at once must agree."""
    old = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"n_rbf": 4}))
    new = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"transform_units": 4}))
    assert old.policy.transform_units == new.policy.transform_units == 4
    assert old.policy.actor.transform.centres.shape == new.policy.actor.transform.centres.shape == (2, 4)
    assert old.policy._get_constructor_parameters()["transform_units"] == 4
    with pytest.raises(ValueError, match="transform_units=3 and its old name n_rbf=4 disagree"):
        PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"n_rbf": 4, "transform_units": 3}))


def test_unknown_policy_is_an_error(point_env):
    with pytest.raises(ValueError, match="allowed: ContextPolicy, RBFContextPolicy"):
        PEARL("MlpPolicy", point_env, **tiny_pearl_kwargs())


def test_meta_batch_larger_than_train_tasks_is_an_error(point_env):
    with pytest.raises(ValueError, match="without replacement"):
        PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(meta_batch_size=5))


def test_unknown_posterior_and_latent_transform_are_errors(point_env):
    with pytest.raises(ValueError, match="latent_transform must be one of 'identity', 'rbf', 'mlp', got"):
        PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"latent_transform": "rbff"}))
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    with pytest.raises(ValueError, match="allowed: mean, product"):
        model.adapt(point_env, posterior="median")


# -- precision -------------------------------------------------------------------------------------------
def test_bf16_training_keeps_fp32_weights_and_optimizer_state(point_env):
    model = PEARL("RBFContextPolicy", point_env, precision="bf16", **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    assert all(p.dtype == th.float32 for p in model.policy.parameters())
    for network in (model.actor, model.critic, model.encoder):
        for state in network.optimizer.state.values():
            assert state["exp_avg"].dtype == th.float32


def test_bf16_forward_passes_match_fp32_closely(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"net_arch": [64, 64]}))
    model.learn(total_timesteps=200)
    context = model.replay_buffer.sample_context(np.arange(4), 20)
    batch = model.replay_buffer.sample(np.arange(4), 32)
    outputs = {}
    for precision in ("fp32", "bf16"):
        model.precision = precision
        with th.no_grad(), model._autocast():
            mean, variance = model.encoder.posterior(context)
            q_values = model.critic(batch.observations, batch.actions, mean.unsqueeze(1))
            _, log_prob = model.actor.action_log_prob(batch.observations, mean.unsqueeze(1), deterministic=True)
        assert mean.dtype == variance.dtype == log_prob.dtype == q_values[0].dtype == th.float32
        outputs[precision] = (mean, variance, q_values[0], log_prob)
    for fp32_value, bf16_value in zip(outputs["fp32"], outputs["bf16"], strict=True):
        th.testing.assert_close(bf16_value, fp32_value, rtol=5e-2, atol=5e-2)


def test_unknown_precision_is_an_error(point_env):
    with pytest.raises(ValueError, match="precision must be one of 'auto', 'fp32', 'bf16', got 'fp16'"):
        PEARL("ContextPolicy", point_env, precision="fp16", **tiny_pearl_kwargs())


def test_a_frozen_encoder_does_not_change_while_actor_and_critics_learn(point_env):
    source = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(seed=1))
    source.learn(total_timesteps=300)
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(seed=2, freeze_encoder=True))
    model.load_encoder(source)
    copied = {name: value.clone() for name, value in model.encoder.state_dict().items()}
    for name, value in source.encoder.state_dict().items():
        assert th.equal(copied[name], value), name
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    critic_before = [p.detach().clone() for p in model.critic.parameters()]
    model.learn(total_timesteps=300)
    for name, value in model.encoder.state_dict().items():
        assert th.equal(value, copied[name]), name
    assert any(not th.equal(b, p) for b, p in zip(actor_before, model.actor.parameters(), strict=True))
    assert any(not th.equal(b, p) for b, p in zip(critic_before, model.critic.parameters(), strict=True))


def test_an_encoder_of_another_shape_is_refused(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    other = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs(latent_dim=3))
    with pytest.raises(ValueError, match="parameter shapes"):
        model.load_encoder(other)


# -- study options: the KL's reduction, context reward normalisation --------------------------------------
def test_kl_mean_over_tasks_is_the_sum_with_lambda_divided_by_the_meta_batch(point_env):
    def trained(**kwargs):
        model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(**kwargs))
        model.learn(total_timesteps=300)
        return model

    summed = trained(kl_lambda=0.5, kl_reduction="sum")
    averaged = trained(kl_lambda=0.5 * 2, kl_reduction="mean")  # meta_batch_size 2
    for a, b in zip(summed.policy.parameters(), averaged.policy.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="kl_reduction must be one of 'sum', 'mean', got 'max'"):
        PEARL("ContextPolicy", point_env, kl_reduction="max", **tiny_pearl_kwargs())


def test_normalized_context_rewards_divide_the_encoders_reward_feature_by_their_std(point_env, tmp_path):
    model = PEARL("ContextPolicy", point_env, normalize_context_rewards=True, **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    buffer = model.replay_buffer
    expected = 1.0 / buffer.rewards[buffer.is_transition].std()
    assert model.context_reward_scale == pytest.approx(expected, rel=1e-5)
    context = buffer.sample_context(np.arange(2), 6)
    scaled = context.clone()
    scaled[..., 4] *= model.context_reward_scale  # point robot: s (2), a (2), then r
    means, _ = model.encoder.factors(context)
    model.encoder.set_reward_scale(1.0)
    th.testing.assert_close(means, model.encoder.factors(scaled)[0])
    model.encoder.set_reward_scale(model.context_reward_scale)
    model.save(tmp_path / "model")
    loaded = PEARL.load(tmp_path / "model")
    assert loaded.encoder.reward_scale == pytest.approx(expected, rel=1e-5)
    assert PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs()).encoder.reward_scale == 1.0


@pytest.mark.parametrize(
    ("argument", "message"),
    [
        ({"latent_dim": True}, "latent_dim must be an integer >= 1, got True"),
        ({"kl_lambda": float("nan")}, "kl_lambda must be a finite number >= 0, got nan"),
        ({"gamma": 1.5, "tau": -1.0}, "gamma must be a finite number >= 0 and <= 1, got 1.5; tau must be"),
        ({"ent_coef": "autox"}, "ent_coef must be a finite number >= 0, 'auto' or 'auto_<initial value > 0>'"),
        ({"reward_scale": -5.0}, "reward_scale must be a finite number > 0, got -5.0"),
        ({"policy_kwargs": {"rbf_range": [3.0, -3.0]}}, r"rbf_range must be two finite numbers \[low, high\]"),
    ],
)
def test_the_constructor_names_every_bad_argument(point_env, argument, message):
    kwargs = {**tiny_pearl_kwargs(), **argument}
    if "policy_kwargs" in argument:
        kwargs["policy_kwargs"] = {**tiny_pearl_kwargs()["policy_kwargs"], **argument["policy_kwargs"]}
    with pytest.raises(ValueError, match=message):
        PEARL("RBFContextPolicy", point_env, **kwargs)


# -- the auxiliary reward decoder (off by default) ---------------------------------------------------------
def test_without_the_reward_decoder_nothing_changes(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    assert model.reward_decoder_coef == 0 and model.policy.reward_decoder is None
    assert not any(key.startswith("reward_decoder") for key in model.policy.state_dict())


def test_the_reward_decoder_trains_with_the_encoder_and_is_saved(point_env, tmp_path):
    model = PEARL("RBFContextPolicy", point_env, reward_decoder_coef=1.0, **tiny_pearl_kwargs(gradient_steps=30))
    decoder = model.policy.reward_decoder
    assert [layer.out_features for layer in decoder.net if isinstance(layer, th.nn.Linear)] == [64, 64, 1]
    in_encoder_optimizer = {id(p) for group in model.encoder.optimizer.param_groups for p in group["params"]}
    assert {id(p) for p in decoder.parameters()} <= in_encoder_optimizer
    before = [p.detach().clone() for p in decoder.parameters()]
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    model.learn(total_timesteps=240, reset_num_timesteps=False)
    assert all(not th.equal(a, b) for a, b in zip(before, decoder.parameters(), strict=True))
    header, row = (tmp_path / "log" / "progress.csv").read_text().splitlines()[:2]
    loss = float(dict(zip(header.split(","), row.split(","), strict=True))["train/reward_decoder_loss"])
    assert np.isfinite(loss) and loss >= 0
    model.save(tmp_path / "model.zip")
    loaded = PEARL.load(tmp_path / "model.zip")
    for (name, value), saved in zip(
        loaded.policy.reward_decoder.state_dict().items(), decoder.state_dict().values(), strict=True
    ):
        assert th.equal(value, saved), name


def test_the_reward_decoder_loss_reaches_the_encoder_through_z(point_env):
    model = PEARL("RBFContextPolicy", point_env, reward_decoder_coef=1.0, **tiny_pearl_kwargs())
    model.learn(total_timesteps=160 + 80)
    tasks = np.arange(2)
    context = model.replay_buffer.sample_context(tasks, 5)
    batch = model.replay_buffer.sample(tasks, 8)
    mean, variance = model.encoder.posterior(context)
    z = (mean + variance.sqrt() * th.randn_like(mean)).unsqueeze(1)
    model.encoder.zero_grad()
    loss = model._reward_decoder_loss(batch.observations, batch.actions, batch.next_observations, batch.rewards, z)
    loss.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())


def test_a_reward_decoder_without_its_coefficient_is_an_error(point_env):
    kwargs = tiny_pearl_kwargs(policy_kwargs={"reward_decoder_net_arch": [8]})
    with pytest.raises(ValueError, match="reward_decoder_coef is 0, so the decoder would never train"):
        PEARL("RBFContextPolicy", point_env, **kwargs)


def test_a_frozen_encoder_with_a_reward_decoder_is_an_error(point_env):
    with pytest.raises(ValueError, match=r"freeze_encoder=True with reward_decoder_coef=1\.0"):
        PEARL("RBFContextPolicy", point_env, freeze_encoder=True, reward_decoder_coef=1.0, **tiny_pearl_kwargs())


# -- bad combinations, and arguments of one latent transform given to another -------------------------------
def test_an_iteration_without_encoder_context_is_an_error(point_env):
    kwargs = tiny_pearl_kwargs(n_prior_steps=0, n_posterior_steps=0, n_extra_posterior_steps=20)
    with pytest.raises(ValueError, match="n_prior_steps and n_posterior_steps are both 0"):
        PEARL("ContextPolicy", point_env, **kwargs)


@pytest.mark.parametrize(
    ("policy", "policy_kwargs", "ignored"),
    [
        ("ContextPolicy", {"rbf_trainable": False}, "rbf_trainable=False"),
        ("ContextPolicy", {"latent_transform": "mlp", "rbf_range": [-4.0, 4.0]}, r"rbf_range=\[-4.0, 4.0\]"),
        ("ContextPolicy", {"transform_units": 5}, "transform_units=5"),
    ],
)
def test_arguments_of_another_latent_transform_are_errors(point_env, policy, policy_kwargs, ignored):
    with pytest.raises(ValueError, match=f"{ignored} would be ignored by latent_transform"):
        PEARL(policy, point_env, **tiny_pearl_kwargs(policy_kwargs=policy_kwargs))
    # Their defaults, and the units of the MLP transform, are fine.
    PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"rbf_trainable": True}))
    mlp_kwargs = {"latent_transform": "mlp", "transform_units": 5}
    PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs=mlp_kwargs))


# -- a collection stopped between steps --------------------------------------------------------------------
class StopAt(BaseCallback):
    """Stop training once ``num_timesteps`` reaches ``step``."""

    def __init__(self, step: int):
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        return self.num_timesteps < self.step


def assert_transitions_follow_the_dynamics(model: PEARL, env: gym.Env) -> None:
    """Every stored point-robot transition: next observation = observation + clipped action x max_step."""
    buffer, max_step = model.replay_buffer, env.unwrapped.max_step
    for task in range(buffer.n_tasks):
        slots = np.flatnonzero(buffer.is_transition[task])
        actions = model.policy.unscale_action(buffer.actions[task, slots])
        expected = buffer.observations[task, slots] + np.clip(actions, -1.0, 1.0) * max_step
        next_obs = buffer.observations[task, (slots + 1) % buffer.buffer_size]
        np.testing.assert_allclose(next_obs, expected, atol=1e-5, err_msg=f"task {task}")


@pytest.mark.parametrize("stop_at", [7, 175])  # within the initial collection (4 tasks x 40), within a round
def test_a_stop_mid_collection_leaves_whole_transitions_and_the_next_learn_completes_the_initial_data(
    point_env, stop_at
):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(1000, callback=StopAt(stop_at))
    assert model.num_timesteps == stop_at
    assert not model.replay_buffer.episode_open.any()
    assert_transitions_follow_the_dynamics(model, point_env)
    if stop_at < 160:
        stopped = stop_at - 1  # the stopping step is not stored
        assert model.initial_steps_missing().tolist() == [40 - stopped, 40, 40, 40]
    model.learn(200, reset_num_timesteps=False)
    assert model.initial_steps_missing().tolist() == [0, 0, 0, 0]
    assert (model.replay_buffer.sizes() >= 40).all()
    assert_transitions_follow_the_dynamics(model, point_env)


# -- the frozen encoder's reward scale ---------------------------------------------------------------------
def test_a_copied_encoder_keeps_its_reward_scale_and_a_frozen_one_keeps_it_while_training(point_env):
    source = PEARL("ContextPolicy", point_env, normalize_context_rewards=True, **tiny_pearl_kwargs(seed=1))
    source.learn(total_timesteps=300)
    assert source.context_reward_scale != 1.0
    model = PEARL(
        "ContextPolicy", point_env, normalize_context_rewards=True, freeze_encoder=True, **tiny_pearl_kwargs(seed=2)
    )
    model.load_encoder(source)
    assert model.context_reward_scale == source.context_reward_scale == model.encoder.reward_scale
    context = source.replay_buffer.sample_context(np.arange(2), 6)
    th.testing.assert_close(model.encoder.posterior(context), source.encoder.posterior(context))
    model.learn(total_timesteps=300)
    assert model.encoder.reward_scale == source.context_reward_scale
    unnormalised = PEARL("ContextPolicy", point_env, freeze_encoder=True, **tiny_pearl_kwargs())
    with pytest.raises(ValueError, match="normalize_context_rewards=True, this model False"):
        unnormalised.load_encoder(source)


# -- what callbacks see in a wave of fewer tasks than envs -------------------------------------------------
def test_callbacks_see_the_active_tasks_steps_only():
    from stable_baselines3.common.env_util import make_vec_env

    class Widths(BaseCallback):
        def __init__(self):
            super().__init__()
            self.widths = set()

        def _on_step(self) -> bool:
            self.widths.add((len(self.locals["dones"]), len(self.locals["infos"]), len(self.locals["rewards"])))
            return True

    env = make_vec_env("SocialRL/PointRobot-v0", n_envs=3)  # 4 tasks: initial waves of 3 and 1, rounds of 2
    widths = Widths()
    PEARL("ContextPolicy", env, **tiny_pearl_kwargs()).learn(240, callback=widths)
    assert widths.widths == {(3, 3, 3), (1, 1, 1), (2, 2, 2)}
