"""The queue lines of the reproduction grid's re-run that are still to run, in the order they answer issue 19.

Each line is one ``sweep.py`` cell (one algorithm, env and seed on one core, ``--continue``), for
``research/scripts/run_queue.sh``. A cell is left out when ``research/results/reproduction_v2/`` already holds
an exported run of exactly its configuration (export copies finished runs only), so the same command rebuilds
the queue in a fresh checkout, whatever the last session finished:

    python -m research.scripts.reproduction_v2_queue --code /work/study-wt > runs/queue/queue.txt

The order: RBF-PEARL with the task-blind and oracle SACs on linear gaze and the racer, then social navigation
and non-linear gaze, then RBF-PEARL's racer seeds 1-2 (the racer and linear gaze decide issue 19, so its racer
cell is completed before the other variants start), then PEARL, Vanilla PEARL and RBF-PEARL-fp on all four
families, then MAML-PPO and RL2. PEARL runs force
fp32 and also score the paper's mean estimate (``--eval-also mean``), and their line ends with
``research/scripts/run_task_inference.py`` on the log folder (the final model's own-z / other-task-z check,
kept in the run folder and exported with it); SAC-200 is carried over from the first grid (its configuration
did not change).

Beside the grid the queue carries the side runs of ``SIDE_STUDIES`` (their own run and results folders, left
out once exported the same way): an oracle SAC on non-linear gaze told each task as its reward on a grid of
component values (``task_encoding: values``) instead of the MLP's weights, to see whether that family's weak
oracle is the encoding. Its seed 0 runs after RBF-PEARL's racer seeds, seeds 1-2 after the grid.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shlex
import sys
from collections.abc import Sequence

from sb3_pearl_zoo.config import resolve_config
from sb3_pearl_zoo.hyperparams import parse_overrides
from sb3_pearl_zoo.registry import PEARL_ALGORITHMS
from sb3_pearl_zoo.run_folders import find_run

RESULTS = pathlib.Path("research/results/reproduction_v2")
GAZE, NONLINEAR = "SocialRL/GazeControl-v0", "SocialRL/GazeControlNonLinear-v0"
NAVIGATION, RACER = "SocialRL/SocialNavigation-v0", "SocialRL/Racer-v0"
REFERENCES = ("rbf_pearl", "blind_sac", "oracle_sac")
PEARL_OVERRIDES = ["precision:fp32"]
PEARL_ALSO = ["mean"]


@dataclasses.dataclass(frozen=True)
class SideStudy:
    """Runs beside the grid: one algorithm on one env with ``overrides``, into their own folders."""

    name: str
    algo: str
    env_id: str
    overrides: tuple[str, ...]
    results: pathlib.Path  # relative to the repository root, where the generator runs


ORACLE_VALUES = SideStudy(
    "oracle_values",
    "oracle_sac",
    NONLINEAR,
    ("env_kwargs.task_encoding:values",),
    pathlib.Path("research/results/oracle_values"),
)
SIDE_STUDIES = (ORACLE_VALUES,)


def planned_cells() -> list[tuple[str, str, int]]:
    """Every (algorithm, env id, seed) of the re-run, in queue order."""
    cells = [(algo, GAZE, seed) for seed in (0, 1, 2) for algo in REFERENCES]
    cells += [(algo, RACER, seed) for seed in (0, 1, 2) for algo in ("blind_sac", "oracle_sac")]
    cells.append(("rbf_pearl", RACER, 0))
    cells += [(algo, env, seed) for seed in (0, 1, 2) for env in (NAVIGATION, NONLINEAR) for algo in REFERENCES]
    cells += [("rbf_pearl", RACER, 1), ("rbf_pearl", RACER, 2)]
    cells += [
        (algo, env, seed)
        for seed in (0, 1, 2)
        for env in (RACER, GAZE, NAVIGATION, NONLINEAR)
        for algo in ("mlp_pearl", "vanilla_pearl", "rbf_pearl_fp")
    ]
    cells += [
        (algo, env, seed)
        for seed in (0, 1, 2)
        for env in (RACER, GAZE, NAVIGATION, NONLINEAR)
        for algo in ("maml_ppo", "rl2")
    ]
    return cells


def grid_options(algo: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """A grid cell's ``-params`` overrides and ``--eval-also`` estimates (PEARL runs: fp32 and the mean too)."""
    if algo in PEARL_ALGORITHMS:
        return tuple(PEARL_OVERRIDES), tuple(PEARL_ALSO)
    return (), ()


