"""task_inference: the own / other / z = 0 returns of a finished run, and the z distance ratio."""

from __future__ import annotations

import fcntl
import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import CrashAfterIteration, tiny_config, train_cli
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from research.experiments.task_inference import Z_CHOICES, evaluate_run, nearest_distance_ratio, still_return
from research.scripts import run_task_inference
from research.scripts.export_runs import export
from research.scripts.run_task_inference import LOCK_FILE, analyse, pending_runs, result_file
from sb3_pearl_zoo.experiment import run


def test_the_distance_ratio_compares_test_z_with_the_spacing_of_training_z():
    train_z = np.arange(10, dtype=float)[:, None]  # neighbours 1 apart
    assert nearest_distance_ratio(train_z, train_z[:5] + 1.0) == pytest.approx(0.0)  # on training z
    assert nearest_distance_ratio(train_z, np.array([[0.5], [3.5], [7.5]])) == pytest.approx(0.5)
    assert nearest_distance_ratio(train_z, np.array([[20.0], [30.0]])) == pytest.approx(16.0)  # 11 and 21 away


def test_the_still_return_is_the_zero_action_episode_from_the_seeded_start():
    env = gym.make("SocialRL/PointRobot-v0")  # 20 steps; standing still, the distance never changes
    env.unwrapped.set_task(np.array([0.5, -0.5]))
    start, _ = env.reset(seed=7)
    expected = -20 * np.hypot(*(start.astype(np.float64) - [0.5, -0.5]))
    assert still_return(DummyVecEnv([lambda: Monitor(env)]), seed=7) == pytest.approx(expected, rel=1e-5)


def test_a_run_gets_every_return_on_both_task_sets(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"

    result = evaluate_run(run_dir, n_tasks=3, posterior="product")
    again = evaluate_run(run_dir, n_tasks=3, posterior="product")

    for task_set, n_tasks in (("train", 3), ("test", 2)):  # the tiny run has 4 training and 2 test tasks
        for choice in (*Z_CHOICES, "still"):
            per_task = result[f"{task_set}_{choice}_per_task"]
            assert len(per_task) == n_tasks and np.isfinite(per_task).all()
            assert result[f"{task_set}_{choice}"] == pytest.approx(np.mean(per_task))
    assert result == again  # the meta-test's seeds: the same numbers every time
    assert result["test_to_train_z_distance_ratio"] >= 0


# -- run_task_inference: the result kept in each finished PEARL run folder ---------------------------------
def test_finished_pearl_runs_get_their_result_once_and_other_algorithms_none(tmp_path, capsys):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    assert train_cli(tmp_path, "sac200") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    assert pending_runs(tmp_path) == [(run_dir, "product")]  # the run's own estimate; the SAC has no z to check

    assert run_task_inference.main([str(tmp_path), "--n-tasks", "3"]) == 0

    kept = json.loads(result_file(run_dir, "product").read_text())
    assert kept == evaluate_run(run_dir, n_tasks=3, posterior="product")
    assert "test tasks own z" in capsys.readouterr().out
    assert pending_runs(tmp_path) == [] and pending_runs(tmp_path, "mean") == [(run_dir, "mean")]
    assert not list(run_dir.glob(".*partial*"))


def test_a_run_meta_tested_with_another_estimate_is_checked_with_that_one(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl", "--eval-posterior", "mean") == 0
    assert pending_runs(tmp_path) == [(tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1", "mean")]


def test_a_run_that_cannot_be_analysed_is_reported_and_the_others_still_are(tmp_path, capsys, monkeypatch):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    assert train_cli(tmp_path, "rbf_pearl", "--seed", "1") == 0
    broken, good = (tmp_path / "rbf_pearl" / f"SocialRL-PointRobot-v0_{number}" for number in (1, 2))

    def evaluate_unless_broken(run_dir, n_tasks, posterior):
        if run_dir == broken:  # the first in order, as a model that no longer loads would be
            raise ValueError("the model does not load")
        return evaluate_run(run_dir, n_tasks, posterior)

    monkeypatch.setattr(run_task_inference, "evaluate_run", evaluate_unless_broken)
    assert run_task_inference.main([str(tmp_path), "--n-tasks", "2"]) == 1

    assert not result_file(broken, "product").exists() and result_file(good, "product").exists()
    assert f"{broken}: not analysed: ValueError: the model does not load" in capsys.readouterr().err


def test_a_run_another_worker_is_analysing_is_left_to_it(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    with open(run_dir / LOCK_FILE, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        assert analyse(run_dir, "product", n_tasks=2) is False
    assert not result_file(run_dir, "product").exists()
    assert analyse(run_dir, "product", n_tasks=2) is True  # released: the next caller does it
    written = result_file(run_dir, "product").read_text()
    assert analyse(run_dir, "product", n_tasks=3) is False  # another worker wrote it meanwhile: left as it is
    assert result_file(run_dir, "product").read_text() == written


def test_an_unfinished_run_waits_and_a_missing_folder_is_an_error(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        run(tiny_config("rbf_pearl", save_freq=1), tmp_path, verbose=0, callbacks=[CrashAfterIteration(1)])
    assert pending_runs(tmp_path, "product") == []
    with pytest.raises(SystemExit):
        run_task_inference.main([str(tmp_path / "nowhere")])


def test_export_carries_the_result_also_into_runs_exported_before(tmp_path):
    assert train_cli(tmp_path / "runs", "rbf_pearl") == 0
    run_dir = tmp_path / "runs" / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    exported = tmp_path / "results" / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    assert export(tmp_path / "runs", tmp_path / "results")[0] == [run_dir]
    assert not result_file(exported, "product").exists()

    run_task_inference.main([str(tmp_path / "runs"), "--n-tasks", "2"])
    copied, _, analyses = export(tmp_path / "runs", tmp_path / "results")

    assert copied == [] and analyses == [result_file(exported, "product")]
    assert (run_dir / LOCK_FILE).exists() and not (exported / LOCK_FILE).exists()
    assert result_file(exported, "product").read_text() == result_file(run_dir, "product").read_text()
    assert export(tmp_path / "runs", tmp_path / "results")[2] == []  # nothing new the second time
