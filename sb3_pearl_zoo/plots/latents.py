"""Figures of a trained PEARL run's task representations: the adapted z of each task, and the RBF units.

Tasks are coloured by their type (:func:`task_colours`), so that a figure shows whether z separates task
types. Both figures load the run's ``model.zip`` and adapt to each task with the run's meta-test protocol.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sb3_pearl_zoo.plots.runs import DEFAULT_EXPLORE_STEPS, PlotError, load_run_model, run_label

if TYPE_CHECKING:
    import gymnasium as gym

    from sb3_pearl.pearl.pearl import PEARL

TASK_SETS = ("train", "test")


@dataclass(frozen=True)
class TaskColours:
    """How the tasks of a figure are coloured.

    :param values: one number per task: a category index if ``categories`` is given, else a continuous value.
    :param categories: the category names (legend labels), or None for a continuous colour scale.
    :param title: what the colour shows, for the legend or the colour bar.
    """

    values: np.ndarray
    categories: tuple[str, ...] | None
    title: str


def racer_marker(task: dict[str, Any]) -> int:
    """The racer marker with the largest preferred distance mu among its used bumps."""
    mu = np.asarray(task["mu"], dtype=np.float64)
    used = np.arange(mu.shape[1]) < np.asarray(task["n_components"]).reshape(-1, 1)
    return int(np.where(used, mu, -np.inf).max(axis=1).argmax())


def task_colours(tasks: Sequence[Any], env: gym.Env) -> TaskColours:
    """Colour meta-RL tasks by their type, so that a plot of z shows whether z separates task types.

    - weight tasks (gaze, social navigation; the env has ``task_components``): the dominant reward weight,
      labelled with the component's name, as in the paper;
    - racer tasks (dicts with ``mu``): the marker with the largest preferred distance;
    - 2-D goal vectors (point robot): the goal's angle, on a cyclic colour scale;
    - anything else (e.g. the random-MLP tasks of non-linear gaze): the task's index.
    """
    components = getattr(env.unwrapped, "task_components", None)
    if tasks and components is not None and all(np.shape(task) == (len(components),) for task in tasks):
        return TaskColours(np.array([np.argmax(task) for task in tasks]), tuple(components), "dominant reward weight")
    if tasks and all(isinstance(task, dict) and {"mu", "n_components"} <= set(task) for task in tasks):
        n_markers = np.shape(tasks[0]["mu"])[0]
        names = tuple(f"marker {marker}" for marker in range(n_markers))
        return TaskColours(np.array([racer_marker(task) for task in tasks]), names, "farthest preferred marker")
    if tasks and all(not isinstance(task, dict) and np.shape(task) == (2,) for task in tasks):
        goals = np.asarray(tasks, dtype=np.float64)
        return TaskColours(np.arctan2(goals[:, 1], goals[:, 0]), None, "goal angle (rad)")
    return TaskColours(np.arange(len(tasks), dtype=np.float64), None, "task index")


def scatter_tasks(
    figure: Figure, axis: Axes, x: np.ndarray, y: np.ndarray, colours: TaskColours, **kwargs: Any
) -> None:
    """One marker per task at (x, y): a legend entry per category, or a colour bar for continuous values."""
    if colours.categories is None:
        cmap = "twilight" if colours.title.startswith("goal angle") else "viridis"
        points = axis.scatter(x, y, c=colours.values, cmap=cmap, **kwargs)
        figure.colorbar(points, ax=axis, label=colours.title)
        return
    palette = matplotlib.colormaps["tab10"]
    for index, name in enumerate(colours.categories):
        chosen = colours.values == index
        if np.any(chosen):
            axis.scatter(x[chosen], y[chosen], color=palette(index % palette.N), label=name, **kwargs)
    axis.legend(title=colours.title, loc="best")


def adapted_latents(
    model: PEARL, env: gym.Env, tasks: Sequence[Any], config: dict[str, Any], seed: int = 0
) -> np.ndarray:
    """The adapted z ``[tasks, latent_dim]`` of each task, with the run's meta-test protocol.

    Exploration steps and posterior estimate come from the config's ``eval`` section; task ``i`` is
    explored with seed ``seed + i`` (as in :func:`sb3_pearl.evaluate_meta`), so figures are reproducible.
    """
    settings = config.get("eval") or {}
    n_steps = int(settings.get("n_explore_steps", DEFAULT_EXPLORE_STEPS))
    posterior = str(settings.get("posterior", "mean"))
    latents = []
    for index, task in enumerate(tasks):
        env.unwrapped.set_task(task)
        latents.append(model.adapt(env, n_steps=n_steps, posterior=posterior, seed=seed + index))
    return np.stack(latents)


def select_tasks(model: PEARL, task_set: str) -> list[Any]:
    """The model's training or test tasks (``task_set`` "train" or "test")."""
    if task_set not in TASK_SETS:
        raise PlotError(f"Unknown task set {task_set!r}; allowed: {', '.join(TASK_SETS)}.")
    return list(model.train_tasks if task_set == "train" else model.test_tasks)


