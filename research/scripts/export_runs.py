"""Copy the small files of finished run folders into a results folder that is committed.

For every finished run under ``SOURCE`` (``SOURCE/<algo>/<env slug>_<n>/`` with its final file), copy
``config.yml``, ``evaluations.npz`` and ``progress.csv`` to ``DEST/<algo>/<env slug>_<n>/``, with the
analyses kept in the run folder (``task_inference_<posterior>.json`` of
``research/scripts/run_task_inference.py``); models, replay buffers, checkpoints and TensorBoard events stay
behind. ``DEST`` is then a log folder that ``python -m sb3_pearl_zoo.plots`` reads like the original. A run
already in ``DEST`` with the same configuration only receives the analyses it lacks; unfinished runs are
listed and skipped.

    python -m research.scripts.export_runs runs/reproduction research/results/reproduction
"""

from __future__ import annotations

import argparse
import pathlib
import shutil

from research.scripts.run_task_inference import RESULT_FILES
from sb3_pearl_zoo.experiment import CONFIG_FILE, EVALUATIONS_FILE, configured_runs, find_run, is_finished
from sb3_pearl_zoo.run_logger import PROGRESS_FILE

EXPORTED_FILES = (CONFIG_FILE, EVALUATIONS_FILE, PROGRESS_FILE)


def copy_missing_analyses(run_dir: pathlib.Path, target: pathlib.Path) -> list[pathlib.Path]:
    """Copy the analyses of ``run_dir`` that ``target`` does not hold yet; returns the copied files."""
    copied = []
    for analysis in sorted(run_dir.glob(RESULT_FILES)):  # written after training, so they may come later
        if not (target / analysis.name).exists():
            shutil.copy2(analysis, target / analysis.name)
            copied.append(target / analysis.name)
    return copied


def export(
    source: pathlib.Path, dest: pathlib.Path
) -> tuple[list[pathlib.Path], list[pathlib.Path], list[pathlib.Path]]:
    """Copy the finished runs of ``source`` into ``dest``; returns ``(copied, unfinished)`` source folders
    and the analyses copied into runs exported before."""
    copied, unfinished, analyses = [], [], []
    for run_dir, config in configured_runs(source):
        if not is_finished(run_dir, config):
            unfinished.append(run_dir)
            continue
        existing = find_run(dest, config)
        if existing is not None:
            analyses += copy_missing_analyses(run_dir, existing)
            continue
        target = dest / config.algo / run_dir.name
        while target.exists():  # the same folder name with another configuration: take the next number
            stem, number = target.name.rsplit("_", 1)
            target = target.with_name(f"{stem}_{int(number) + 1}")
        target.mkdir(parents=True)
        for name in EXPORTED_FILES:
            shutil.copy2(run_dir / name, target / name)
        copy_missing_analyses(run_dir, target)
        copied.append(run_dir)
    return copied, unfinished, analyses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=pathlib.Path, help="log folder of the runs")
    parser.add_argument("dest", type=pathlib.Path, help="results folder to copy into")
    args = parser.parse_args()
    copied, unfinished, analyses = export(args.source, args.dest)
    for run_dir in copied:
        print(f"copied {run_dir}")
    for analysis in analyses:
        print(f"added {analysis}")
    for run_dir in unfinished:
        print(f"unfinished, skipped: {run_dir}")


if __name__ == "__main__":
    main()
