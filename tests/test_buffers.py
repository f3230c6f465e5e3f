"""MultiTaskReplayBuffer: task separation, next observations, encoder rounds, capacity, pickling."""

import pickle

import numpy as np
import pytest
from gymnasium import spaces

from sb3_pearl.pearl.buffers import MultiTaskReplayBuffer

OBS_SPACE = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
ACTION_SPACE = spaces.Box(-1, 1, shape=(2,), dtype=np.float32)


def make_buffer(n_tasks=3, buffer_size=100, encoder_capacity=50, **kwargs) -> MultiTaskReplayBuffer:
    return MultiTaskReplayBuffer(
        buffer_size, OBS_SPACE, ACTION_SPACE, n_tasks, encoder_capacity, device="cpu", **kwargs
    )


def fill_episode(buffer, task, n_steps, start=0.0, to_encoder=True, terminated_at_end=False):
    """Add an episode whose observation t is (task, start + t, 0) and whose reward is start + t."""
    for t in range(n_steps):
        obs = np.array([task, start + t, 0.0])
        next_obs = np.array([task, start + t + 1, 0.0])
        last = t == n_steps - 1
        buffer.add(task, obs, next_obs, np.array([task, t]), start + t, last and terminated_at_end, last, to_encoder)


def test_samples_come_from_the_requested_tasks():
    np.random.seed(0)
    buffer = make_buffer()
    for task in range(3):
        fill_episode(buffer, task, 20)
    batch = buffer.sample(np.array([2, 0]), batch_size=64)
    assert batch.observations.shape == (2, 64, 3)
    assert batch.actions.shape == (2, 64, 2)
    assert batch.rewards.shape == batch.dones.shape == (2, 64, 1)
    assert (batch.observations[0, :, 0] == 2).all() and (batch.observations[1, :, 0] == 0).all()
    assert (batch.actions[0, :, 0] == 2).all()


def test_next_observations_follow_their_observations_across_episodes():
    np.random.seed(1)
    buffer = make_buffer(n_tasks=1)
    fill_episode(buffer, 0, 5, start=0.0, terminated_at_end=True)
    fill_episode(buffer, 0, 5, start=100.0)
    assert buffer.sizes().tolist() == [10]
    batch = buffer.sample(np.array([0]), batch_size=500)
    np.testing.assert_array_equal(batch.next_observations[..., 1], batch.observations[..., 1] + 1)
    np.testing.assert_array_equal(batch.rewards[..., 0], batch.observations[..., 1])
    terminal = batch.observations[0, :, 1] == 4
    assert (batch.dones[0, terminal, 0] == 1).all() and (batch.dones[0, ~terminal, 0] == 0).all()
    # Final next observations take a slot but are never sampled as transitions.
    assert set(batch.observations[0, :, 1].tolist()) == {*range(5), *range(100, 105)}


def test_encoder_buffer_holds_only_the_latest_round():
    np.random.seed(2)
    buffer = make_buffer(n_tasks=2)
    buffer.start_encoder_round(0)
    fill_episode(buffer, 0, 10, start=0.0)
    buffer.start_encoder_round(0)
    fill_episode(buffer, 0, 10, start=50.0)
    fill_episode(buffer, 0, 10, start=90.0, to_encoder=False)
    context = buffer.sample_context(np.array([0]), 200)
    assert context.shape == (1, 200, buffer.context_dim)
    observed = context[0, :, 1]
    assert ((observed >= 50) & (observed < 60)).all()
    # The RL batch still draws from everything.
    rl_obs = buffer.sample(np.array([0]), 500).observations[0, :, 1]
    assert (rl_obs < 10).any() and (rl_obs >= 90).any()


def test_context_layout_with_and_without_next_observation():
    for use_next in (False, True):
        buffer = make_buffer(n_tasks=1, use_next_obs_in_context=use_next)
        fill_episode(buffer, 0, 4, start=10.0)
        context = buffer.sample_context(np.array([0]), 8)[0]
        assert context.shape == (8, 3 + 2 + 1 + (3 if use_next else 0))
        np.testing.assert_array_equal(context[:, 5], context[:, 1])  # reward == obs[1] by construction
        if use_next:
            np.testing.assert_array_equal(context[:, 7], context[:, 1] + 1)


def test_ring_overwrites_oldest_data():
    np.random.seed(3)
    buffer = make_buffer(n_tasks=1, buffer_size=12)
    buffer.start_encoder_round(0)
    fill_episode(buffer, 0, 5, start=0.0)  # slots 0-5
    buffer.start_encoder_round(0)
    fill_episode(buffer, 0, 5, start=100.0)  # slots 6-11
    buffer.start_encoder_round(0)
    fill_episode(buffer, 0, 5, start=200.0)  # wraps onto slots 0-5
    observed = set(buffer.sample(np.array([0]), 400).observations[0, :, 1].tolist())
    assert observed == {*range(100, 105), *range(200, 205)}


def test_round_that_overwrites_its_own_context_is_an_error():
    buffer = make_buffer(n_tasks=1, buffer_size=8, encoder_capacity=20)
    buffer.start_encoder_round(0)
    with pytest.raises(ValueError, match="buffer_size per task"):
        fill_episode(buffer, 0, 10)


def test_encoder_round_over_capacity_is_an_error():
    buffer = make_buffer(n_tasks=1, encoder_capacity=3)
    buffer.start_encoder_round(0)
    with pytest.raises(ValueError, match="capacity of 3"):
        fill_episode(buffer, 0, 5)


def test_sampling_an_empty_task_is_an_error():
    buffer = make_buffer()
    fill_episode(buffer, 0, 3)
    with pytest.raises(ValueError, match=r"tasks \[1\]"):
        buffer.sample(np.array([0, 1]), 4)


def test_pickle_round_trip_keeps_data_and_capacity():
    np.random.seed(4)
    buffer = make_buffer()
    for task in range(3):
        buffer.start_encoder_round(task)
        fill_episode(buffer, task, 7 + task, start=10.0 * task)
    restored = pickle.loads(pickle.dumps(buffer))
    assert restored.observations.shape == buffer.observations.shape
    for name in ("observations", "actions", "rewards", "dones", "is_transition", "encoder_slots", "pos"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name))
    # Only the written part is pickled.
    assert len(pickle.dumps(buffer)) < buffer.observations.nbytes
