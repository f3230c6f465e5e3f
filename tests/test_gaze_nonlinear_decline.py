"""gaze_nonlinear_decline: per-task change between early and late meta-tests, and its relation to the slopes."""

from __future__ import annotations

import numpy as np
import pytest

from research.experiments.gaze_nonlinear_decline import meta_test_slopes, run_summary, task_changes, task_drawing


def test_a_tasks_change_is_its_late_mean_minus_its_early_mean(tmp_path):
    # 4 meta-tests x 3 tasks x 2 episodes; the episodes of a meta-test are averaged first.
    returns = np.arange(24, dtype=float).reshape(4, 3, 2)
    np.savez(tmp_path / "evaluations.npz", task_returns=returns)
    # Per task the meta-tests' means step by 6: the last 2 minus the first 2 is 12 on every task.
    np.testing.assert_allclose(task_changes(tmp_path, first=2, last=2), [12.0, 12.0, 12.0])
    np.testing.assert_allclose(task_changes(tmp_path, first=1, last=1), [18.0, 18.0, 18.0])
    with pytest.raises(SystemExit, match="has 4 meta-tests; --first 3 and --last 2 overlap"):
        task_changes(tmp_path, first=3, last=2)


def test_the_summary_separates_the_move_penalising_tasks_and_ranks_the_slopes():
    slopes = {
        "speaker_gain": np.array([0.0, 1.0, 2.0, 3.0]),
        "face_gain": np.array([3.0, 1.0, 2.0, 0.0]),
        "movement_cost": np.array([0.1, 2.0, 0.0, 1.0]),
    }
    change = np.array([10.0, -900.0, 30.0, -600.0])
    summary = run_summary(change, slopes, movement_cost=0.5, loss=500.0)
    assert summary["move_penalising_tasks"] == [1, 3]
    assert summary["mean_change"] == pytest.approx(-365.0)
    assert summary["mean_change_without_them"] == pytest.approx(20.0)
    assert summary["spearman_slope_vs_change"]["movement_cost"]["spearman"] == pytest.approx(-1.0)
    assert list(summary["losing_tasks"]) == ["1", "3"], "the worst first"
    assert summary["losing_tasks"]["1"]["movement_cost"] == 2.0


def test_the_meta_test_slopes_are_those_of_the_test_tasks_the_seed_draws():
    first, again = meta_test_slopes(0, 3), meta_test_slopes(0, 3)
    other = meta_test_slopes(1, 3)
    assert set(first) == {"speaker_gain", "face_gain", "movement_cost"} and len(first["face_gain"]) == 3
    for name in first:
        np.testing.assert_array_equal(first[name], again[name])
    assert not np.allclose(first["movement_cost"], other["movement_cost"])


def test_runs_that_differ_only_in_the_oracles_encoding_draw_the_same_tasks():
    assert task_drawing({"task_encoding": "values"}) == task_drawing({}) == "{}"
    assert task_drawing({"hidden_layers_range": [2, 2], "task_encoding": "values"}) != task_drawing({})
    np.testing.assert_array_equal(
        meta_test_slopes(0, 2, {"task_encoding": "values"})["movement_cost"], meta_test_slopes(0, 2)["movement_cost"]
    )
