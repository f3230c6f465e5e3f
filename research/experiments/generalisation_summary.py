"""Summarise issue 19's study grids: every run's meta-test return per z estimate, and each cell's mean.

For each grid folder under ``--root`` (``research/results/generalisation/<grid>/``, exported run folders), every
RBF-PEARL run is scored by its final meta-test and by the mean of its last ``--last`` meta-tests, with
each z estimate it scored (``mean``, ``product``, ``sample``, ``online``). Runs are grouped into cells by
grid, env and the hyperparameters that differ from the cpu-scale file (``n_train_tasks: 400``, say);
each cell's mean and std over seeds and the share of the task-blind-to-oracle gap it closes are printed as
Markdown and written to ``--out`` as JSON. The references are scored the same way: a grid that changes the
budget or the task family holds its own task-blind and oracle SAC runs (``blind_sac/``, ``oracle_sac/``
beside ``rbf_pearl/``); a cell uses their mean over seeds where both were trained for as many steps and on
the same family (``env_kwargs``) as it was, and stops if one of them was run with two different settings
there (rather than pool them); other cells use ``research/results/reproduction/table_last5.json``. The
reference runs themselves are listed too, per grid, env, algorithm and changed setting (a grid may hold
nothing but reference runs, as a check of how the references depend on a setting).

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
# Run settings outside ``hyperparams`` that change what is trained (the budget, the task family) or how
# often it is scored.
RUN_SETTINGS = ("n_timesteps", "eval_freq", "env_kwargs")
# Baselines a grid may hold as its own references, by their name in table_last5.json.
REFERENCE_ALGOS = {"blind_sac": "Task-blind SAC", "oracle_sac": "Oracle SAC"}


def configuration(run_dir: pathlib.Path) -> tuple[str, str, int, int, dict[str, Any]]:
    """(algo, env id, seed, step budget, the settings that differ from the cpu-scale file) of a run folder."""
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    default = resolve_config(config["algo"], config["env_id"])
    changed = {key: config[key] for key in RUN_SETTINGS if key in config and getattr(default, key) != config[key]}
    for key, value in config["hyperparams"].items():
        if key in NOT_THE_CONFIGURATION:
            continue
        before = default.hyperparams.get(key, value)
        if isinstance(value, dict) and isinstance(before, dict):
            # A mapping (policy_kwargs) names only its keys that changed, as policy_kwargs.<key>.
            changed.update((f"{key}.{inner}", item) for inner, item in value.items() if before.get(inner) != item)
        elif before != value:
            changed[key] = value
    return config["algo"], config["env_id"], int(config["seed"]), int(config["n_timesteps"]), changed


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


def matching_references(
    reference_cells: list[dict[str, Any]], grid: str, env_id: str, n_timesteps: int, env_kwargs: Any
) -> dict[str, list[float]]:
    """The grid's own reference runs that a cell is measured against, ``{algo: [last-N score per seed]}``: the
    same grid, env, step budget and task family (``env_kwargs``, ``None`` for the env's default).

    :raises SystemExit: if an algorithm has runs with different settings among them, which would be pooled.
    """
    found: dict[str, list[dict[str, Any]]] = {}
    for cell in reference_cells:
        if (cell["grid"], cell["env_id"], cell["n_timesteps"]) == (grid, env_id, n_timesteps) and cell["changed"].get(
            "env_kwargs"
        ) == env_kwargs:
            found.setdefault(cell["algo"], []).append(cell)
    for algo, cells in found.items():
        if len(cells) > 1:
            settings = "; ".join(json.dumps(cell["changed"], sort_keys=True) for cell in cells)
            raise SystemExit(
                f"{grid}: the {algo} references of {env_id} at {n_timesteps} steps were run with different settings "
                f"({settings}); keep one setting per grid, budget and family, or split the grid."
            )
    return {algo: list(cells[0]["seeds"].values()) for algo, cells in found.items()}


def reference_levels(env_id: str, own: dict[str, list[float]]) -> tuple[float, float, str] | None:
    """The task-blind and oracle SACs' levels on ``env_id``, and where they come from (None if unknown).

    :param own: the grid's own reference runs' last-N scores that match the cell, by algorithm; used when
        both baselines are there, else the reproduction's ``table_last5.json``.
    """
    if all(own.get(algo) for algo in REFERENCE_ALGOS):
        blind, oracle = (float(np.mean(own[algo])) for algo in REFERENCE_ALGOS)
        seeds = "/".join(str(len(own[algo])) for algo in REFERENCE_ALGOS)
        return blind, oracle, f"this grid's task-blind and oracle SAC runs ({seeds} seeds)"
    if not REFERENCES.is_file():
        return None
    table = json.loads(REFERENCES.read_text())
    try:
        blind, oracle = (table[name][env_id]["mean"] for name in REFERENCE_ALGOS.values())
    except KeyError:
        return None
    return blind, oracle, str(REFERENCES)


def summarise(root: pathlib.Path, last: int) -> dict[str, Any]:
    """Every run's scores, every cell's mean, std and gap closed, and the reference runs' cells, by grid."""
    runs, cells, budgets = [], {}, {}
    # (grid, env, algo, changed) -> the step budget and {seed: last-N score} of a grid's own reference runs.
    references: dict[tuple[str, str, str, str], dict[str, Any]] = {}
    for config_file in sorted(root.glob("*/*/*/config.yml")):
        run_dir = config_file.parent
        algo, env_id, seed, n_timesteps, changed = configuration(run_dir)
        grid = run_dir.parents[1].name
        if algo in REFERENCE_ALGOS:
            score = float(load_evaluations(run_dir, algo).returns[-last:].mean())
            key = (grid, env_id, algo, json.dumps(changed, sort_keys=True))
            references.setdefault(key, {"n_timesteps": n_timesteps, "seeds": {}})["seeds"][seed] = score
            continue
        scores = run_scores(run_dir, algo, last)
        runs.append({"grid": grid, "run": str(run_dir), "env_id": env_id, "seed": seed, "changed": changed, **scores})
        key = (grid, env_id, json.dumps(changed, sort_keys=True))
        cells.setdefault(key, []).append(scores)
        budgets[key] = n_timesteps
    reference_cells = [
        {
            "grid": grid,
            "env_id": env_id,
            "algo": algo,
            "changed": json.loads(changed),
            "n_timesteps": found["n_timesteps"],
            "n_seeds": len(found["seeds"]),
            "seeds": {str(seed): value for seed, value in sorted(found["seeds"].items())},
            "mean": float(np.mean(list(found["seeds"].values()))),
            "std": float(np.std(list(found["seeds"].values()))),
        }
        for (grid, env_id, algo, changed), found in sorted(references.items())
    ]
    summary = []
    for key, members in sorted(cells.items()):
        grid, env_id, changed = key
        own = matching_references(reference_cells, grid, env_id, budgets[key], json.loads(changed).get("env_kwargs"))
        levels = reference_levels(env_id, own)
        row: dict[str, Any] = {"grid": grid, "env_id": env_id, "changed": json.loads(changed), "n_seeds": len(members)}
        if levels is not None:
            row["references"] = {"blind": levels[0], "oracle": levels[1], "source": levels[2]}
        for estimate in ESTIMATES:
            values = [member[estimate]["last"] for member in members if estimate in member]
            if len(values) != len(members):
                continue
            mean = float(np.mean(values))
            row[estimate] = {"mean": mean, "std": float(np.std(values))}
            if levels is not None:
                blind, oracle, _ = levels
                row[estimate]["gap_closed"] = (mean - blind) / (oracle - blind)
        summary.append(row)
    return {
        "last": last,
        "default_references": str(REFERENCES),
        "runs": runs,
        "cells": summary,
        "reference_cells": reference_cells,
    }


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


def reference_markdown(result: dict[str, Any]) -> str:
    """The grids' own reference runs as a Markdown table: last-N score per seed, mean ± std."""
    lines = ["| grid | env | algorithm | changed | seeds (last N) | mean ± std |", "|---|---|---|---|---|---|"]
    for row in result["reference_cells"]:
        changed = ", ".join(f"{key}: {value}" for key, value in row["changed"].items()) or "(cpu scale)"
        seeds = ", ".join(f"{seed}: {value:.1f}" for seed, value in row["seeds"].items())
        lines.append(
            f"| {row['grid']} | {row['env_id']} | {REFERENCE_ALGOS[row['algo']]} | {changed} | {seeds} | "
            f"{row['mean']:.1f} ± {row['std']:.1f} |"
        )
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
    if result["reference_cells"]:
        print()
        print(reference_markdown(result))


if __name__ == "__main__":
    main()
