"""A hyperparameter ablation: final meta-test return against the value of one hyperparameter.

The paper's RBF ablation (return against the number of RBF units k) is
``ablation LOGDIR [LOGDIR ...] --env ENV --key policy_kwargs.n_rbf`` over runs made with ``sweep.py --grid
"policy_kwargs.n_rbf:[3, 5, 12, 15]"`` and the main grid's runs, which have the default k = 9. Runs are
grouped by the key's value in their ``config.yml`` (a run that does not set it has the policy's default
where one is known, e.g. k = 9); each point is the mean over seeds of the final return, with the seeds'
standard deviation as error bar.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sb3_pearl.latent_transforms import DEFAULT_N_RBF
from sb3_pearl.plots.runs import PlotError, algo_name, env_name, load_config, load_env_runs

# Values that a config leaves unset because the class default applies.
KNOWN_DEFAULTS: Mapping[str, Any] = {"policy_kwargs.n_rbf": DEFAULT_N_RBF}
MISSING = object()


def dotted_value(hyperparams: Mapping[str, Any], key: str) -> Any:
    """``hyperparams[a][b]`` for ``key = "a.b"``, or ``MISSING``."""
    value: Any = hyperparams
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return MISSING
        value = value[part]
    return value


def ablation_points(
    logdirs: str | Path | Sequence[str | Path], env_id: str, key: str, algo: str
) -> dict[Any, list[float]]:
    """Final returns of ``algo``'s runs on ``env_id`` in one or several log folders, grouped by the value
    of ``key``. Each log folder must hold runs of ``algo`` on ``env_id``."""
    folders = [logdirs] if isinstance(logdirs, str | Path) else list(logdirs)
    # load_env_runs raises PlotError, naming what the folder holds, if it has no such runs.
    runs = [run for logdir in folders for run in load_env_runs(logdir, env_id, [algo])[algo]]
    points: dict[Any, list[float]] = {}
    for run in runs:
        value = dotted_value(load_config(run.path).get("hyperparams") or {}, key)
        if value is MISSING:
            value = KNOWN_DEFAULTS.get(key, MISSING)
        if value is MISSING:
            raise PlotError(f"{run.path / 'config.yml'} does not set {key!r} and its default is not known here.")
        points.setdefault(value, []).append(run.final_return)
    return points


def ablation_figure(
    logdirs: str | Path | Sequence[str | Path], env_id: str, key: str, algo: str = "rbf_pearl"
) -> Figure:
    """Final meta-test return (mean and std over seeds) against the values of ``key``, over the runs of
    one or several log folders."""
    points = ablation_points(logdirs, env_id, key, algo)
    values = sorted(points)
    means = np.array([np.mean(points[value]) for value in values])
    stds = np.array([np.std(points[value]) for value in values])
    figure = Figure(figsize=(5.4, 3.8), layout="constrained")
    axis = figure.add_subplot()
    positions = values if all(isinstance(value, int | float) for value in values) else list(range(len(values)))
    axis.errorbar(positions, means, yerr=stds, marker="o", capsize=4)
    for position, value, mean in zip(positions, values, means, strict=True):
        axis.annotate(f"n={len(points[value])}", (position, mean), textcoords="offset points", xytext=(6, 6))
    if positions is not values:
        axis.set_xticks(positions, [str(value) for value in values])
    axis.set(xlabel=key, ylabel="final meta-test return", title=f"{env_name(env_id)}: {algo_name(algo)}")
    return figure
