"""The encoder-capacity probe: a reward model that learns a task from its context, its scores and a run's
end-to-end evaluation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from conftest import POINT_ROBOT, train_cli

from research.experiments.encoder_capacity import (
    Explorations,
    RewardModel,
    evaluate_run,
    pooled_r_squared,
    score,
    train_reward_model,
)
from sb3_pearl.pearl.encoder import ContextEncoder


def linear_family(weights: np.ndarray, n_transitions: int, seed: int) -> Explorations:
    """Transitions (s, r) with r = w * s, one weight w per task, s uniform in [-1, 1]."""
    states = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(len(weights), n_transitions))
    contexts = th.as_tensor(np.stack([states, weights[:, None] * states], axis=-1), dtype=th.float32)
    codes = th.as_tensor(weights[:, None], dtype=th.float32)
    return Explorations(contexts, np.zeros((len(weights), n_transitions, 0)), reward_index=1, codes=codes)


def weights(n_tasks: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=n_tasks)


def test_pooled_r_squared_is_one_for_the_truth_and_zero_for_the_mean():
    truth = np.array([[1.0, 2.0], [3.0, 6.0]])
    assert pooled_r_squared(truth, truth) == pytest.approx(1.0)
    assert pooled_r_squared(truth, np.full_like(truth, truth.mean())) == pytest.approx(0.0)


def test_a_trained_encoder_infers_held_out_tasks_that_a_blind_decoder_cannot():
    """Each task's sign and slope show only in its rewards: the blind decoder predicts about 0 everywhere,
    the encoder reads the weight from the context, and the decoder told the weight is the ceiling."""
    train = linear_family(weights(60, seed=0), 40, seed=1)
    test_weights = weights(15, seed=2)
    test_context, test_query = linear_family(test_weights, 40, seed=3), linear_family(test_weights, 40, seed=4)
    scores = {}
    encoders = {"blind": None, "oracle": None, "encoder": ContextEncoder(2, 1, [32, 32], reward_index=1)}
    for name, encoder in encoders.items():
        th.manual_seed(0)
        model = RewardModel(encoder, input_dim=1, latent_dim=1, decoder_arch=[32, 32], told_task=name == "oracle")
        train_reward_model(model, train, 1500, 8, 16, 32, 0.01, 3e-3, np.random.default_rng(0))
        scores[name], _ = score(model, test_context, test_query)
    assert scores["blind"] < 0.1
    assert scores["encoder"] > 0.8 and scores["oracle"] > 0.8


def test_early_stopping_keeps_the_networks_of_the_best_validation_score():
    pool = linear_family(weights(20, seed=0), 20, seed=1)
    validation = (linear_family(weights(5, seed=2), 20, seed=3), linear_family(weights(5, seed=2), 20, seed=4))
    th.manual_seed(0)
    model = RewardModel(ContextEncoder(2, 1, [8], reward_index=1), input_dim=1, latent_dim=1, decoder_arch=[8])
    record = train_reward_model(
        model, pool, 95, 4, 8, 8, 0.01, 1e-2, np.random.default_rng(0), validation=validation, eval_every=20
    )
    assert record.kept_step in (20, 40, 60, 80, 95)
    assert score(model, *validation)[0] == pytest.approx(record.validation_r_squared)

    th.manual_seed(0)
    model = RewardModel(ContextEncoder(2, 1, [8], reward_index=1), input_dim=1, latent_dim=1, decoder_arch=[8])
    stopped = train_reward_model(
        model, pool, 10_000, 4, 8, 8, 0.01, 1e-2, np.random.default_rng(0), validation, eval_every=5, patience=3
    )
    # Training stops at the third score after the best that is not better.
    assert len(stopped.errors) == stopped.kept_step + 3 * 5 < 10_000
    with pytest.raises(ValueError, match="told the task has no encoder"):
        RewardModel(ContextEncoder(2, 1, [8]), input_dim=1, latent_dim=1, decoder_arch=[8], told_task=True)


def test_a_frozen_encoder_stays_as_it_was_while_its_decoder_learns():
    encoder = ContextEncoder(2, 1, [8], reward_index=1).requires_grad_(False)
    before = copy.deepcopy(encoder.state_dict())
    model = RewardModel(encoder, input_dim=1, latent_dim=1, decoder_arch=[8])
    decoder_before = copy.deepcopy(model.decoder.state_dict())
    record = train_reward_model(
        model, linear_family(weights(10, seed=0), 20, seed=1), 20, 4, 8, 8, 0.01, 1e-2, np.random.default_rng(0)
    )
    assert len(record.errors) == 20 and record.kept_step == 20 and record.validation_r_squared is None
    assert all(th.equal(before[key], value) for key, value in encoder.state_dict().items())
    assert not all(th.equal(decoder_before[key], value) for key, value in model.decoder.state_dict().items())


def test_a_run_gets_every_variant_scored_against_the_blind_floor(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"

    result = evaluate_run(run_dir, trusted=False, latent_dims=[1, 2], aggregations=["product", "mean_pool"], steps=5)

    assert result["env_id"] == POINT_ROBOT and result["n_test_tasks"] == 2
    expected = {"blind", "oracle", "pearl", "matched"} | {
        f"supervised_{aggregation}_latent{size}" for aggregation in ("product", "mean_pool") for size in (1, 2)
    }
    assert set(result["variants"]) == expected
    assert result["variants"]["blind"]["test_share"] == pytest.approx(0.0)
    for name, entry in result["variants"].items():
        assert np.isfinite(entry["test_r_squared"]) and entry["test_r_squared"] <= 1.0
        assert ("train_r_squared" in entry) == (name != "matched")

    only_pearl = evaluate_run(run_dir, trusted=False, steps=2, kinds=["pearl"])
    assert set(only_pearl["variants"]) == {"blind", "pearl"}
    with pytest.raises(ValueError, match="Unknown variant kinds \\['lookup'\\]"):
        evaluate_run(run_dir, trusted=False, kinds=["lookup"])
    assert result["train_tasks"] == "the run's"

    more = evaluate_run(run_dir, trusted=False, steps=2, kinds=["oracle"], n_train_tasks=23)
    assert (more["n_train_tasks"], more["n_validation_tasks"]) == (23, 2)
    assert more["train_tasks"] == "23 drawn from the run's training-task seed" and more["n_test_tasks"] == 2
    with pytest.raises(ValueError, match="n_train_tasks must be >= 2"):
        evaluate_run(run_dir, trusted=False, n_train_tasks=1)
