"""per_task_returns: each test task's score read from a run's evaluations, and the task's short text."""

from __future__ import annotations

import numpy as np
import pytest

from research.experiments.per_task_returns import describe, final_task_returns, split_means


def test_a_tasks_score_is_its_final_or_its_last_n_meta_tests_mean(tmp_path):
    # 3 evaluations x 2 tasks x 2 episodes
    returns = np.arange(12, dtype=float).reshape(3, 2, 2)
    successes = np.array([[[0, 0], [1, 1]], [[1, 0], [1, 1]], [[1, 1], [0, 1]]], dtype=float)
    np.savez(tmp_path / "evaluations.npz", task_returns=returns, task_successes=successes)

    np.testing.assert_allclose(final_task_returns(tmp_path), [8.5, 10.5])
    np.testing.assert_allclose(final_task_returns(tmp_path, last=2), [6.5, 8.5])
    np.testing.assert_allclose(final_task_returns(tmp_path, "success", last=3), [0.5, 5 / 6])


def test_a_run_without_successes_is_refused_by_name(tmp_path):
    np.savez(tmp_path / "evaluations.npz", task_returns=np.zeros((1, 2, 1)))
    with pytest.raises(SystemExit, match="no task_successes"):
        final_task_returns(tmp_path, "success")


def test_tasks_are_described_by_their_weights_or_their_name():
    assert describe(np.array([0.5, 0.25])) == "(0.50, 0.25)"
    assert describe(("test", 7)) == "('test', 7)"
    assert describe({"goal": 1}) == "dict"


def test_split_means_average_each_side_of_the_threshold():
    returns, weights = np.array([1.0, 2.0, 3.0, 10.0]), np.array([0.1, 0.5, 0.3, 0.7])
    assert split_means(returns, weights, 0.3) == (5.0, 1.0)  # 0.3 itself counts as high
    with pytest.raises(SystemExit, match="every task on one side"):
        split_means(returns, weights, 0.8)
