"""A hyperparameter ablation: final meta-test return against the value of one hyperparameter.

The paper's RBF ablation (return against the number of RBF units k) is
``ablation LOGDIR [LOGDIR ...] --env ENV --key policy_kwargs.transform_units`` over runs made with
``sweep.py --grid "policy_kwargs.transform_units:[3, 5, 12, 15]"`` (runs made before the rename set its old
name, ``n_rbf``, which counts the same) and the main grid's runs, which have the default k = 9. Runs are
grouped by the key's value in their ``config.yml`` (a run that does not set it has the policy's default
where one is known, e.g. k = 9); each point is the mean over seeds of the final return, with the seeds'
standard deviation as error bar.

A run's score is its final meta-test return, or with ``last`` > 1 its mean over its last ``last``
meta-tests (as ``table --last``), which steadies a ranking where neighbouring evaluations jump. Reference
algorithms found in the same log folders (by default PEARL, the task-blind and the oracle SAC) are drawn
as horizontal lines at their mean score, with a band of one standard deviation over their seeds, so that
each k is read against the method without the RBF layer and against the bounds of the task.
:func:`ablation_table` gives the same numbers per seed in Markdown, so that a write-up quotes the figure's
points from the command that drew it.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.figure import Figure

from sb3_pearl.pearl.latent_transforms import DEFAULT_TRANSFORM_UNITS
from sb3_pearl_zoo.plots.runs import (
    Evaluations,
    PlotError,
    algo_colour,
    algo_name,
    env_name,
    load_config,
    load_env_runs,
)
from sb3_pearl_zoo.plots.table import final_scores
from sb3_pearl_zoo.registry import ALGOS, canonical_name

# Values that a config leaves unset because the class default applies.
KNOWN_DEFAULTS: Mapping[str, Any] = {"policy_kwargs.transform_units": DEFAULT_TRANSFORM_UNITS}
# Old names of hyperparameters, read as the new ones (runs made before the rename set policy_kwargs.n_rbf).
KEY_ALIASES: Mapping[str, str] = {"policy_kwargs.n_rbf": "policy_kwargs.transform_units"}
# Axis labels of hyperparameters that have a name in the paper; other keys are shown as they are.
KEY_LABELS: Mapping[str, str] = {
    "policy_kwargs.transform_units": "RBF units per latent dimension k (policy_kwargs.transform_units)"
}
DEFAULT_REFERENCES = ("mlp_pearl", "blind_sac", "oracle_sac")
MISSING = object()


class RunScore(NamedTuple):
    """One run's score and the seed it ran with (None if its config.yml names none)."""

    seed: int | None
    score: float


def dotted_value(hyperparams: Mapping[str, Any], key: str) -> Any:
    """``hyperparams[a][b]`` for ``key = "a.b"``, or ``MISSING``."""
    value: Any = hyperparams
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return MISSING
        value = value[part]
    return value


def canonical_key(key: str) -> str:
    """The hyperparameter's current name (``policy_kwargs.n_rbf`` is ``policy_kwargs.transform_units``)."""
    return KEY_ALIASES.get(key, key)


def hyperparameter_value(hyperparams: Mapping[str, Any], key: str) -> Any:
    """A run's value of ``key`` under its current name or any old one (``MISSING`` if it sets neither)."""
    names = [canonical_key(key), *(old for old, new in KEY_ALIASES.items() if new == canonical_key(key))]
    values = [dotted_value(hyperparams, name) for name in names]
    return next((value for value in values if value is not MISSING), MISSING)


def as_folders(logdirs: str | Path | Sequence[str | Path]) -> list[str | Path]:
    """One log folder or several, as a list."""
    return [logdirs] if isinstance(logdirs, str | Path) else list(logdirs)


def run_score(run: Evaluations, config: Mapping[str, Any], last: int) -> RunScore:
    """The run's seed (from its ``config``) and its meta-test return averaged over its tasks and its last
    ``last`` evaluations."""
    return RunScore(config.get("seed"), float(final_scores([run], last).mean()))


def ablation_points(
    logdirs: str | Path | Sequence[str | Path], env_id: str, key: str, algo: str, last: int = 1
) -> dict[Any, list[RunScore]]:
    """Scores of ``algo``'s runs on ``env_id`` in one or several log folders, grouped by the value of
    ``key``. Each log folder must hold runs of ``algo`` on ``env_id``."""
    # load_env_runs raises PlotError, naming what the folder holds, if it has no such runs.
    runs = [run for logdir in as_folders(logdirs) for run in load_env_runs(logdir, env_id, [algo])[algo]]
    points: dict[Any, list[RunScore]] = {}
    for run in runs:
        config = load_config(run.path)
        value = hyperparameter_value(config.get("hyperparams") or {}, key)
        if value is MISSING:
            value = KNOWN_DEFAULTS.get(canonical_key(key), MISSING)
        if value is MISSING:
            raise PlotError(f"{run.path / 'config.yml'} does not set {key!r} and its default is not known here.")
        points.setdefault(value, []).append(run_score(run, config, last))
    return points


