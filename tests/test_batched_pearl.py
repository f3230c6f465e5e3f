"""PEARL with several envs: tasks collecting side by side, batched z inference (infer_z), the time split
and the progress bar.

The batched meta-test and its z estimates are in test_evaluation.py."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_pearl_kwargs
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_pearl import PEARL
from sb3_pearl.pearl.pearl import task_waves

ENV_ID = "SocialRL/PointRobot-v0"
# Three phases with different lengths, so that a count per phase shows which phase went where.
PHASES = {"n_prior_steps": 20, "n_posterior_steps": 10, "n_extra_posterior_steps": 15}


def batched_model(n_envs: int, **overrides) -> PEARL:
    kwargs = tiny_pearl_kwargs(n_train_tasks=6, n_tasks_per_iteration=3, **PHASES)
    kwargs.update(overrides)
    return PEARL("RBFContextPolicy", make_vec_env(ENV_ID, n_envs=n_envs), **kwargs)


# -- waves ------------------------------------------------------------------------------------------------
def test_task_waves_put_each_draw_once_and_repeats_in_later_waves():
    waves = task_waves(np.array([3, 7, 3, 9, 1, 3, 7]), width=4)
    assert [wave.tolist() for wave in waves] == [[3, 7, 9, 1], [3, 7], [3]]
    assert [wave.tolist() for wave in task_waves(np.array([5, 2, 5]), width=1)] == [[5], [2], [5]]
    assert task_waves(np.array([], dtype=np.int64), width=3) == []
    with pytest.raises(ValueError, match="width must be >= 1"):
        task_waves(np.array([1]), width=0)


# -- batched collection -----------------------------------------------------------------------------------
def test_batched_collection_fills_each_tasks_buffers_with_the_counts_of_every_phase(monkeypatch):
    model = batched_model(n_envs=3)
    rounds = []
    collect_round = model._collect_round

    def record(callback, task_indices):
        rounds.append(task_indices.copy())
        assert len(set(task_indices.tolist())) == len(task_indices) <= 3
        return collect_round(callback, task_indices)

    monkeypatch.setattr(model, "_collect_round", record)
    model.learn(total_timesteps=400)
    per_round = sum(PHASES.values())
    drawn = np.bincount(np.concatenate(rounds), minlength=6)
    # Initial collection: 6 tasks x 40 steps in two waves of 3, then whole iterations of 3 x 45 steps.
    assert drawn.sum() == 3 * model.n_iterations
    np.testing.assert_array_equal(model.replay_buffer.sizes(), 40 + per_round * drawn)
    assert model.num_timesteps == model.replay_buffer.sizes().sum() == 6 * 40 + per_round * drawn.sum()
    # Each task's encoder round holds the prior and posterior steps of its latest round only.
    expected_encoder = np.where(drawn > 0, PHASES["n_prior_steps"] + PHASES["n_posterior_steps"], 40)
    np.testing.assert_array_equal(model.replay_buffer.encoder_count, expected_encoder)


def test_batched_collection_stores_each_transition_under_its_own_task():
    model = batched_model(n_envs=3)
    model.learn(total_timesteps=400)
    buffer = model.replay_buffer
    for task_index, goal in enumerate(model.train_tasks):
        slots = np.flatnonzero(buffer.is_transition[task_index])
        next_positions = buffer.observations[task_index, (slots + 1) % buffer.buffer_size]
        # The point robot's reward is minus the distance of the next position to the task's goal.
        expected = -np.hypot(*(next_positions - goal.astype(np.float32)).T)
        np.testing.assert_allclose(buffer.rewards[task_index, slots], expected, rtol=1e-5, atol=1e-5)


def test_batched_collection_is_deterministic_per_seed():
    first = batched_model(n_envs=3)  # the seed sets the global generators: build and train one at a time
    first.learn(total_timesteps=400)
    second = batched_model(n_envs=3)
    second.learn(total_timesteps=400)
    for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True):
        assert th.equal(a, b)
    np.testing.assert_array_equal(first.replay_buffer.observations, second.replay_buffer.observations)


def test_a_single_env_model_collects_one_task_at_a_time(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(total_timesteps=300)
    assert model.env.num_envs == 1
    assert model.num_timesteps == model.replay_buffer.sizes().sum() == 320


# -- batched z inference (trained_model: conftest.py) -----------------------------------------------------
def test_infer_z_row_j_is_adapt_with_seed_plus_j(trained_model):
    tasks = trained_model.test_tasks[:3]
    vec_env = make_vec_env(ENV_ID, n_envs=3)
    for index, task in enumerate(tasks):
        vec_env.env_method("set_task", task, indices=[index])
    z = trained_model.infer_z(vec_env, n_steps=25, posterior="product", seed=4)
    single = gym.make(ENV_ID)
    for index, task in enumerate(tasks):
        single.unwrapped.set_task(task)
        adapted = trained_model.adapt(single, n_steps=25, posterior="product", seed=4 + index)
        np.testing.assert_allclose(z[index].numpy(), adapted, rtol=1e-4, atol=1e-6)


def test_infer_z_leaves_the_global_random_state_and_the_policys_z_alone(trained_model):
    trained_model.policy.set_z(th.ones(2))
    state = th.get_rng_state()
    trained_model.infer_z(make_vec_env(ENV_ID, n_envs=2), n_steps=10, seed=0)
    assert th.equal(th.get_rng_state(), state)
    assert th.equal(trained_model.policy.z, th.ones(2))


def test_explore_context_is_the_context_infer_z_reads_its_posterior_from(trained_model):
    vec_env = make_vec_env(ENV_ID, n_envs=2)
    for index, task in enumerate(trained_model.test_tasks[:2]):
        vec_env.env_method("set_task", task, indices=[index])
    context = trained_model.explore_context(vec_env, n_steps=15, seed=3)
    assert context.shape == (2, 15, trained_model.context_dim)
    z = trained_model.infer_z(vec_env, n_steps=15, posterior="product", seed=3)
    th.testing.assert_close(trained_model.encoder.posterior(context)[0], z)
    # The reward column is the env's reward of the transition (point robot: minus the distance of the next
    # position, the next row's observation, to the goal).
    obs_dim = trained_model.observation_space.shape[0]
    reward_index = obs_dim + trained_model.action_space.shape[0]
    next_positions = context[:, 1:, :obs_dim].numpy()
    goals = np.stack([np.asarray(task, dtype=np.float32) for task in trained_model.test_tasks[:2]])
    expected = -np.linalg.norm(next_positions - goals[:, None, :], axis=-1)
    np.testing.assert_allclose(context[:, :-1, reward_index].numpy(), expected, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="n_steps must be >= 1"):
        trained_model.explore_context(vec_env, n_steps=0)


def test_adapt_refuses_a_vec_env_of_several_envs(trained_model):
    with pytest.raises(ValueError, match="infer_z"):
        trained_model.adapt(make_vec_env(ENV_ID, n_envs=2))


# -- time split -------------------------------------------------------------------------------------------
def test_every_iteration_logs_its_cpu_seconds_per_phase(point_env):
    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.set_logger(configure(None, []))
    rows = []
    dump = model.logger.dump

    def keep_row(step=0):
        rows.append(dict(model.logger.name_to_value))
        dump(step)

    model.logger.dump = keep_row
    model.learn(total_timesteps=300)
    assert len(rows) == model.n_iterations == 2
    for row in rows:
        assert row["time/collect_s"] > 0 and row["time/train_s"] > 0 and row["time/eval_s"] >= 0


# -- the progress bar -------------------------------------------------------------------------------------
def test_the_progress_bar_counts_the_steps_that_count(monkeypatch):
    from sb3_pearl.pearl.pearl import TimestepProgressBarCallback

    counts = []
    close = TimestepProgressBarCallback._on_training_end

    def record(self):
        counts.append(self.pbar.n)
        close(self)

    monkeypatch.setattr(TimestepProgressBarCallback, "_on_training_end", record)
    model = batched_model(n_envs=4)  # 3 tasks per iteration: a sub-env is idle in every round
    model.learn(total_timesteps=400, progress_bar=True)
    assert counts == [model.num_timesteps]
