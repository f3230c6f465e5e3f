"""task_inference: the own / other / z = 0 returns of a finished run, and the z distance ratio."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import train_cli

from research.experiments.task_inference import Z_CHOICES, evaluate_run, nearest_distance_ratio


def test_the_distance_ratio_compares_test_z_with_the_spacing_of_training_z():
    train_z = np.arange(10, dtype=float)[:, None]  # neighbours 1 apart
    assert nearest_distance_ratio(train_z, train_z[:5] + 1.0) == pytest.approx(0.0)  # on training z
    assert nearest_distance_ratio(train_z, np.array([[0.5], [3.5], [7.5]])) == pytest.approx(0.5)
    assert nearest_distance_ratio(train_z, np.array([[20.0], [30.0]])) == pytest.approx(16.0)  # 11 and 21 away


def test_a_run_gets_every_return_on_both_task_sets(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"

    result = evaluate_run(run_dir, n_tasks=3, posterior="product")
    again = evaluate_run(run_dir, n_tasks=3, posterior="product")

    for task_set, n_tasks in (("train", 3), ("test", 2)):  # the tiny run has 4 training and 2 test tasks
        for choice in Z_CHOICES:
            per_task = result[f"{task_set}_{choice}_per_task"]
            assert len(per_task) == n_tasks and np.isfinite(per_task).all()
            assert result[f"{task_set}_{choice}"] == pytest.approx(np.mean(per_task))
    assert result == again  # the meta-test's seeds: the same numbers every time
    assert result["test_to_train_z_distance_ratio"] >= 0
