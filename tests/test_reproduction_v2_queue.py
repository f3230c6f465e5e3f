"""reproduction_v2_queue: where the side runs go in the queue, and their command lines."""

from __future__ import annotations

import shlex

from research.scripts.reproduction_v2_queue import (
    NONLINEAR,
    ORACLE_VALUES,
    RACER,
    remaining_index_after_racer,
    side_line,
)


def test_a_side_run_goes_after_rbf_pearls_last_racer_seed_or_first_when_those_are_done():
    remaining = [("blind_sac", NONLINEAR, 2), ("rbf_pearl", RACER, 1), ("rbf_pearl", RACER, 2), ("mlp_pearl", RACER, 0)]
    assert remaining_index_after_racer(remaining) == 3
    assert remaining_index_after_racer([("mlp_pearl", RACER, 0)]) == 0


def test_a_side_line_runs_its_study_into_its_own_folder_beside_the_grids():
    line = side_line(ORACLE_VALUES, 1, code="/code", python="py", log_folder="/runs/reproduction_v2")
    cd, command = line.split(" && ")
    assert cd == "cd /code"
    assert shlex.split(command) == [
        "py", "sweep.py", "--algos", "oracle_sac", "--envs", NONLINEAR, "--seeds", "1", "--num-cpus", "1",
        "--continue", "-f", "/runs/oracle_values", "-params", "env_kwargs.task_encoding:values",
    ]  # fmt: skip
