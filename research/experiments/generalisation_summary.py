"""Summarise issue 19's study grids: every run's meta-test return per z estimate, and each cell's mean.

For each grid folder under ``--root`` (``research/results/generalisation/<grid>/``, exported run folders), every
RBF-PEARL run is scored by its final meta-test and by the mean of its last ``--last`` meta-tests, with
each z estimate it scored (``mean``, ``product``, ``sample``, ``online``). Runs are grouped into cells by
grid, env and the hyperparameters that differ from the cpu-scale file (``n_train_tasks: 400``, say);
each cell's mean and std over seeds and the share of the task-blind-to-oracle gap it closes (references:
``research/results/reproduction/table_last5.json``, scored the same way) are printed as Markdown and written to
``--out`` as JSON.

    python -m research.experiments.generalisation_summary [--root research/results/generalisation] [--last 5] \
        [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import numpy as np
import yaml

from sb3_pearl_zoo.experiment import resolve_config
from sb3_pearl_zoo.plots.runs import PlotError, load_evaluations

ESTIMATES = ("mean", "product", "sample", "online")
# Paths relative to the repository root, where the script runs (``python -m``).
RESULTS = pathlib.Path("research/results")
REFERENCES = RESULTS / "reproduction" / "table_last5.json"
# Settings that say how a run was measured or where, not what was trained.
NOT_THE_CONFIGURATION = ("precision",)


def configuration(run_dir: pathlib.Path) -> tuple[str, str, int, dict[str, Any]]:
    """(algo, env id, seed, the hyperparameters that differ from the cpu-scale file) of a run folder."""
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    default = resolve_config(config["algo"], config["env_id"]).hyperparams
    changed = {
        key: value
        for key, value in config["hyperparams"].items()
        if key not in NOT_THE_CONFIGURATION and default.get(key, value) != value
    }
    return config["algo"], config["env_id"], int(config["seed"]), changed


def run_scores(run_dir: pathlib.Path, algo: str, last: int) -> dict[str, dict[str, float]]:
    """``{estimate: {"final": .., "last": ..}}`` for every z estimate the run scored."""
    scores = {}
    for estimate in ESTIMATES:
        try:
            evaluations = load_evaluations(run_dir, algo, estimate)
        except PlotError:
            continue
        scores[estimate] = {
            "final": float(evaluations.returns[-1]),
            "last": float(evaluations.returns[-last:].mean()),
        }
    return scores


def reference_levels(env_id: str) -> tuple[float, float] | None:
    """The task-blind and oracle SACs' last-5 means on ``env_id`` (None if not in the table)."""
    if not REFERENCES.is_file():
        return None
    table = json.loads(REFERENCES.read_text())
    try:
        return table["Task-blind SAC"][env_id]["mean"], table["Oracle SAC"][env_id]["mean"]
    except KeyError:
        return None


def summarise(root: pathlib.Path, last: int) -> dict[str, Any]:
    """Every run's scores and every cell's mean, std and gap closed, by grid."""
    runs, cells = [], {}
    for config_file in sorted(root.glob("*/*/*/config.yml")):
        run_dir = config_file.parent
        algo, env_id, seed, changed = configuration(run_dir)
        scores = run_scores(run_dir, algo, last)
        grid = run_dir.parents[1].name
        runs.append({"grid": grid, "run": str(run_dir), "env_id": env_id, "seed": seed, "changed": changed, **scores})
        key = (grid, env_id, json.dumps(changed, sort_keys=True))
        cells.setdefault(key, []).append(scores)
    summary = []
    for (grid, env_id, changed), members in sorted(cells.items()):
        levels = reference_levels(env_id)
        row: dict[str, Any] = {"grid": grid, "env_id": env_id, "changed": json.loads(changed), "n_seeds": len(members)}
        for estimate in ESTIMATES:
            values = [member[estimate]["last"] for member in members if estimate in member]
            if len(values) != len(members):
                continue
            mean = float(np.mean(values))
            row[estimate] = {"mean": mean, "std": float(np.std(values))}
            if levels is not None:
                blind, oracle = levels
                row[estimate]["gap_closed"] = (mean - blind) / (oracle - blind)
        summary.append(row)
    return {"last": last, "references": str(REFERENCES), "runs": runs, "cells": summary}


def markdown(result: dict[str, Any]) -> str:
    """The cells as a Markdown table: mean ± std over seeds of the last-N score, and the gap closed."""
    lines = [
        "| grid | env | changed | seeds | " + " | ".join(ESTIMATES) + " |",
        "|---|---|---|---|" + "---|" * len(ESTIMATES),
    ]
    for row in result["cells"]:
        cells = []
        for estimate in ESTIMATES:
            if estimate not in row:
                cells.append("n/a")
                continue
            value = row[estimate]
            gap = f" ({value['gap_closed']:+.0%})" if "gap_closed" in value else ""
            cells.append(f"{value['mean']:.1f} ± {value['std']:.1f}{gap}")
        changed = ", ".join(f"{key}: {value}" for key, value in row["changed"].items()) or "(cpu scale)"
        lines.append(f"| {row['grid']} | {row['env_id']} | {changed} | {row['n_seeds']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=pathlib.Path, default=RESULTS / "generalisation")
    parser.add_argument("--last", type=int, default=5, help="score a run by the mean of its last N meta-tests")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "generalisation" / "summary.json")
    args = parser.parse_args()
    result = summarise(args.root, args.last)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(markdown(result))


if __name__ == "__main__":
    main()
