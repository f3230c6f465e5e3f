"""Run ``task_inference`` on every finished PEARL run of a log folder that does not have it yet, and keep the
result in the run folder.

A run's model (4-14 MB) is not exported and a run folder outside the repository does not always survive a
session, so the own-z / other-task-z / z = 0 check of issue 19's done-when has to run while the model is
there. For every finished run of a PEARL variant under ``LOG_FOLDER`` (``<algo>/<env slug>_<n>/``) without
``task_inference_<z estimate>.json`` (by default for the z estimate the run meta-tests with), this adapts
the final model on the first 20 training and test tasks (``research/experiments/task_inference.py``) and
writes that run's result dict there; ``research/scripts/export_runs.py`` copies the file with the run. Each
run is claimed with a lock on ``.task_inference.lock`` in its folder, so the two queue workers can both call
this after each cell without doing a run twice; a worker killed half-way releases its lock, and the empty
lock file stays in the run folder (export leaves it behind). A run that cannot be analysed (a model that
does not load, say) is reported on stderr and skipped, so it does not hold up the runs after it; the exit
status is then 1.

    python -m research.scripts.run_task_inference runs/reproduction_v2
"""

from __future__ import annotations

import argparse
import fcntl
import json
import pathlib
import sys

from research.experiments.task_inference import evaluate_run
from sb3_pearl.common.atomic_files import write_text_atomically
from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES
from sb3_pearl_zoo.experiment import configured_runs, is_finished
from sb3_pearl_zoo.registry import PEARL_ALGORITHMS

LOCK_FILE = ".task_inference.lock"
RESULT_FILE = "task_inference_{posterior}.json"  # export_runs and reproduction_state read these names
RESULT_FILES = RESULT_FILE.format(posterior="*")


def result_file(run_dir: pathlib.Path, posterior: str) -> pathlib.Path:
    """Where a run folder keeps its task-inference result for ``posterior``."""
    return run_dir / RESULT_FILE.format(posterior=posterior)


def pending_runs(log_folder: pathlib.Path, posterior: str | None = None) -> list[tuple[pathlib.Path, str]]:
    """``(run folder, z estimate)`` of the finished PEARL runs under ``log_folder`` without a result for
    ``posterior`` (None: each run's own meta-test estimate)."""
    pending = []
    for run_dir, config in configured_runs(log_folder):
        if config.algo not in PEARL_ALGORITHMS:
            continue
        estimate = posterior or config.eval_posterior
        if not result_file(run_dir, estimate).exists() and is_finished(run_dir, config):
            pending.append((run_dir, estimate))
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log_folder", type=pathlib.Path, help="the runs' log folder")
    parser.add_argument(
        "--posterior", choices=POSTERIOR_ESTIMATES, help="z estimate (default: the one each run meta-tests with)"
    )
    parser.add_argument("--n-tasks", type=int, default=20, help="tasks per set (default 20)")
    args = parser.parse_args(argv)
    if not args.log_folder.is_dir():
        parser.error(f"{args.log_folder} is not a folder")
    failed = False
    for run_dir, posterior in pending_runs(args.log_folder, args.posterior):
        try:
            written = analyse(run_dir, posterior, args.n_tasks)
        except Exception as error:  # one broken run must not keep the others from being analysed
            print(f"{run_dir}: not analysed: {type(error).__name__}: {error}", file=sys.stderr)
            failed = True
            continue
        if written:
            result = json.loads(result_file(run_dir, posterior).read_text())
            print(
                f"{run_dir}: test tasks own z {result['test_own']:.2f}, another task's z "
                f"{result['test_other']:.2f}, z = 0 {result['test_prior_mean']:.2f}"
            )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
