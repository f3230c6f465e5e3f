"""The z probe's regressions: what they read from z when the task is a function of it, and when it is not."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import train_cli

from research.experiments.z_probe import PROBES, evaluate_run, probe_scores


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
    for probe in PROBES:
        scores = result["probes"][probe]
        assert np.isfinite([scores["train_cv"], scores["test"], scores["best_train_cv"], scores["best_test"]]).all()
        assert scores["per_dimension"]["dimension"] == [0, 1]  # the goal's x and y
