"""Final return on each meta-test task for several finished runs of one env, next to the task itself.

Every algorithm here meets the same test tasks from the same start states, so the columns compare per
task; with convex-weight tasks (linear gaze, social navigation) the weights show where one method wins.
Prints a Markdown table (and writes it with ``--out``).

    python -m research.experiments.per_task_returns RUN_DIR [RUN_DIR ...] [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from sb3_pearl_zoo.experiment import read_config
from sb3_pearl_zoo.multitask_sac import task_sets


def final_task_returns(run_dir: pathlib.Path) -> np.ndarray:
    """The last evaluation's return per test task (mean over its episodes)."""
    with np.load(run_dir / "evaluations.npz") as data:
        return data["task_returns"][-1].mean(axis=-1)


def describe(task) -> str:
    """A short text of a task: its weights, or its type's name for structured tasks."""
    array = np.asarray(task) if not isinstance(task, dict) else None
    if array is not None and array.ndim == 1:
        return "(" + ", ".join(f"{value:.2f}" for value in array) + ")"
    return type(task).__name__


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, help="Markdown file to write")
    args = parser.parse_args()
    configs = [read_config(run_dir) for run_dir in args.run_dirs]
    if len({config.env_id for config in configs}) != 1:
        parser.error("the runs must share one env")
    returns = [final_task_returns(run_dir) for run_dir in args.run_dirs]
    n_tasks = len(returns[0])
    seed = configs[0].hyperparams.get("task_seed", 0)
    _, tests = task_sets(configs[0].make_env, {"n_train_tasks": 1, "n_test_tasks": n_tasks, "task_seed": seed})
    names = [f"{config.algo} s{config.seed}" for config in configs]
    lines = [f"| task | weights | {' | '.join(names)} |", f"|---|---|{'---|' * len(names)}"]
    for index in range(n_tasks):
        cells = " | ".join(f"{values[index]:.1f}" for values in returns)
        lines.append(f"| {index} | {describe(tests[index])} | {cells} |")
    lines.append(f"| mean | | {' | '.join(f'{values.mean():.1f}' for values in returns)} |")
    table = "\n".join(lines)
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table + "\n")


if __name__ == "__main__":
    main()
