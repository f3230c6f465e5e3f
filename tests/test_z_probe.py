"""The z probe's regressions: what they read from z when the task is a function of it, and when it is not."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import train_cli

from research.experiments.z_probe import (
    N_CURVE_POINTS,
    PROBES,
    adapted_z,
    evaluate_run,
    probe_scores,
    racer_reward_curves,
    reidentification,
)
from sb3_pearl import PEARL
from sb3_pearl_zoo.experiment import read_config


def test_a_task_that_is_a_function_of_z_is_read_back_on_held_out_tasks():
    rng = np.random.default_rng(0)
    train_z, test_z = rng.normal(size=(300, 3)), rng.normal(size=(40, 3))
    weights = rng.normal(size=(3, 4))
    constant = np.ones((1, 1))  # a dimension that does not vary is left out of the scores

    def encode(z):
        return np.hstack([z @ weights, np.repeat(constant, len(z), axis=0)])

    scores = probe_scores(train_z, encode(train_z), test_z, encode(test_z), folds=5, k=5)

    assert scores["ridge"]["train_cv"] == pytest.approx(1.0, abs=1e-4)
    assert scores["ridge"]["test"] == pytest.approx(1.0, abs=1e-4)
    assert scores["knn"]["train_cv"] > 0.8 and scores["knn"]["test"] > 0.8
    assert scores["ridge"]["per_dimension"]["dimension"] == [0, 1, 2, 3]


def test_a_task_unrelated_to_z_scores_about_zero_or_below():
    rng = np.random.default_rng(1)
    train_z, test_z = rng.normal(size=(300, 3)), rng.normal(size=(40, 3))
    train_y, test_y = rng.normal(size=(300, 5)), rng.normal(size=(40, 5))

    scores = probe_scores(train_z, train_y, test_z, test_y, folds=5, k=5)

    for probe in PROBES:
        assert scores[probe]["train_cv"] < 0.05 and scores[probe]["test"] < 0.1


def test_the_held_out_fold_does_not_fit_the_ridge_probe():
    """40 z dimensions against 80 fitting tasks per fold: a probe that saw its held-out fold would score > 0."""
    rng = np.random.default_rng(4)
    scores = probe_scores(
        rng.normal(size=(100, 40)), rng.normal(size=(100, 2)), rng.normal(size=(40, 40)), rng.normal(size=(40, 2)), 5, 5
    )
    assert scores["ridge"]["train_cv"] < 0


def test_test_tasks_are_standardised_with_the_training_statistics():
    """A test set shifted by three training standard deviations is not read back, however well z fits it."""
    rng = np.random.default_rng(5)
    train_z, test_z = rng.normal(size=(300, 2)), rng.normal(size=(40, 2))
    train_y, test_y = train_z.copy(), test_z + 3.0

    scores = probe_scores(train_z, train_y, test_z, test_y, folds=5, k=5)

    assert scores["ridge"]["train_cv"] > 0.99
    assert scores["ridge"]["test"] < 0.5


def test_the_best_dimension_is_named_in_the_task_vector():
    rng = np.random.default_rng(6)
    train_z, test_z = rng.normal(size=(300, 1)), rng.normal(size=(40, 1))

    def describe(z):  # a constant, noise, then the one dimension that z gives
        return np.hstack([np.ones_like(z), rng.normal(size=z.shape), z])

    scores = probe_scores(train_z, describe(train_z), test_z, describe(test_z), folds=5, k=5)

    for probe in PROBES:
        assert scores[probe]["best_dimension"] == 2
        assert scores[probe]["per_dimension"]["dimension"] == [1, 2]


def test_racer_reward_curves_use_only_the_components_in_use():
    task = {
        "mu": np.array([[0.2, 0.6], [0.3, 0.1], [0.5, 0.5]]),
        "sigma": np.array([[0.01, 0.01], [0.005, 0.005], [0.002, 0.002]]),
        "n_components": np.array([2, 1, 1]),
    }
    curves = racer_reward_curves(task).reshape(3, N_CURVE_POINTS)
    distances = np.linspace(0.0, np.sqrt(0.5), N_CURVE_POINTS)

    np.testing.assert_allclose(curves[1], np.exp(-((distances - 0.3) ** 2) / 0.005))  # 0.1 is unused
    expected = np.maximum(np.exp(-((distances - 0.2) ** 2) / 0.01), np.exp(-((distances - 0.6) ** 2) / 0.01))
    np.testing.assert_allclose(curves[0], expected)


def test_reidentification_counts_own_nearest_within_groups():
    first = np.arange(40, dtype=float)[:, None]
    assert reidentification(first, first + 0.1, group=20) == 1.0
    next_task = np.roll(first.reshape(2, 20, 1), -1, axis=1).reshape(40, 1)
    assert reidentification(first, next_task, group=20) == 0.0  # every second z is the next task's first
    assert reidentification(first, first + 0.6, group=20) == pytest.approx(1 / 20)  # only the last of each group


def test_only_the_training_tasks_fit_the_probe():
    """A test set whose task-from-z map differs from the training tasks' scores below zero."""
    rng = np.random.default_rng(2)
    train_z, test_z = rng.normal(size=(300, 2)), rng.normal(size=(40, 2))
    train_y, test_y = train_z[:, :1] * 2.0, -test_z[:, :1] * 2.0

    scores = probe_scores(train_z, train_y, test_z, test_y, folds=5, k=5)

    assert scores["ridge"]["train_cv"] > 0.99
    assert scores["ridge"]["test"] < -1.0


def test_a_trained_run_gets_both_scores_for_both_probes(tmp_path):
    """End to end on a tiny point-robot run: z adapted to every task, the probes fitted on training tasks."""
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"

    result = evaluate_run(run_dir, n_train_tasks=4, posterior="product", folds=2, k=1, trusted=False)

    assert (result["n_train_tasks"], result["n_test_tasks"]) == (4, 2)
    assert result["reidentification"]["group"] == 2
    assert 0.0 <= result["reidentification"]["test"] <= 1.0
    for probe in PROBES:
        scores = result["probes"][probe]
        assert np.isfinite([scores["train_cv"], scores["test"], scores["best_train_cv"], scores["best_test"]]).all()
        assert scores["per_dimension"]["dimension"] == [0, 1]  # the goal's x and y


def test_adapting_in_chunks_gives_the_same_z_as_all_at_once(tmp_path):
    """A last chunk with fewer tasks than sub-envs: every task keeps the z of its own seed."""
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    config = read_config(run_dir)
    model = PEARL.load(run_dir / "model.zip", env=config.make_env(), device="cpu")
    tasks = list(model.train_tasks)

    in_chunks = adapted_z(model, config.make_env, tasks, 20, "product", width=3)
    at_once = adapted_z(model, config.make_env, tasks, 20, "product", width=20)

    np.testing.assert_allclose(in_chunks, at_once, atol=1e-5)
