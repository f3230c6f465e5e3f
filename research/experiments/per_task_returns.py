"""Final return (or success rate) on each meta-test task for several finished runs of one env, next to the
task itself.

Every algorithm here meets the same test tasks from the same start states, so the columns compare per
task; with convex-weight tasks (linear gaze, social navigation) the weights show where one method wins.
``--last N`` averages each task over the run's last N meta-tests; ``--score success`` reads the success
rate (``task_successes``, envs that report success) and adds, per run, how many tasks were never and always
reached. ``--split-weight K T`` adds each run's mean over the tasks whose weight ``K`` is at least ``T`` and over
the others (convex-weight tasks), to show on which part of the family a method gains. Prints a Markdown table
(and writes it with ``--out``).

    python -m research.experiments.per_task_returns RUN_DIR [RUN_DIR ...] [--score success] [--last 5]
        [--split-weight K T] [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from sb3_pearl_zoo.experiment import read_config
from sb3_pearl_zoo.multitask_sac import task_sets

SCORE_KEYS = {"return": "task_returns", "success": "task_successes"}


def final_task_returns(run_dir: pathlib.Path, score: str = "return", last: int = 1) -> np.ndarray:
    """Each test task's score (mean over its episodes) in the last evaluation, or averaged over the last
    ``last`` evaluations."""
    with np.load(run_dir / "evaluations.npz") as data:
        key = SCORE_KEYS[score]
        if key not in data:
            raise SystemExit(f"{run_dir} has no {key} in evaluations.npz: its env does not report {score}.")
        return data[key][-last:].mean(axis=(0, -1))


def describe(task) -> str:
    """A short text of a task: its weights, or its type's name for structured tasks."""
    if isinstance(task, tuple):  # a named task, e.g. Meta-World's ("test", 7)
        return str(task)
    array = np.asarray(task) if not isinstance(task, dict) else None
    if array is not None and array.ndim == 1 and np.issubdtype(array.dtype, np.number):
        return "(" + ", ".join(f"{value:.2f}" for value in array) + ")"
    return type(task).__name__


def split_means(returns: np.ndarray, weights: np.ndarray, threshold: float) -> tuple[float, float]:
    """The mean of ``returns`` over the tasks whose ``weights`` are at least ``threshold``, and over the rest."""
    high = np.asarray(weights) >= threshold
    if high.all() or not high.any():
        raise SystemExit(f"A split at {threshold:g} puts every task on one side; pick a weight between the tasks'.")
    return float(returns[high].mean()), float(returns[~high].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, help="Markdown file to write")
    parser.add_argument("--score", choices=sorted(SCORE_KEYS), default="return", help="what to read per task")
    parser.add_argument("--last", type=int, default=1, help="average over the last N meta-tests (1: the final)")
    parser.add_argument(
        "--split-weight",
        nargs=2,
        metavar=("K", "T"),
        help="also the mean over the tasks whose weight K (0-based) is >= T, and over the others",
    )
    args = parser.parse_args()
    if args.last < 1:
        parser.error("--last must be >= 1")
    configs = [read_config(run_dir) for run_dir in args.run_dirs]
    if len({config.env_id for config in configs}) != 1:
        parser.error("the runs must share one env")
    returns = [final_task_returns(run_dir, args.score, args.last) for run_dir in args.run_dirs]
    n_tasks = len(returns[0])
    seed = configs[0].hyperparams.get("task_seed", 0)
    _, tests = task_sets(configs[0].make_env, {"n_train_tasks": 1, "n_test_tasks": n_tasks, "task_seed": seed})
    names = [f"{config.algo} s{config.seed}" for config in configs]
    digits = 2 if args.score == "success" else 1
    lines = [f"| task | weights | {' | '.join(names)} |", f"|---|---|{'---|' * len(names)}"]
    for index in range(n_tasks):
        cells = " | ".join(f"{values[index]:.{digits}f}" for values in returns)
        lines.append(f"| {index} | {describe(tests[index])} | {cells} |")
    lines.append(f"| mean | | {' | '.join(f'{values.mean():.{digits}f}' for values in returns)} |")
    if args.score == "success":
        lines.append(f"| never reached | | {' | '.join(str(int((values == 0).sum())) for values in returns)} |")
        lines.append(f"| always reached | | {' | '.join(str(int((values == 1).sum())) for values in returns)} |")
    if args.split_weight is not None:
        try:
            index, threshold = int(args.split_weight[0]), float(args.split_weight[1])
            weights = np.array([np.asarray(task, dtype=float)[index] for task in tests])
        except (ValueError, TypeError, IndexError):
            parser.error(f"--split-weight needs a weight index of these tasks and a number, got {args.split_weight}")
        splits = [split_means(values, weights, threshold) for values in returns]
        n_high = int((weights >= threshold).sum())
        labels = (f"weight {index} >= {threshold:g} ({n_high} tasks)", f"the other {n_tasks - n_high}")
        for side, label in enumerate(labels):
            lines.append(f"| {label} | | {' | '.join(f'{split[side]:.{digits}f}' for split in splits)} |")
    table = "\n".join(lines)
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table + "\n")


if __name__ == "__main__":
    main()
