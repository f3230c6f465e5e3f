"""The posterior-collapse figure: KL to the prior and posterior variance per latent dimension, from ``progress.csv``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sb3_pearl_zoo.plots.runs import PlotError, read_progress, require_folder, run_label


def latent_series(progress: dict[str, np.ndarray], prefix: str, path: Path) -> list[np.ndarray]:
    """The columns ``<prefix>0``, ``<prefix>1``, ... of a progress log, in dimension order."""
    dims = sorted(
        int(key[len(prefix) :]) for key in progress if key.startswith(prefix) and key[len(prefix) :].isdigit()
    )
    if not dims:
        raise PlotError(
            f"{path} has no {prefix}<j> columns: only PEARL runs log the KL and variance per latent dimension."
        )
    return [progress[f"{prefix}{dim}"] for dim in dims]


def draw_latent_series(axis: Axes, steps: np.ndarray, series: Sequence[np.ndarray]) -> None:
    """One line per latent dimension, over the rows where both the step and the value were logged."""
    for dim, values in enumerate(series):
        logged = np.isfinite(steps) & np.isfinite(values)
        axis.plot(steps[logged], values[logged], label=f"dim {dim}")


def collapse_figure(run_dirs: Sequence[str | Path]) -> Figure:
    """Per-latent-dimension KL to the prior (top) and posterior variance (bottom) over meta-training.

    One panel column per run: a collapsed dimension has KL near 0 and variance near 1 (the prior's);
    seeds collapse at different times, so they are shown side by side rather than averaged.
    """
    if not run_dirs:
        raise PlotError("Give at least one run folder.")
    figure = Figure(figsize=(4.2 * len(run_dirs), 5.6), layout="constrained")
    axes = figure.subplots(2, len(run_dirs), sharex="col", squeeze=False)
    for column, run_dir in enumerate(map(Path, run_dirs)):
        require_folder(run_dir, "a run folder with progress.csv")
        path = run_dir / "progress.csv"
        progress = read_progress(path)
        if "time/total_timesteps" not in progress:
            raise PlotError(f"{path} has no time/total_timesteps column; is it SB3's CSV log?")
        steps = progress["time/total_timesteps"]
        kl_axis, variance_axis = axes[0, column], axes[1, column]
        draw_latent_series(kl_axis, steps, latent_series(progress, "train/kl_dim_", path))
        draw_latent_series(variance_axis, steps, latent_series(progress, "train/posterior_var_dim_", path))
        kl_axis.set(title=run_label(run_dir), ylabel="KL(q(z_j | c) || N(0, 1))")
        variance_axis.set(xlabel="meta-training environment steps", ylabel="posterior variance", yscale="log")
        kl_axis.legend(loc="best")
    return figure
