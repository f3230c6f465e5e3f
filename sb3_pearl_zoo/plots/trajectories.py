"""The paper's behaviour figure: an adapted policy's social-navigation episodes for chosen reward weights.

For each weight vector (a task of ``SocialRL/SocialNavigation-v0``: weights of goal, collision, social,
approach, velocity) the run's final model adapts with the run's meta-test protocol, then one
deterministic episode runs from the same start state. The panel draws the room, the humans' paths (grey)
and the robot's path coloured by time step, with the robot's goals as stars. The positions come from the
env's ``scene()`` at every step, so the figure is the same for the raw and the scaled observation.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from sb3_pearl_zoo.plots.runs import DEFAULT_EXPLORE_STEPS, PlotError, load_run_model, run_label

SOCIAL_NAVIGATION = "SocialRL/SocialNavigation-v0"
# The paper's four weight combinations over (goal, collision, social, approach, velocity).
PAPER_WEIGHTS = {
    "goal": (1.0, 0.0, 0.0, 0.0, 0.0),
    "goal 0.9 + velocity 0.1": (0.9, 0.0, 0.0, 0.0, 0.1),
    "goal 0.75 + approach 0.25": (0.75, 0.0, 0.0, 0.25, 0.0),
    "goal 0.75 + social 0.25": (0.75, 0.0, 0.25, 0.0, 0.0),
}


def adapted_episode(
    model, env, weights: Sequence[float], n_explore_steps: int, posterior: str, seed: int
) -> tuple[dict[str, np.ndarray], float]:
    """The scene at every step of one deterministic episode after adapting to ``weights``, and its return.

    Returns ``{"robot": [steps + 1, 2], "humans": [steps + 1, n_humans, 2], "goal": [steps + 1, 2]}`` (m).
    """
    env.unwrapped.set_task(np.asarray(weights, dtype=np.float64))
    model.adapt(env, n_steps=n_explore_steps, posterior=posterior, seed=seed)
    observation, _ = env.reset(seed=seed)
    scenes, total, done = [env.unwrapped.scene()], 0.0, False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, _ = env.step(action)
        scenes.append(env.unwrapped.scene())
        total += float(reward)
        done = terminated or truncated
    return {key: np.stack([scene[key] for scene in scenes]) for key in scenes[0]}, total


def draw_episode(figure: Figure, axis, scenes: dict[str, np.ndarray], room: np.ndarray, title: str) -> None:
    """Room, humans' paths, the robot's path coloured by time step and the goals on one panel."""
    axis.add_patch(Rectangle((0, 0), room[0], room[1], fill=False, edgecolor="black"))
    for human in range(scenes["humans"].shape[1]):
        path = scenes["humans"][:, human]
        axis.plot(path[:, 0], path[:, 1], color="0.6", linewidth=0.8)
        axis.plot(*path[0], marker="o", color="0.6", markersize=3)
    robot = scenes["robot"]
    steps = np.arange(len(robot))
    points = axis.scatter(robot[:, 0], robot[:, 1], c=steps, cmap="viridis", s=4, zorder=3)
    goals = np.unique(scenes["goal"], axis=0)
    axis.scatter(goals[:, 0], goals[:, 1], marker="*", s=80, color="tab:red", zorder=4, label="robot goals")
    axis.set(xlim=(0, room[0]), ylim=(0, room[1]), aspect="equal", title=title, xlabel="x (m)", ylabel="y (m)")
    figure.colorbar(points, ax=axis, label="time step", shrink=0.8)


def trajectories_figure(
    run_dir: str | Path, weights: dict[str, Sequence[float]] | None = None, seed: int = 0
) -> Figure:
    """The behaviour figure of a social-navigation PEARL run: one panel per weight vector.

    :param run_dir: a finished PEARL run on ``SocialRL/SocialNavigation-v0``.
    :param weights: panel title -> weights of (goal, collision, social, approach, velocity); default the
        paper's four combinations (:data:`PAPER_WEIGHTS`).
    :param seed: seed of the adaptation and of the episode's start state (the same for every panel).
    """
    model, env, config = load_run_model(run_dir)
    if config["env_id"] != SOCIAL_NAVIGATION:
        raise PlotError(f"trajectories draws {SOCIAL_NAVIGATION} runs; {run_dir} is a {config['env_id']} run.")
    weights = PAPER_WEIGHTS if weights is None else weights
    settings = config.get("eval") or {}
    n_explore_steps = int(settings.get("n_explore_steps", DEFAULT_EXPLORE_STEPS))
    posterior = str(settings.get("posterior", "mean"))
    room = np.asarray(env.unwrapped.room_size, dtype=float)
    columns = 2 if len(weights) > 1 else 1
    rows = -(-len(weights) // columns)
    figure = Figure(figsize=(6.2 * columns, 4.0 * rows), layout="constrained")
    axes = figure.subplots(rows, columns, squeeze=False).ravel()
    for axis, (title, vector) in zip(axes, weights.items(), strict=False):
        if len(vector) != len(env.unwrapped.task_components):
            raise PlotError(
                f"Weights {title!r} have {len(vector)} entries; the task weights {env.unwrapped.task_components}."
            )
        scenes, total = adapted_episode(model, env, vector, n_explore_steps, posterior, seed)
        draw_episode(figure, axis, scenes, room, f"{title} (return {total:.1f})")
    for axis in axes[len(weights) :]:
        axis.set_visible(False)
    figure.suptitle(f"{run_label(Path(run_dir))}: adapted behaviour, seed {seed}")
    return figure
