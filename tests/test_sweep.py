"""sweep.py: a 2-run grid on local Ray workers lands in the usual run folders; bad input fails early."""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml

from sb3_pearl_zoo.experiment import EVALUATIONS_FILE, resolve_config, run
from sb3_pearl_zoo.hyperparams import parse_overrides

POINT = "SocialRL/PointRobot-v0"

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY_SAC200 = ["n_test_tasks:2", "learning_starts:20", "batch_size:8", "policy_kwargs.net_arch:[16]"]


def sweep(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "sweep.py"), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def test_two_run_grid_runs_locally(tmp_path):
    pytest.importorskip("ray")
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "1", "-f", "logs",
        "-n", "40", "--num-cpus", "2", "-params", *TINY_SAC200, "gradient_steps:1",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 of 2 runs finished" in result.stdout
    run_dirs = sorted((tmp_path / "logs" / "sac200").iterdir())
    assert [path.name for path in run_dirs] == ["SocialRL-PointRobot-v0_1", "SocialRL-PointRobot-v0_2"]
    seeds = set()
    for run_dir in run_dirs:
        seeds.add(yaml.safe_load((run_dir / "config.yml").read_text())["seed"])
        with np.load(run_dir / "evaluations.npz") as evaluations:
            assert evaluations["task_returns"].shape == (1, 2, 1)
    assert seeds == {0, 1}


def test_continued_grid_runs_only_the_missing_cells(tmp_path):
    pytest.importorskip("ray")
    grid = ["--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "-f", "logs", "-n", "40", "--num-cpus", "2"]
    params = ["-params", *TINY_SAC200, "gradient_steps:1"]
    first = sweep(*grid, "--seeds", "0", *params, cwd=tmp_path)
    assert first.returncode == 0, first.stdout + first.stderr
    continued = sweep(*grid, "--seeds", "0", "1", "--continue", *params, cwd=tmp_path)
    assert continued.returncode == 0, continued.stdout + continued.stderr
    assert "seed 0 -> logs/sac200/SocialRL-PointRobot-v0_1 (skipped)" in continued.stdout
    assert "seed 1 -> logs/sac200/SocialRL-PointRobot-v0_2 (started)" in continued.stdout
    assert len(list((tmp_path / "logs" / "sac200").iterdir())) == 2


def test_grid_over_hyperparameters_makes_one_run_per_value(tmp_path):
    pytest.importorskip("ray")
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "-f", "logs", "-n", "40",
        "--num-cpus", "2", "-params", *TINY_SAC200, "--grid", "gradient_steps:[1, 2]",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    configs = [yaml.safe_load(path.read_text()) for path in (tmp_path / "logs" / "sac200").glob("*/config.yml")]
    assert sorted(config["hyperparams"]["gradient_steps"] for config in configs) == [1, 2]


def test_bad_grid_fails_before_anything_runs(tmp_path):
    result = sweep("--algos", "sac200", "ppo", "--envs", "SocialRL/PointRobot-v0", "-f", "logs", cwd=tmp_path)
    assert result.returncode == 2
    assert "Unknown algorithm 'ppo'" in result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--seeds", "0", "0"], "names these cells more than once: sac200 SocialRL/PointRobot-v0 seed 0"),
        (["--num-cpus", "0"], "--num-cpus must be >= 1, got 0"),
        (["--num-cpus", "2", "--address", "ray://head:10001"], "a cluster (--address) has its own CPUs"),
        (["--seeds", "-1"], "seed must be an integer from 0 to 4294967295 (numpy's and torch's range), got -1"),
        (["--eval-posterior", "mean"], "choose the z estimates of PEARL's meta-test; none of sac200 is a PEARL"),
    ],
)
def test_bad_grid_options_fail_before_anything_runs(tmp_path, options, message):
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "-f", "logs", "-n", "40", *options,
        "-params", *TINY_SAC200,
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert not (tmp_path / "logs").exists()


def test_status_says_when_the_log_folder_does_not_exist(tmp_path):
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "-f", "no_such_logs", "-n", "40",
        "--status", "-params", *TINY_SAC200,
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert (
        result.stdout.splitlines()[-1]
        == "1 cells in no_such_logs (the folder does not exist yet): 0 finished, 0 unfinished, 1 missing."
    )


def test_a_sac_run_that_recorded_a_z_estimate_is_still_its_cells_run(tmp_path):
    # Runs made before train.py refused a SAC's --eval-posterior may record one; SAC never read it.
    params = [*TINY_SAC200, "gradient_steps:1"]
    config = resolve_config("sac200", POINT, overrides=parse_overrides(params), n_timesteps=40, device="cpu")
    run(dataclasses.replace(config, eval_posterior="mean"), tmp_path / "logs", verbose=0)
    result = sweep(
        "--algos", "sac200", "--envs", POINT, "--seeds", "0", "-f", "logs", "-n", "40", "--status", "-params", *params,
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0].startswith("finished   sac200 SocialRL/PointRobot-v0 seed 0")


def test_a_mixed_grid_gives_the_z_estimate_options_to_its_pearl_cells(tmp_path):
    result = sweep(
        "--algos", "sac200", "rbf_pearl", "--envs", POINT, "--seeds", "0", "-f", "logs", "--status",
        "--eval-posterior", "mean", "--eval-also", "product",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert [line.split()[:2] for line in result.stdout.splitlines()[:2]] == [
        ["missing", "sac200"],
        ["missing", "rbf_pearl"],
    ]


def test_a_repeated_params_option_adds_its_items(tmp_path):
    """Two -params options count both (argparse's default would keep only the last one's items)."""
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "-f", "logs", "-n", "40",
        "--status", "-params", *TINY_SAC200, "-params", "policy_kwargs.net_arch:[8]",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2
    assert "'policy_kwargs.net_arch' is given twice in -params/--grid ([16], then [8])" in result.stderr


def test_a_grid_key_that_params_also_sets_is_refused(tmp_path):
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "-f", "logs", "-n", "40",
        "--status", "-params", *TINY_SAC200, "gradient_steps:1", "--grid", "gradient_steps:[1, 2]",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2
    assert "'gradient_steps' is given twice in -params/--grid (1, then 1)" in result.stderr


def test_status_lists_every_cell_and_runs_nothing(tmp_path):
    params = [*TINY_SAC200, "gradient_steps:1"]

    def config(seed: int):
        return resolve_config(
            "sac200", "SocialRL/PointRobot-v0", seed=seed, overrides=parse_overrides(params), n_timesteps=40,
            device="cpu",
        )  # fmt: skip

    run(config(0), tmp_path / "logs", verbose=0)
    killed = run(config(1), tmp_path / "logs", verbose=0)
    (killed / EVALUATIONS_FILE).unlink()  # what a run killed before its end leaves: no final file
    result = sweep(
        "--algos", "sac200", "--envs", "SocialRL/PointRobot-v0", "--seeds", "0", "1", "2", "-f", "logs",
        "-n", "40", "--status", "-params", *params,
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines() == [
        "finished   sac200 SocialRL/PointRobot-v0 seed 0 -> logs/sac200/SocialRL-PointRobot-v0_1",
        "unfinished sac200 SocialRL/PointRobot-v0 seed 1 -> logs/sac200/SocialRL-PointRobot-v0_2",
        "missing    sac200 SocialRL/PointRobot-v0 seed 2",
        "3 cells in logs: 1 finished, 1 unfinished, 1 missing.",
    ]
    assert sorted(path.name for path in (tmp_path / "logs" / "sac200").iterdir()) == [
        "SocialRL-PointRobot-v0_1",
        "SocialRL-PointRobot-v0_2",
    ]
