"""How many of z's dimensions carry information at the end of meta-training: the KL per latent dimension.

PEARL logs, per iteration, the KL of the training contexts' posteriors to the prior and their variance, per
latent dimension (``train/kl_dim_<d>``, ``train/posterior_var_dim_<d>``, means over the iteration's gradient
steps and tasks). A dimension whose KL stays near 0 nats (variance near the prior's 1) carries nothing about
the task: the information bottleneck (``kl_lambda``) has collapsed it. This script reads those columns from
every run folder's ``progress.csv`` (exported run folders suffice; no model is loaded) and reports, per run,
the mean over its last ``--last`` logged iterations: each dimension's KL and variance, the KL summed over
dimensions (nats about the task that z can carry per context), and how many dimensions are used (KL above
``--min-kl`` nats).

It also splits the KL by where it comes from. Per dimension KL = (var + mean^2 - 1 - ln var) / 2, averaged over
tasks: the part that the logged mean variance alone accounts for, (v - 1 - ln v) / 2, and the rest, which is
at least the posterior means' share E[mean^2] / 2 (at least, because ln of the mean variance exceeds the mean
of ln var). A posterior that codes the task by sharpening around the prior's centre has nearly all of its KL
in the variance part; one whose means wander far from the prior has it in the rest (``kl_means_at_most``).

With ``--by-cell`` it also sums the runs up per algorithm and env (the posterior-collapse question of a grid:
how many of each cell's seeds switch a dimension off, and the KL's mean over its seeds); ``--out`` then writes
``{"runs": <the per-run results>, "cells": <the summary>}`` instead of the per-run results alone.

    python -m research.experiments.latent_usage RUN_DIR [RUN_DIR ...] [--last 5] [--min-kl 1.0] [--by-cell] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
from typing import Any

import numpy as np
import pandas as pd
import yaml

KL_COLUMN = re.compile(r"^train/kl_dim_(\d+)$")


def latent_usage(run_dir: pathlib.Path, last: int, min_kl: float) -> dict[str, Any]:
    """One run's per-dimension KL and posterior variance (means over its last ``last`` logged iterations)."""
    progress = pd.read_csv(run_dir / "progress.csv")
    dims = sorted(int(match.group(1)) for column in progress.columns if (match := KL_COLUMN.match(column)))
    if not dims:
        raise SystemExit(
            f"{run_dir / 'progress.csv'} logs no train/kl_dim_<d>: not a PEARL run, or one that never trained."
        )
    kl_columns = [f"train/kl_dim_{dim}" for dim in dims]
    variance_columns = [f"train/posterior_var_dim_{dim}" for dim in dims]
    logged = progress[kl_columns + variance_columns].dropna()
    if logged.empty:
        raise SystemExit(f"{run_dir / 'progress.csv'} has no row with every latent dimension's KL and variance.")
    tail = logged.iloc[-last:]
    kl = tail[kl_columns].to_numpy().mean(axis=0)
    variance = tail[variance_columns].to_numpy().mean(axis=0)
    kl_of_variances = (variance - 1 - np.log(variance)) / 2
    config = yaml.safe_load((run_dir / "config.yml").read_text()) if (run_dir / "config.yml").is_file() else {}
    return {
        "algo": config.get("algo"),
        "env_id": config.get("env_id"),
        "seed": config.get("seed"),
        "kl_lambda": config.get("hyperparams", {}).get("kl_lambda"),
        "iterations_averaged": len(tail),
        "kl_per_dim": kl.round(4).tolist(),
        "variance_per_dim": variance.round(5).tolist(),
        "kl_total": float(kl.sum()),
        "kl_variances": float(kl_of_variances.sum()),
        "kl_means_at_most": float((kl - kl_of_variances).sum()),
        "dims_used": int((kl > min_kl).sum()),
        "latent_dim": len(dims),
    }


def summarise_cells(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs grouped by (algorithm, env id), seeds in order: each seed's dimensions used, how many seeds use
    fewer than all (a collapsed dimension), and the total KL's mean and std over the seeds (population std)."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for result in results.values():
        cells.setdefault((str(result["algo"]), str(result["env_id"])), []).append(result)
    summary = []
    for (algo, env_id), runs in sorted(cells.items()):
        runs = sorted(runs, key=lambda run: (run["seed"] is None, run["seed"]))
        seeds = [run["seed"] for run in runs]
        if len(set(seeds)) < len(seeds):
            raise SystemExit(
                f"{algo} on {env_id}: seeds {seeds} repeat; pass one run per seed (a cell averages over seeds)."
            )
        kl_totals = np.array([run["kl_total"] for run in runs])
        summary.append(
            {
                "algo": algo,
                "env_id": env_id,
                "seeds": seeds,
                "dims_used": [run["dims_used"] for run in runs],
                "latent_dim": runs[0]["latent_dim"],
                "seeds_with_a_collapsed_dim": sum(run["dims_used"] < run["latent_dim"] for run in runs),
                "kl_total_mean": float(kl_totals.mean()),
                "kl_total_std": float(kl_totals.std()),
            }
        )
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--last", type=int, default=5, help="logged iterations to average at the end (default 5)")
    parser.add_argument("--min-kl", type=float, default=1.0, help="nats above which a dimension counts as used")
    parser.add_argument("--by-cell", action="store_true", help="also sum the runs up per algorithm and env")
    parser.add_argument("--out", type=pathlib.Path, help="JSON file to write")
    args = parser.parse_args()
    if args.last < 1:
        parser.error(f"--last must be >= 1, got {args.last}.")
    results = {str(run_dir): latent_usage(run_dir, args.last, args.min_kl) for run_dir in args.run_dirs}
    cells = summarise_cells(results) if args.by_cell else None
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        written: dict[str, Any] = results if cells is None else {"runs": results, "cells": cells}
        args.out.write_text(json.dumps(written, indent=2) + "\n")
    print(
        f"| run | kl_lambda | KL per dimension (nats) | posterior variance | KL total | of it: the variances, "
        f"the means at most | dims above {args.min_kl} |"
    )
    print("|---|---|---|---|---|---|---|")
    for run_dir, result in results.items():
        kl = " / ".join(f"{value:.2f}" for value in result["kl_per_dim"])
        variance = " / ".join(f"{value:.3f}" for value in result["variance_per_dim"])
        print(
            f"| {run_dir} | {result['kl_lambda']} | {kl} | {variance} | {result['kl_total']:.1f} "
            f"| {result['kl_variances']:.1f}, {result['kl_means_at_most']:.1f} "
            f"| {result['dims_used']} of {result['latent_dim']} |"
        )
    if cells is not None:
        print()
        print(
            f"| algorithm | env | seeds | dims above {args.min_kl} per seed | seeds with a collapsed dim | KL total |"
        )
        print("|---|---|---|---|---|---|")
        for cell in cells:
            seeds = ", ".join(str(seed) for seed in cell["seeds"])
            used = ", ".join(f"{dims} of {cell['latent_dim']}" for dims in cell["dims_used"])
            print(
                f"| {cell['algo']} | {cell['env_id']} | {seeds} | {used} "
                f"| {cell['seeds_with_a_collapsed_dim']} of {len(cell['seeds'])} "
                f"| {cell['kl_total_mean']:.1f} ± {cell['kl_total_std']:.1f} |"
            )


if __name__ == "__main__":
    main()
