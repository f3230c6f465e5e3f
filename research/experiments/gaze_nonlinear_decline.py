"""Non-linear gaze: on which meta-test tasks do runs lose return as they train, and what do those tasks share?

On this family the task-blind and oracle SACs of the re-run (400 training tasks, 250,000 steps) end lower
than their early meta-tests, and per-task returns span thousands, so a few tasks can move the 20-task
mean. For each run folder this script takes each test task's change from the mean of the first
``--first`` meta-tests to the mean of the last ``--last``, and relates it to the task's reward slopes
(``gaze_nonlinear_outlier.task_slopes``: what a speaker in view, a face in view and one unit of movement
are worth at the static head's usual frame). It reports per run:

- the mean change, and the mean change without the tasks whose ``movement_cost`` is above
  ``--movement-cost`` (where moving is penalised much more than on a typical task: the training tasks'
  median |movement_cost| is about 0.1);
- Spearman's rank correlation, with its p-value, between each slope and the per-task change;
- the tasks that lose more than ``--loss`` and their slopes.

It reads only ``evaluations.npz`` and ``config.yml`` (the exported runs suffice) and needs no model:

    python -m research.experiments.gaze_nonlinear_decline \\
        research/results/reproduction_v2/blind_sac/SocialRL-GazeControlNonLinear-v0_1 \\
        research/results/reproduction_v2/oracle_sac/SocialRL-GazeControlNonLinear-v0_1 \\
        --out research/results/diagnostics/gaze_nonlinear_decline.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.stats import spearmanr

import envs  # noqa: F401  (registers the SocialRL envs)
from research.experiments.gaze_nonlinear_outlier import ENV_ID, SLOPES, task_slopes
from sb3_pearl.common.tasks import derive_task_seeds
from sb3_pearl_zoo.experiment import read_config
from sb3_pearl_zoo.plots.runs import read_npz


def task_changes(run_dir: pathlib.Path, first: int, last: int) -> np.ndarray:
    """Each test task's mean return over the last ``last`` meta-tests minus that over the first ``first``."""
    returns = read_npz(run_dir / "evaluations.npz")["task_returns"]
    per_task = returns.reshape(len(returns), returns.shape[1], -1).mean(axis=-1)  # [meta-tests, tasks]
    if len(per_task) < first + last:
        raise SystemExit(f"{run_dir} has {len(per_task)} meta-tests; --first {first} and --last {last} overlap.")
    return per_task[-last:].mean(axis=0) - per_task[:first].mean(axis=0)


def meta_test_slopes(
    task_seed: int, n_test_tasks: int, env_kwargs: dict[str, Any] | None = None
) -> dict[str, np.ndarray]:
    """The slopes of the meta-test tasks that ``task_seed`` draws (PEARL's and the SACs' test tasks) in the env
    built with ``env_kwargs``."""
    env = gym.make(ENV_ID, **(env_kwargs or {}))
    tasks = env.unwrapped.sample_tasks(n_test_tasks, seed=derive_task_seeds(task_seed)[1])
    slopes = [task_slopes(env, task) for task in tasks]
    return {name: np.array([slope[name] for slope in slopes]) for name in SLOPES}


def task_drawing(env_kwargs: dict[str, Any]) -> str:
    """The env arguments that decide which tasks are drawn (all but the oracle's ``task_encoding``), as JSON so
    that runs can be compared; ``json.loads`` gives them back."""
    return json.dumps({key: value for key, value in env_kwargs.items() if key != "task_encoding"}, sort_keys=True)


def run_summary(change: np.ndarray, slopes: dict[str, np.ndarray], movement_cost: float, loss: float) -> dict[str, Any]:
    """The mean change with and without the move-penalising tasks, each slope's rank correlation with the
    change, and the tasks that lose more than ``loss``."""
    penalised = slopes["movement_cost"] > movement_cost
    correlations = {}
    for name, values in slopes.items():
        result = spearmanr(values, change)
        correlations[name] = {"spearman": float(result.statistic), "p_value": float(result.pvalue)}
    losers = np.flatnonzero(change < -loss)
    return {
        "mean_change": float(change.mean()),
        "move_penalising_tasks": [int(i) for i in np.flatnonzero(penalised)],
        "mean_change_without_them": float(change[~penalised].mean()) if (~penalised).any() else None,
        "spearman_slope_vs_change": correlations,
        "losing_tasks": {
            str(int(i)): {"change": float(change[i]), **{name: float(slopes[name][i]) for name in SLOPES}}
            for i in losers[np.argsort(change[losers])]
        },
        "change_per_task": change.tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders of the non-linear gaze env")
    parser.add_argument("--first", type=int, default=5, help="early meta-tests to average (default 5)")
    parser.add_argument("--last", type=int, default=5, help="late meta-tests to average (default 5)")
    parser.add_argument("--movement-cost", type=float, default=0.5, help="a move-penalising task's threshold")
    parser.add_argument("--loss", type=float, default=500.0, help="list the tasks that lose more than this")
    parser.add_argument("--out", type=pathlib.Path, help="JSON file to write")
    args = parser.parse_args()
    if args.first < 1 or args.last < 1:
        parser.error(f"--first and --last must be >= 1, got {args.first} and {args.last}")

    configs = {run_dir: read_config(run_dir) for run_dir in args.runs}
    for run_dir, config in configs.items():
        if config.env_id != ENV_ID:
            parser.error(f"{run_dir} is a run of {config.env_id}; this script reads runs of {ENV_ID}.")
    task_sets = {
        (c.hyperparams.get("task_seed", 0), c.hyperparams.get("n_test_tasks", 20), task_drawing(c.env_kwargs))
        for c in configs.values()
    }
    if len(task_sets) != 1:
        parser.error(
            "the runs meta-test on different test tasks (task_seed, n_test_tasks, env_kwargs that draw the tasks): "
            f"{sorted(task_sets)}"
        )
    task_seed, n_test_tasks, drawing = task_sets.pop()
    slopes = meta_test_slopes(int(task_seed), int(n_test_tasks), json.loads(drawing))
    summary: dict[str, Any] = {"env_id": ENV_ID, "task_seed": task_seed, "first": args.first, "last": args.last}
    summary["runs"] = {
        str(run_dir): run_summary(task_changes(run_dir, args.first, args.last), slopes, args.movement_cost, args.loss)
        for run_dir in args.runs
    }
    for run_dir, row in summary["runs"].items():
        print(
            f"{run_dir}: mean change {row['mean_change']:+.1f}, without the move-penalising tasks "
            f"{row['move_penalising_tasks']} {row['mean_change_without_them']:+.1f}"
        )
        for name, correlation in row["spearman_slope_vs_change"].items():
            print(f"    Spearman({name}, change) {correlation['spearman']:+.2f} (p {correlation['p_value']:.3f})")
        for index, task in row["losing_tasks"].items():
            slope_text = ", ".join(f"{name} {task[name]:+.2f}" for name in SLOPES)
            print(f"    task {index}: {task['change']:+.0f} ({slope_text})")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
