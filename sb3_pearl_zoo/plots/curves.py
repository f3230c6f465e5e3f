"""The meta-training curves figure and the per-task SAC figure.

Conventions: a run's curve is the mean over meta-test tasks (and episodes) of each evaluation; seeds are
aligned on the timesteps that all of an algorithm's runs evaluated (runs of different lengths are cut to
the shared ones, nothing is interpolated); std is over seeds with numpy's default ``ddof=0``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sb3_pearl_zoo.plots.runs import (
    LEVEL_ALGOS,
    PEARL_ALGOS,
    PER_TASK_ALGOS,
    Evaluations,
    PlotError,
    algo_colour,
    algo_name,
    check_cells,
    describe_available,
    env_name,
    explore_steps,
    load_config,
    load_env_runs,
)


def seed_statistics(runs: Sequence[Evaluations]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(timesteps, mean, std)`` over seeds, on the timesteps that every run evaluated.

    Seeds of one configuration evaluate at the same steps; a run that stopped early cuts the others to
    its steps, so every plotted point averages all seeds.
    """
    shared = functools.reduce(np.intersect1d, [run.timesteps for run in runs])
    if len(shared) == 0:
        ranges = ", ".join(f"{run.path.name}: {run.timesteps[0]}..{run.timesteps[-1]}" for run in runs)
        raise PlotError(
            f"The {runs[0].algo} runs share no evaluation timestep ({ranges}); were they run with the same settings?"
        )
    curves = np.stack([run.returns[np.searchsorted(run.timesteps, shared)] for run in runs])
    return shared, curves.mean(axis=0), curves.std(axis=0)


def level_statistics(runs: Sequence[Evaluations]) -> tuple[float, float]:
    """Mean and std over seeds of the final return: the level that a baseline or a final model reaches."""
    finals = np.array([run.final_return for run in runs])
    return float(finals.mean()), float(finals.std())


def draw_curve(axis: Axes, algo: str, label: str, runs: Sequence[Evaluations], linestyle: str = "-") -> None:
    """One algorithm's mean over seeds as a line, with a +- std band."""
    timesteps, mean, std = seed_statistics(runs)
    colour = algo_colour(algo)
    marker = "o" if len(timesteps) == 1 else None  # a single evaluation would be an invisible line
    axis.plot(timesteps, mean, color=colour, marker=marker, linestyle=linestyle, label=f"{label} (n={len(runs)})")
    axis.fill_between(timesteps, mean - std, mean + std, color=colour, alpha=0.2, linewidth=0)


def draw_level(axis: Axes, algo: str, label: str, runs: Sequence[Evaluations]) -> None:
    """A horizontal dashed line at the mean final return over seeds, with a +- std band."""
    mean, std = level_statistics(runs)
    colour = algo_colour(algo)
    axis.axhline(mean, color=colour, linestyle="--", label=f"{label} (n={len(runs)})")
    axis.axhspan(mean - std, mean + std, color=colour, alpha=0.1, linewidth=0)


def curves_figure(
    logdir: str | Path,
    env_id: str,
    algos: Sequence[str] | None = None,
    posterior: str | None = None,
    allow_mixed: bool = False,
    score: str = "return",
) -> Figure:
    """Meta-test return (or, with ``score="success"``, success rate) vs meta-training environment steps, one
    line per algorithm, SAC-200 as a level.

    The paper's main result figure: each line is the mean over seeds (band: std) of the mean return over
    the meta-test tasks. ``sac`` (per-task SAC, another x axis) is left out; see :func:`sac_figure`. Runs
    that are not seeds of one experiment are refused unless ``allow_mixed`` (see
    :func:`~sb3_pearl_zoo.plots.runs.check_cells`).
    """
    runs = load_env_runs(logdir, env_id, algos, posterior, score)
    check_cells(runs, env_id, allow_mixed)
    runs = {algo: algo_runs for algo, algo_runs in runs.items() if algo not in PER_TASK_ALGOS}
    if not runs:
        raise PlotError(f"{logdir} has only per-task SAC runs of {env_id}; use the 'sac' subcommand for them.")
    figure = Figure(figsize=(6.4, 4.2), layout="constrained")
    axis = figure.add_subplot()
    for algo, algo_runs in runs.items():
        draw = draw_level if algo in LEVEL_ALGOS else draw_curve
        draw(axis, algo, algo_name(algo), algo_runs)
    axis.set(
        title=env_name(env_id),
        xlabel="meta-training environment steps",
        ylabel=f"meta-test {'success rate' if score == 'success' else 'return'}",
    )
    axis.legend(loc="best")
    return figure


