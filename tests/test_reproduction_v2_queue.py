"""reproduction_v2_queue: where the side runs go in the queue, and their command lines."""

from __future__ import annotations

import dataclasses
import shlex

from research.scripts.reproduction_v2_queue import (
    NAVIGATION,
    NONLINEAR,
    ORACLE_VALUES,
    RACER,
    queue_line,
    remaining_index_after_racer,
    side_is_exported,
    side_line,
)
from sb3_pearl_zoo.config import resolve_config
from sb3_pearl_zoo.config_file import write_config
from sb3_pearl_zoo.hyperparams import parse_overrides


def test_a_side_run_goes_after_every_cell_planned_up_to_rbf_pearls_racer_seed_2():
    remaining = [("blind_sac", NONLINEAR, 2), ("rbf_pearl", RACER, 1), ("rbf_pearl", RACER, 2), ("mlp_pearl", RACER, 0)]
    assert remaining_index_after_racer(remaining) == 3
    # Once RBF-PEARL's racer seeds are done, it still waits for the earlier cells that are left.
    assert remaining_index_after_racer([("oracle_sac", NAVIGATION, 2), ("mlp_pearl", RACER, 0)]) == 1
    assert remaining_index_after_racer([("mlp_pearl", RACER, 0)]) == 0
    assert remaining_index_after_racer([("blind_sac", NONLINEAR, 2)]) == 1, "nothing later is left"


def test_a_side_run_is_left_out_once_its_results_folder_holds_its_configuration(tmp_path):
    study = dataclasses.replace(ORACLE_VALUES, results=tmp_path)
    assert not side_is_exported(study, 0)
    config = resolve_config(study.algo, study.env_id, seed=0, overrides=parse_overrides(study.overrides), device="cpu")
    run_dir = tmp_path / "oracle_sac" / "SocialRL-GazeControlNonLinear-v0_1"
    run_dir.mkdir(parents=True)
    write_config(run_dir, config, ["sweep.py"])
    assert side_is_exported(study, 0)
    assert not side_is_exported(study, 1), "another seed"
    grid_oracle = resolve_config(study.algo, study.env_id, seed=1, device="cpu")  # the default encoding
    other = tmp_path / "oracle_sac" / "SocialRL-GazeControlNonLinear-v0_2"
    other.mkdir()
    write_config(other, grid_oracle, ["sweep.py"])
    assert not side_is_exported(study, 1), "the grid's oracle is not the side study's"


def test_a_side_line_runs_its_study_into_its_own_folder_beside_the_grids():
    line = side_line(ORACLE_VALUES, 1, code="/code", python="py", log_folder="/runs/reproduction_v2")
    cd, command = line.split(" && ")
    assert cd == "cd /code"
    assert shlex.split(command) == [
        "py", "sweep.py", "--algos", "oracle_sac", "--envs", NONLINEAR, "--seeds", "1", "--num-cpus", "1",
        "--continue", "-f", "/runs/oracle_values", "-params", "env_kwargs.task_encoding:values",
    ]  # fmt: skip


def test_a_pearl_cell_keeps_its_task_inference_check_and_a_sac_cell_has_none():
    pearl = queue_line("rbf_pearl", RACER, 2, code="/code", python="py", log_folder="/runs/reproduction_v2")
    cd, train, check = pearl.split(" && ")
    assert cd == "cd /code"
    assert shlex.split(train)[:8] == ["py", "sweep.py", "--algos", "rbf_pearl", "--envs", RACER, "--seeds", "2"]
    assert shlex.split(check) == ["py", "-m", "research.scripts.run_task_inference", "/runs/reproduction_v2"]
    sac = queue_line("blind_sac", RACER, 2, code="/code", python="py", log_folder="/runs/reproduction_v2")
    assert "run_task_inference" not in sac and sac.count(" && ") == 1
