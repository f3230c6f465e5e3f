"""Save/load of every algorithm: PEARL (identical adapted actions in a fresh process, buffers, optimizers,
space mismatches), RL2 and MAML-PPO (the same parameters, tasks and meta-test after loading).

Loading without unpickling anything is in test_safe_loading.py."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import parameters_of, tiny_pearl_kwargs, tiny_rl2
from stable_baselines3 import SAC

from sb3_pearl import PEARL
from sb3_pearl.maml_ppo import MAMLPPO
from sb3_pearl.rl2 import RL2, evaluate_rl2

POINT = "SocialRL/PointRobot-v0"

ADAPT_AND_ACT = textwrap.dedent(
    """
    import sys
    import gymnasium as gym
    import numpy as np
    import envs
    from sb3_pearl import PEARL

    env = gym.make("SocialRL/PointRobot-v0")
    model = PEARL.load(sys.argv[1], env=env, device="cpu")
    env.unwrapped.set_task(model.test_tasks[1])
    model.adapt(env, n_steps=30, seed=11)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    actions, _ = model.predict(obs, deterministic=True)
    np.save(sys.argv[2], actions)
    """
)


def adapted_actions(model: PEARL, env: gym.Env) -> np.ndarray:
    env.unwrapped.set_task(model.test_tasks[1])
    model.adapt(env, n_steps=30, seed=11)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    return model.predict(obs, deterministic=True)[0]


# -- PEARL ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["ContextPolicy", "RBFContextPolicy"])
def test_adapted_actions_identical_in_a_fresh_process(tmp_path, point_env, policy):
    model = PEARL(policy, point_env, device="cpu", **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    model.save(tmp_path / "model.zip")
    expected = adapted_actions(model, point_env)
    script = tmp_path / "adapt.py"
    script.write_text(ADAPT_AND_ACT)
    subprocess.run(
        [sys.executable, str(script), str(tmp_path / "model.zip"), str(tmp_path / "actions.npy")], check=True
    )
    np.testing.assert_array_equal(np.load(tmp_path / "actions.npy"), expected)


def test_load_restores_networks_optimizers_tasks_and_z(tmp_path, point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    model.policy.set_z(np.array([0.25, -1.5]))
    model.save(tmp_path / "model")
    loaded = PEARL.load(tmp_path / "model", env=point_env)
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key
    th.testing.assert_close(loaded.policy.z, th.tensor([0.25, -1.5]))
    for name in ("actor", "critic", "encoder"):
        saved = getattr(model, name).optimizer.state_dict()["state"]
        restored = getattr(loaded, name).optimizer.state_dict()["state"]
        assert saved.keys() == restored.keys() and len(saved) > 0
        for index in saved:
            assert th.equal(saved[index]["exp_avg"], restored[index]["exp_avg"])
    assert th.equal(model.log_ent_coef, loaded.log_ent_coef)
    np.testing.assert_array_equal(np.stack(model.train_tasks), np.stack(loaded.train_tasks))
    np.testing.assert_array_equal(np.stack(model.test_tasks), np.stack(loaded.test_tasks))
    assert loaded.n_iterations == model.n_iterations
    # Training goes on after loading: tasks without data collect their initial steps again.
    loaded.learn(total_timesteps=200, reset_num_timesteps=False)
    assert loaded.num_timesteps > model.num_timesteps


def test_replay_buffer_round_trip(tmp_path, point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    for name in ("observations", "actions", "rewards", "dones", "is_transition", "encoder_slots", "encoder_count"):
        np.testing.assert_array_equal(getattr(other.replay_buffer, name), getattr(model.replay_buffer, name))


def test_replay_buffer_of_other_shape_is_an_error(tmp_path, point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=200)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs(n_train_tasks=3))
    with pytest.raises(ValueError, match="tasks, obs dim, action dim"):
        other.load_replay_buffer(tmp_path / "buffer.pkl")


def test_loading_with_different_spaces_is_an_error(tmp_path, point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    model.save(tmp_path / "model")
    wider = gym.make("SocialRL/PointRobot-v0")
    wider.unwrapped.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    wider.observation_space = wider.unwrapped.observation_space
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        PEARL.load(tmp_path / "model", env=wider)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"foo": 1}, r"unknown argument\(s\) foo; allowed: meta_batch_size, batch_size,"),
        ({"kl_lambda": -1.0}, "kl_lambda must be a finite number >= 0"),
        ({"precision": "fp16"}, "precision must be"),
        ({"latent_dim": 7}, r"latent_dim shape\(s\) the saved networks or tasks and cannot change on load"),
        # Valid one by one, not with the saved settings (n_train_tasks 4 in tiny_pearl_kwargs).
        ({"meta_batch_size": 5}, r"meta_batch_size \(5\) exceeds n_train_tasks \(4\)"),
        ({"n_prior_steps": 0, "n_extra_posterior_steps": 0}, "An iteration would collect no environment steps"),
        ({"reward_decoder_coef": 0.5}, "saved without one"),
    ],
)
def test_load_refuses_arguments_the_constructor_would_refuse(tmp_path, point_env, kwargs, message):
    PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs()).save(tmp_path / "model")
    with pytest.raises(ValueError, match=message):
        PEARL.load(tmp_path / "model", env=point_env, **kwargs)
    assert PEARL.load(tmp_path / "model", env=point_env, kl_lambda=0.5).kl_lambda == 0.5


def test_load_names_files_that_are_no_pearl_model(tmp_path, point_env):
    (tmp_path / "text.zip").write_text("not a zip")
    with pytest.raises(ValueError, match=r"text\.zip is not a model zip saved by PEARL\.save"):
        PEARL.load(tmp_path / "text.zip")
    sac = SAC("MlpPolicy", point_env, buffer_size=100)
    sac.save(tmp_path / "sac.zip")
    with pytest.raises(ValueError, match=r"sac.zip is not a PEARL model: its data has no latent_dim.*SAC.load"):
        PEARL.load(tmp_path / "sac.zip")


# -- RL2 --------------------------------------------------------------------------------------------------
def test_rl2_save_load_identity(tmp_path):
    model = tiny_rl2()
    model.learn(200)
    model.save(tmp_path / "rl2.zip")
    loaded = RL2.load(tmp_path / "rl2.zip", env=gym.make(POINT))
    for (name, saved), restored in zip(
        model.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True
    ):
        assert th.equal(saved, restored), name
    assert loaded.n_explore_steps == 30 and len(loaded.train_tasks) == 4
    for original, restored in zip(model.test_tasks, loaded.test_tasks, strict=True):
        np.testing.assert_array_equal(original, restored)
    before, _ = evaluate_rl2(model, gym.make(POINT), model.test_tasks, seed=0)
    after, _ = evaluate_rl2(loaded, gym.make(POINT), loaded.test_tasks, seed=0)
    np.testing.assert_array_equal(before, after)
    loaded.learn(100)  # the plain env became a trial env again


# -- MAML-PPO ---------------------------------------------------------------------------------------------
def test_maml_ppo_save_load_identity(maml_model, point_env, tmp_path):
    maml_model.learn(total_timesteps=160)
    maml_model.save(tmp_path / "maml")
    loaded = MAMLPPO.load(tmp_path / "maml", env=gym.make(POINT))
    for name, value in parameters_of(maml_model).items():
        assert th.equal(value, dict(loaded.policy.named_parameters())[name]), name
    np.testing.assert_array_equal(np.stack(loaded.train_tasks), np.stack(maml_model.train_tasks))
    np.testing.assert_array_equal(np.stack(loaded.test_tasks), np.stack(maml_model.test_tasks))
    assert (loaded.n_iterations, loaded.num_timesteps, loaded.inner_lr) == (1, 160, maml_model.inner_lr)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 2)).astype(np.float32)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], maml_model.predict(obs, deterministic=True)[0]
    )
    for candidate in (maml_model, loaded):
        point_env.unwrapped.set_task(maml_model.test_tasks[0])
        candidate.adapt(point_env, n_steps=40, seed=5)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], maml_model.predict(obs, deterministic=True)[0]
    )
    # Adapted parameters are not saved: a model saved after adapt() loads as theta.
    maml_model.save(tmp_path / "adapted")
    assert MAMLPPO.load(tmp_path / "adapted").adapted_parameters is None


def test_a_set_encoder_model_adapts_identically_after_loading(tmp_path, point_env):
    """policy_kwargs.context_aggregation: mean_pool is saved with the model and rebuilt by load."""
    model = PEARL(
        "RBFContextPolicy", point_env, **tiny_pearl_kwargs(policy_kwargs={"context_aggregation": "mean_pool"})
    )
    model.learn(total_timesteps=300)
    model.save(tmp_path / "model.zip")
    loaded = PEARL.load(tmp_path / "model.zip", env=point_env, device="cpu")
    assert loaded.encoder.aggregation == "mean_pool" and loaded.encoder.head is not None
    np.testing.assert_array_equal(adapted_actions(loaded, point_env), adapted_actions(model, point_env))
    for estimate in ("product", "sample", "online"):
        loaded.adapt(point_env, n_steps=30, posterior=estimate, seed=3)
    with pytest.raises(ValueError, match="'mean' estimate averages per-transition factors"):
        loaded.adapt(point_env, n_steps=30, posterior="mean", seed=3)