def sac_figure(logdir: str | Path, env_id: str) -> Figure:
    """SAC trained from scratch on each test task vs the PEARL variants after their few adaptation steps.

    The SAC curve is the mean over seeds (band: std) of the mean return over the test tasks after each
    number of environment steps on a task; the PEARL variants' final meta-test returns are level lines
    labelled with their exploration budget, e.g. "RBF-PEARL (200 steps)".
    """
    runs = load_env_runs(logdir, env_id)
    if "sac" not in runs:
        raise PlotError(f"No per-task SAC runs (folder sac/) of {env_id} in {logdir}. {describe_available(logdir)}")
    figure = Figure(figsize=(6.4, 4.2), layout="constrained")
    axis = figure.add_subplot()
    draw_curve(axis, "sac", algo_name("sac"), runs["sac"])
    for algo in (algo for algo in PEARL_ALGOS if algo in runs):
        label = f"{algo_name(algo)} ({explore_steps(runs[algo][0].path)} steps)"
        draw_level(axis, algo, label, runs[algo])
    axis.set(title=env_name(env_id), xlabel="environment steps on each test task", ylabel="test-task return")
    axis.legend(loc="best")
    return figure


def encoder_source_algo(run: Evaluations) -> str | None:
    """The algorithm of the run whose frozen encoder ``run`` trained on (None: its own encoder)."""
    source = load_config(run.path).get("frozen_encoder")
    if source is None:
        return None
    source_dir = Path(source).parent
    if not (source_dir / "config.yml").is_file():
        raise PlotError(f"{run.path}: the source of its frozen encoder, {source_dir}, has no config.yml any more.")
    return str(load_config(source_dir)["algo"])


def frozen_encoder_figure(logdirs: str | Path | Sequence[str | Path], env_id: str) -> Figure:
    """The paper's encoder analysis: runs on a frozen encoder (dashed) next to ordinary runs (solid).

    A run made with ``train.py --frozen-encoder SOURCE`` trains fresh actor and critics on SOURCE's
    encoder; its curve is labelled by SOURCE's algorithm ("on RBF-PEARL's encoder") and drawn in that
    algorithm's colour, so that encoders from PEARL and RBF-PEARL compare on the same policy learner.
    The runs may come from several log folders (keep frozen-encoder runs in their own, so that the main
    curves and table do not average them with ordinary runs).
    """
    folders = [logdirs] if isinstance(logdirs, str | Path) else list(logdirs)
    groups: dict[tuple[str, str | None], list[Evaluations]] = {}
    for logdir in folders:
        for algo, algo_runs in load_env_runs(logdir, env_id).items():
            for run in algo_runs if algo in PEARL_ALGOS else []:
                groups.setdefault((algo, encoder_source_algo(run)), []).append(run)
    if not any(source is not None for _, source in groups):
        raise PlotError(f"No PEARL run of {env_id} in {folders} was trained on a frozen encoder (--frozen-encoder).")
    figure = Figure(figsize=(6.4, 4.2), layout="constrained")
    axis = figure.add_subplot()
    for (algo, source), group in groups.items():
        if source is None:
            draw_curve(axis, algo, algo_name(algo), group)
        else:
            label = f"{algo_name(algo)} on {algo_name(source)}'s frozen encoder"
            draw_curve(axis, source, label, group, linestyle="--")
    axis.set(
        title=env_name(env_id),
        xlabel="meta-training environment steps",
        ylabel="meta-test return",
    )
    axis.legend(loc="best")
    return figure
