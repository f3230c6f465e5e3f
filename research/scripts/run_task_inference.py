"""Run ``task_inference`` on every finished PEARL run of a log folder that does not have it yet, and keep the
result in the run folder.

A run's model (4-14 MB) is not exported and a run folder outside the repository does not always survive a
session, so the own-z / other-task-z / z = 0 check of issue 19's done-when has to run while the model is
there. For every finished run of a PEARL variant under ``LOG_FOLDER`` (``<algo>/<env slug>_<n>/``) without
``task_inference_<posterior>.json``, this adapts the final model on the first 20 training and test tasks
(``research/experiments/task_inference.py``) and writes that run's result dict there;
``research/scripts/export_runs.py`` copies the file with the run. Each run is claimed with a lock on
``.task_inference.lock`` in its folder, so the two queue workers can both call this after each cell
without doing a run twice; a worker killed half-way releases its lock.

    python -m research.scripts.run_task_inference runs/reproduction_v2
"""

from __future__ import annotations

import argparse
import fcntl
import json
import pathlib

from research.experiments.task_inference import evaluate_run
from sb3_pearl.common.atomic_files import write_text_atomically
from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES
from sb3_pearl_zoo.experiment import CONFIG_FILE, is_finished, read_config
from sb3_pearl_zoo.registry import PEARL_ALGORITHMS

LOCK_FILE = ".task_inference.lock"


def result_file(run_dir: pathlib.Path, posterior: str) -> pathlib.Path:
    """Where a run folder keeps its task-inference result for ``posterior``."""
    return run_dir / f"task_inference_{posterior}.json"


def pending_runs(log_folder: pathlib.Path, posterior: str) -> list[pathlib.Path]:
    """The finished PEARL run folders under ``log_folder`` without a result for ``posterior``."""
    pending = []
    for config_file in sorted(log_folder.glob(f"*/*/{CONFIG_FILE}")):
        run_dir = config_file.parent
        if result_file(run_dir, posterior).exists():
            continue
        config = read_config(run_dir)
        if config.algo in PEARL_ALGORITHMS and is_finished(run_dir, config):
            pending.append(run_dir)
    return pending


def analyse(run_dir: pathlib.Path, posterior: str, n_tasks: int) -> bool:
    """Write ``run_dir``'s result unless another process holds its lock or wrote it first; True if written."""
    with open(run_dir / LOCK_FILE, "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        target = result_file(run_dir, posterior)
        if target.exists():
            return False
        write_text_atomically(target, json.dumps(evaluate_run(run_dir, n_tasks, posterior), indent=2))
        return True


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log_folder", type=pathlib.Path, help="the runs' log folder")
    parser.add_argument("--posterior", choices=POSTERIOR_ESTIMATES, default="product", help="z estimate")
    parser.add_argument("--n-tasks", type=int, default=20, help="tasks per set (default 20)")
    args = parser.parse_args(argv)
    if not args.log_folder.is_dir():
        parser.error(f"{args.log_folder} is not a folder")
    for run_dir in pending_runs(args.log_folder, args.posterior):
        if analyse(run_dir, args.posterior, args.n_tasks):
            result = json.loads(result_file(run_dir, args.posterior).read_text())
            print(
                f"{run_dir}: test tasks own z {result['test_own']:.2f}, another task's z "
                f"{result['test_other']:.2f}, z = 0 {result['test_prior_mean']:.2f}"
            )


if __name__ == "__main__":
    main()