def holds_run(
    results: pathlib.Path, algo: str, env_id: str, seed: int, overrides: Sequence[str], eval_also: Sequence[str]
) -> bool:
    """Whether ``results`` holds a run of exactly the configuration these options resolve to."""
    config = resolve_config(
        algo, env_id, seed=seed, overrides=parse_overrides(overrides), eval_also=eval_also, device="cpu"
    )
    return find_run(results, config) is not None


def sweep_line(
    algo: str,
    env_id: str,
    seed: int,
    code: str,
    python: str,
    folder: str,
    overrides: Sequence[str],
    eval_also: Sequence[str],
) -> str:
    """The shell line that runs one cell with ``sweep.py`` from the checkout ``code`` into ``folder``."""
    command = [python, "sweep.py", "--algos", algo, "--envs", env_id, "--seeds", str(seed)]
    if eval_also:
        command += ["--eval-also", *eval_also]
    command += ["--num-cpus", "1", "--continue", "-f", folder]
    if overrides:
        command += ["-params", *overrides]
    return f"cd {shlex.quote(code)} && {shlex.join(command)}"


def is_exported(algo: str, env_id: str, seed: int, results: pathlib.Path) -> bool:
    """Whether ``results`` holds a run of exactly this grid cell's configuration."""
    return holds_run(results, algo, env_id, seed, *grid_options(algo))


def queue_line(algo: str, env_id: str, seed: int, code: str, python: str, log_folder: str) -> str:
    """The shell line of one grid cell; a PEARL cell then runs ``run_task_inference`` on the log folder, so
    that the own-z / other-task-z check is kept while the run's model is there (models are not exported)."""
    line = sweep_line(algo, env_id, seed, code, python, log_folder, *grid_options(algo))
    if algo in PEARL_ALGORITHMS:
        line += f" && {shlex.join([python, '-m', 'research.scripts.run_task_inference', log_folder])}"
    return line


def side_line(study: SideStudy, seed: int, code: str, python: str, log_folder: str) -> str:
    """The shell line of one seed of a side study (``log_folder``: the runs folder above the study's own)."""
    folder = str(pathlib.Path(log_folder).parent / study.name)
    return sweep_line(study.algo, study.env_id, seed, code, python, folder, study.overrides, ())


def side_is_exported(study: SideStudy, seed: int) -> bool:
    """Whether the study's results folder holds a run of this seed's configuration."""
    return holds_run(study.results, study.algo, study.env_id, seed, study.overrides, ())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--code", default=".", help="checkout the runs use (a worktree that edits do not touch)")
    parser.add_argument("--python", default=sys.executable, help="interpreter of the runs")
    parser.add_argument("--log-folder", default=str(pathlib.Path("runs/reproduction_v2").resolve()))
    parser.add_argument("--results", type=pathlib.Path, default=RESULTS, help="the exported runs to skip")
    args = parser.parse_args(argv)
    remaining = [cell for cell in planned_cells() if not is_exported(*cell, args.results)]
    lines = [queue_line(*cell, args.code, args.python, args.log_folder) for cell in remaining]
    # Side runs: seed 0 right after RBF-PEARL's racer seeds in the plan, seeds 1-2 after the grid.
    after = remaining_index_after_racer(remaining)
    early, late = [], []
    for study in SIDE_STUDIES:
        for seed in (0, 1, 2):
            if not side_is_exported(study, seed):
                (early if seed == 0 else late).append(side_line(study, seed, args.code, args.python, args.log_folder))
    lines = lines[:after] + early + lines[after:] + late
    for line in lines:
        print(line)
    print(
        f"{len(remaining)} of {len(planned_cells())} cells to run, and {len(early) + len(late)} side runs.",
        file=sys.stderr,
    )


def remaining_index_after_racer(remaining: list[tuple[str, str, int]]) -> int:
    """Where the side runs' seed 0 goes among ``remaining`` (cells in planned order): before the first cell
    that the plan puts after RBF-PEARL's racer seed 2, so that it follows every cell planned up to there."""
    planned = planned_cells()
    boundary = planned.index(("rbf_pearl", RACER, 2))
    later = [index for index, cell in enumerate(remaining) if planned.index(cell) > boundary]
    return later[0] if later else len(remaining)


if __name__ == "__main__":
    main()