def check_dims(dims: Sequence[int], latent_dim: int) -> None:
    """A :class:`PlotError` unless every dimension index is one of the model's latent dimensions."""
    bad = [dim for dim in dims if not 0 <= dim < latent_dim]
    if bad:
        raise PlotError(f"Latent dimension(s) {bad} do not exist: the model's z has dimensions 0..{latent_dim - 1}.")


def latents_figure(run_dir: str | Path, dims: Sequence[int] = (0, 1), task_set: str = "train", seed: int = 0) -> Figure:
    """The adapted z of each task in two latent dimensions, coloured by task type (:func:`task_colours`).

    Shows whether the encoder separates task types and which dimensions carry information (a collapsed
    dimension puts every task at the same value). For a one-dimensional z, z is drawn against the task index.
    """
    model, env, config = load_run_model(run_dir)
    tasks = select_tasks(model, task_set)
    dims = list(dims)[:1] if model.latent_dim == 1 else list(dims)
    if model.latent_dim > 1 and (len(dims) != 2 or dims[0] == dims[1]):
        raise PlotError(f"Give two different latent dimensions to plot, got {dims}.")
    check_dims(dims, model.latent_dim)
    latents = adapted_latents(model, env, tasks, config, seed)
    colours = task_colours(tasks, env)
    figure = Figure(figsize=(5.6, 4.6), layout="constrained")
    axis = figure.add_subplot()
    if model.latent_dim == 1:
        scatter_tasks(figure, axis, np.arange(len(tasks)), latents[:, 0], colours)
        axis.set(xlabel="task index", ylabel="z (dim 0)")
    else:
        scatter_tasks(figure, axis, latents[:, dims[0]], latents[:, dims[1]], colours)
        axis.set(xlabel=f"z (dim {dims[0]})", ylabel=f"z (dim {dims[1]})")
    axis.set_title(f"{run_label(Path(run_dir))}: {task_set} tasks")
    return figure


def rbf_parameters(model: PEARL, run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(centres, scales)`` ``[latent_dim, k]`` of the actor's RBF layer; a clear error if it has none."""
    from sb3_pearl.pearl.latent_transforms import RBFTransform

    transform = model.actor.transform
    if not isinstance(transform, RBFTransform):
        raise PlotError(
            f"The actor of {run_dir} uses {type(transform).__name__} as latent transform, not the RBF layer: the "
            "rbf plot needs an RBF-PEARL run (RBFContextPolicy, algo rbf_pearl or rbf_pearl_fp)."
        )
    return transform.centres.detach().cpu().numpy(), transform.scales.detach().cpu().numpy()


def rbf_figure(run_dir: str | Path, dim: int = 0, task_set: str = "train", seed: int = 0) -> Figure:
    """The k Gaussians ``exp(-delta (z_j - c)^2)`` of latent dimension ``dim`` with the tasks' z_j beneath.

    The paper's figure of how each RBF unit specialises on a task type: the tasks' adapted z_j are
    markers just below the curves, coloured by task type (:func:`task_colours`).
    """
    model, env, config = load_run_model(run_dir)
    centres, scales = rbf_parameters(model, run_dir)
    check_dims([dim], model.latent_dim)
    tasks = select_tasks(model, task_set)
    task_z = adapted_latents(model, env, tasks, config, seed)[:, dim]
    width = 1.0 / math.sqrt(2.0 * float(np.median(scales[dim])))  # the Gaussians' standard deviation
    low = min(centres[dim].min(), task_z.min()) - 2 * width
    high = max(centres[dim].max(), task_z.max()) + 2 * width
    grid = np.linspace(low, high, 400)
    figure = Figure(figsize=(6.4, 4.0), layout="constrained")
    axis = figure.add_subplot()
    for centre, scale in zip(centres[dim], scales[dim], strict=True):
        axis.plot(grid, np.exp(-scale * (grid - centre) ** 2), color="0.35", linewidth=1)
    scatter_tasks(figure, axis, task_z, np.full_like(task_z, -0.06), task_colours(tasks, env), marker="|", s=200)
    axis.set(
        xlabel=f"z (dim {dim})",
        ylabel="RBF unit activation",
        ylim=(-0.12, 1.05),
        title=f"{run_label(Path(run_dir))}: RBF units of dim {dim}, {task_set} tasks",
    )
    return figure