def reference_scores(
    logdirs: str | Path | Sequence[str | Path], env_id: str, references: Sequence[str], last: int = 1
) -> dict[str, list[RunScore]]:
    """Scores of each reference algorithm's runs on ``env_id`` over the log folders. A reference without
    runs there is left out with a warning that says so."""
    scores: dict[str, list[RunScore]] = {}
    for logdir in as_folders(logdirs):
        runs = load_env_runs(logdir, env_id)
        for algo in references:
            scores.setdefault(algo, []).extend(
                run_score(run, load_config(run.path), last) for run in runs.get(algo, [])
            )
    missing = [algo for algo in references if not scores.get(algo)]
    if missing:
        folders = ", ".join(map(str, as_folders(logdirs)))
        warnings.warn(
            f"No runs of {env_id} for the reference(s) {', '.join(missing)} in {folders}; they are not drawn.",
            stacklevel=2,
        )
    return {algo: values for algo, values in scores.items() if values}


def mean_and_std(scores: Sequence[RunScore]) -> tuple[float, float]:
    """Mean and (population) standard deviation of the runs' scores, as the figure and the table show them."""
    values = [run.score for run in scores]
    return float(np.mean(values)), float(np.std(values))


def ablation_scores(
    logdirs: str | Path | Sequence[str | Path],
    env_id: str,
    key: str,
    algo: str = "rbf_pearl",
    last: int = 1,
    references: Sequence[str] = DEFAULT_REFERENCES,
) -> tuple[dict[Any, list[RunScore]], dict[str, list[RunScore]]]:
    """The ablated algorithm's run scores by value of ``key``, and the reference algorithms' run scores."""
    algo, references = canonical_name(algo), [canonical_name(name) for name in references]
    unknown = [name for name in (algo, *references) if name not in ALGOS]
    if unknown:
        raise PlotError(f"Unknown algorithm(s) {', '.join(unknown)}; allowed: {', '.join(ALGOS)}.")
    if algo in references:
        raise PlotError(f"{algo} is the ablated algorithm; it cannot also be a reference line.")
    return ablation_points(logdirs, env_id, key, algo, last), reference_scores(logdirs, env_id, references, last)


def ablation_table(
    points: Mapping[Any, Sequence[RunScore]], levels: Mapping[str, Sequence[RunScore]], key: str, algo: str
) -> str:
    """The figure's points in Markdown: one row per value of ``key`` (then per reference) with each seed's
    score and the mean ± std over seeds."""
    rows = [f"| {algo_name(algo)}: {canonical_key(key)} | runs | score per seed | mean ± std |", "|---|---|---|---|"]

    def row(label: str, scores: Sequence[RunScore]) -> str:
        ordered = sorted(scores, key=lambda run: (run.seed is None, run.seed or 0))
        per_seed = ", ".join(f"{'?' if run.seed is None else run.seed}: {run.score:.2f}" for run in ordered)
        mean, std = mean_and_std(scores)
        return f"| {label} | {len(scores)} | {per_seed} | {mean:.1f} ± {std:.1f} |"

    rows += [row(str(value), points[value]) for value in sorted(points)]
    rows += [row(f"{algo_name(reference)} (reference)", scores) for reference, scores in levels.items()]
    return "\n".join(rows)


def draw_ablation(
    points: Mapping[Any, Sequence[RunScore]],
    levels: Mapping[str, Sequence[RunScore]],
    env_id: str,
    key: str,
    algo: str,
    last: int,
) -> Figure:
    """Score (mean and std over seeds) against the values of ``key``, with each reference's mean as a dashed
    level and a band of one std over its seeds."""
    values = sorted(points)
    summaries = [mean_and_std(points[value]) for value in values]
    means = np.array([mean for mean, _ in summaries])
    stds = np.array([std for _, std in summaries])
    figure = Figure(figsize=(5.8, 4.0), layout="constrained")
    axis = figure.add_subplot()
    positions = values if all(isinstance(value, int | float) for value in values) else list(range(len(values)))
    axis.errorbar(positions, means, yerr=stds, marker="o", capsize=4, color=algo_colour(algo), label=algo_name(algo))
    for position, value, mean in zip(positions, values, means, strict=True):
        axis.annotate(f"n={len(points[value])}", (position, mean), textcoords="offset points", xytext=(6, 6))
    for reference, scores in levels.items():
        mean, std = mean_and_std(scores)
        colour = algo_colour(reference)
        axis.axhline(mean, linestyle="--", color=colour, label=f"{algo_name(reference)} (n={len(scores)})")
        axis.axhspan(mean - std, mean + std, color=colour, alpha=0.12, linewidth=0)
    if positions is not values:
        axis.set_xticks(positions, [str(value) for value in values])
    score = "final meta-test return" if last == 1 else f"meta-test return, mean of the last {last}"
    axis.set(
        xlabel=KEY_LABELS.get(canonical_key(key), key), ylabel=score, title=f"{env_name(env_id)}: {algo_name(algo)}"
    )
    axis.legend(fontsize="small")
    return figure


def ablation_figure(
    logdirs: str | Path | Sequence[str | Path],
    env_id: str,
    key: str,
    algo: str = "rbf_pearl",
    last: int = 1,
    references: Sequence[str] = DEFAULT_REFERENCES,
) -> Figure:
    """Score (mean and std over seeds) against the values of ``key``, over the runs of one or several log
    folders, with the reference algorithms' levels as horizontal lines."""
    points, levels = ablation_scores(logdirs, env_id, key, algo, last, references)
    return draw_ablation(points, levels, env_id, key, algo, last)
