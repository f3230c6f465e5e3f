"""The paper's figures and final-performance table, drawn from ``train.py``'s run folders.

A log folder holds one folder per algorithm and one per run below it::

    LOGDIR/<algo>/<env id with "/" replaced by "-">_<n>/
        config.yml         algo, env_id, seed, scale, env_kwargs, hyperparams, eval (n_explore_steps, posterior)
        evaluations.npz    timesteps [E], results [E, tasks * episodes], task_returns [E, tasks, episodes], ...
        progress.csv       SB3's CSV log (train/kl_dim_j, train/posterior_var_dim_j per latent dimension j)
        model.zip          PEARL runs: the trained model

Subcommands (``python -m sb3_pearl.plots SUBCOMMAND --help``):

- ``curves``: meta-test return vs meta-training environment steps, mean and std over seeds, one line per
  algorithm; SAC-200 is a level line (``sac``, the per-task SAC learning curves, belongs to ``sac``).
- ``sac``: per-task SAC return vs environment steps on each task, with the final returns of the PEARL
  variants as level lines ("<algo> (200 steps)"): SAC needs far more steps.
- ``table``: the final-performance table in Markdown, in the paper's layout (rows PEARL, Vanilla PEARL,
  RBF-PEARL, RBF-PEARL-fp, SAC-200, SAC, MAML, RL2; one column per environment), with mean +- std over
  seeds and rliable's interquartile mean with a 95 % stratified-bootstrap confidence interval.
- ``collapse``: per-latent-dimension KL (top) and posterior variance (bottom) over meta-training, one
  panel column per run (seeds collapse at different times, so they are not averaged).
- ``latents``: the adapted z of the training (or test) tasks, coloured by each task's type (see
  :func:`task_colours`).
- ``rbf``: the RBF Gaussians of one latent dimension of the actor with the tasks' z on them.

Conventions: a run's curve is the mean over meta-test tasks (and episodes) of each evaluation; seeds are
aligned on the timesteps that all of an algorithm's runs evaluated (runs of different lengths are cut to
the shared ones, nothing is interpolated); std is over seeds with numpy's default ``ddof=0``. Figures are
:class:`matplotlib.figure.Figure` objects built without pyplot, so importing this module changes no
backend and saving needs no display.
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import re
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
import yaml
from matplotlib.axes import Axes
from matplotlib.figure import Figure

if TYPE_CHECKING:
    import gymnasium as gym

    from sb3_pearl.pearl.pearl import PEARL

# Display names in the paper's row order; algorithm folders not listed here come after them, by name.
ALGO_NAMES = {
    "pearl": "PEARL",
    "vanilla_pearl": "Vanilla PEARL",
    "rbf_pearl": "RBF-PEARL",
    "rbf_pearl_fp": "RBF-PEARL-fp",
    "sac200": "SAC-200",
    "sac": "SAC",
    "maml_ppo": "MAML",
    "rl2": "RL2",
}
PEARL_ALGOS = ("pearl", "vanilla_pearl", "rbf_pearl", "rbf_pearl_fp")
LEVEL_ALGOS = ("sac200",)  # evaluated once after 200 steps per task: a level, not a curve
PER_TASK_ALGOS = ("sac",)  # x axis is steps on each test task, not meta-training steps
# Display names in the paper's column order; unknown env ids are shown as they are, after these.
ENV_NAMES = {
    "SocialRL/GazeControl-v0": "Lin. Gaze",
    "SocialRL/GazeControlNonLinear-v0": "Non-Lin. Gaze",
    "SocialRL/SocialNavigation-v0": "Social Nav.",
    "SocialRL/Racer-v0": "Racer",
    "SocialRL/PointRobot-v0": "Point robot",
}
TASK_SETS = ("train", "test")
DEFAULT_BOOTSTRAP_REPS = 2000
DEFAULT_EXPLORE_STEPS = 200  # the paper's adaptation budget, if a run's config does not say
RUN_FOLDER = re.compile(r"^(?P<slug>.+)_(?P<index>\d+)$")


class PlotError(ValueError):
    """Bad input to a plot: a missing folder or file, no runs for an env, a run of the wrong kind."""


# -- names and colours --------------------------------------------------------------------------------


def env_slug(env_id: str) -> str:
    """The folder-name form of an env id, as train.py writes it ("/" becomes "-")."""
    return env_id.replace("/", "-")


def algo_name(algo: str) -> str:
    """The paper's display name of an algorithm folder (the folder name itself if unknown)."""
    return ALGO_NAMES.get(algo, algo)


def env_name(env_id: str) -> str:
    """The paper's display name of an env id (the id itself if unknown)."""
    return ENV_NAMES.get(env_id, env_id)


def sort_algos(algos: Sequence[str]) -> list[str]:
    """Algorithm folders in the paper's row order, unknown ones after them by name."""
    known = [algo for algo in ALGO_NAMES if algo in algos]
    return known + sorted(set(algos) - set(known))


def sort_envs(env_ids: Sequence[str]) -> list[str]:
    """Env ids in the paper's column order, unknown ones after them by name."""
    known = [env_id for env_id in ENV_NAMES if env_id in env_ids]
    return known + sorted(set(env_ids) - set(known))


def algo_colour(algo: str) -> tuple[float, float, float, float]:
    """A fixed colour per algorithm, so that an algorithm looks the same in every figure."""
    palette = matplotlib.colormaps["tab10"]
    order = list(ALGO_NAMES)
    index = order.index(algo) if algo in order else len(order) + sum(map(ord, algo))
    return palette(index % palette.N)


# -- run folders ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluations:
    """One run's ``evaluations.npz``: the meta-test return at each evaluation.

    :param path: the run folder.
    :param algo: the algorithm folder name.
    :param timesteps: ``[E]`` environment steps at each evaluation, strictly increasing.
    :param returns: ``[E]`` mean return over the evaluated tasks and episodes.
    :param task_returns: ``[E, T]`` mean return per task over its episodes, or None if not recorded.
    """

    path: Path
    algo: str
    timesteps: np.ndarray
    returns: np.ndarray
    task_returns: np.ndarray | None

    @property
    def final_return(self) -> float:
        """The return of the last evaluation (the end of meta-training, or of the per-task budget)."""
        return float(self.returns[-1])


def require_file(path: Path, what: str) -> Path:
    """``path`` if it is a file, else a :class:`PlotError` that says which file is missing and why it matters."""
    if not path.is_file():
        raise PlotError(f"{path} does not exist: {what}.")
    return path


def require_folder(path: str | Path, what: str) -> Path:
    """``path`` as a Path if it is a folder, else a :class:`PlotError` naming what was expected there."""
    folder = Path(path)
    if not folder.is_dir():
        raise PlotError(f"{folder} is not a folder; expected {what}.")
    return folder


def load_config(run_dir: Path) -> dict[str, Any]:
    """A run's ``config.yml`` (written by train.py) as a dict."""
    path = require_file(run_dir / "config.yml", "every run folder has the config.yml that train.py writes")
    config = yaml.safe_load(path.read_text())
    if not isinstance(config, dict):
        raise PlotError(f"{path} holds {type(config).__name__}, not a mapping of run settings.")
    return config


def load_evaluations(run_dir: Path, algo: str) -> Evaluations:
    """Read a run's ``evaluations.npz``, checking the keys and shapes that the plots rely on."""
    path = require_file(run_dir / "evaluations.npz", "the run has no evaluations (still running, or not a run?)")
    with np.load(path) as data:
        missing = {"timesteps", "results"} - set(data.files)
        if missing:
            raise PlotError(f"{path} lacks {sorted(missing)}; it has {sorted(data.files)}.")
        timesteps = np.asarray(data["timesteps"]).reshape(-1)
        results = np.asarray(data["results"], dtype=np.float64)
        task_returns = np.asarray(data["task_returns"], dtype=np.float64) if "task_returns" in data.files else None
    if results.ndim != 2 or len(results) != len(timesteps) or len(timesteps) == 0:
        raise PlotError(
            f"{path}: 'results' must have shape [evaluations, tasks * episodes] with one row per timestep "
            f"({len(timesteps)}), got {results.shape}."
        )
    if np.any(np.diff(timesteps) <= 0):
        raise PlotError(f"{path}: 'timesteps' must be strictly increasing, got {timesteps.tolist()}.")
    if task_returns is not None:
        if task_returns.ndim != 3 or len(task_returns) != len(timesteps):
            raise PlotError(
                f"{path}: 'task_returns' must have shape [evaluations, tasks, episodes], got {task_returns.shape}."
            )
        task_returns = task_returns.mean(axis=2)
    return Evaluations(run_dir, algo, timesteps, results.mean(axis=1), task_returns)


def run_folders(logdir: str | Path) -> dict[tuple[str, str], list[Path]]:
    """All run folders (with config.yml or evaluations.npz) of a log folder, by (algorithm, env slug), by run number."""
    root = require_folder(logdir, "a log folder with one folder per algorithm (LOGDIR/<algo>/<env>_<n>/)")
    runs: dict[tuple[str, str], list[tuple[int, Path]]] = {}
    for algo_dir in sorted(path for path in root.iterdir() if path.is_dir()):
        for run_dir in sorted(path for path in algo_dir.iterdir() if path.is_dir()):
            match = RUN_FOLDER.match(run_dir.name)
            # Only folders that train.py wrote count, not e.g. TensorBoard's <name>_<n> folders.
            if match and ((run_dir / "config.yml").is_file() or (run_dir / "evaluations.npz").is_file()):
                runs.setdefault((algo_dir.name, match["slug"]), []).append((int(match["index"]), run_dir))
    return {key: [path for _, path in sorted(value)] for key, value in runs.items()}


def slug_env_id(slug: str, run_dir: Path) -> str:
    """The env id behind an env slug: a known id, else the run's config.yml ``env_id``, else the slug."""
    for env_id in ENV_NAMES:
        if env_slug(env_id) == slug:
            return env_id
    try:
        return str(load_config(run_dir).get("env_id", slug))
    except (PlotError, yaml.YAMLError):
        return slug


def available_envs(logdir: str | Path) -> dict[str, list[str]]:
    """The env ids with runs in ``logdir``, in the paper's column order, each with its algorithm folders."""
    found: dict[str, list[str]] = {}
    for (algo, slug), paths in run_folders(logdir).items():
        found.setdefault(slug_env_id(slug, paths[0]), []).append(algo)
    return {env_id: sort_algos(found[env_id]) for env_id in sort_envs(list(found))}


def describe_available(logdir: str | Path) -> str:
    """One line naming the envs and algorithms that ``logdir`` has runs of, for error messages."""
    found = available_envs(logdir)
    if not found:
        return f"{logdir} has no run folders at all (expected LOGDIR/<algo>/<env id with '/' as '-'>_<n>/)."
    listed = "; ".join(f"{env_id} ({', '.join(algos)})" for env_id, algos in found.items())
    return f"{logdir} has runs of: {listed}."


def load_env_runs(logdir: str | Path, env_id: str, algos: Sequence[str] | None = None) -> dict[str, list[Evaluations]]:
    """Every run of ``env_id`` in ``logdir`` by algorithm folder, in the paper's order.

    Run folders without ``evaluations.npz`` (a run that has not evaluated yet) are skipped with a warning.

    :param algos: algorithm folders to keep (None: all); each must have runs of the env.
    """
    slug = env_slug(env_id)
    folders = {algo: paths for (algo, run_slug), paths in run_folders(logdir).items() if run_slug == slug}
    if not folders:
        raise PlotError(f"No runs of {env_id} (folders <algo>/{slug}_<n>/) in {logdir}. {describe_available(logdir)}")
    if algos is not None:
        unknown = [algo for algo in algos if algo not in folders]
        if unknown:
            raise PlotError(
                f"No runs of {env_id} for {', '.join(unknown)} in {logdir}; algorithms with runs of it: "
                f"{', '.join(sort_algos(list(folders)))}."
            )
        folders = {algo: folders[algo] for algo in algos}
    runs: dict[str, list[Evaluations]] = {}
    for algo in sort_algos(list(folders)):
        for run_dir in folders[algo]:
            if (run_dir / "evaluations.npz").is_file():
                runs.setdefault(algo, []).append(load_evaluations(run_dir, algo))
            else:
                warnings.warn(f"Skipping {run_dir}: no evaluations.npz yet.", stacklevel=2)
    if not runs:
        raise PlotError(f"No run of {env_id} in {logdir} has an evaluations.npz yet.")
    return runs


# -- curves ---------------------------------------------------------------------------------------------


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


def draw_curve(axis: Axes, algo: str, label: str, runs: Sequence[Evaluations]) -> None:
    """One algorithm's mean over seeds as a line, with a +- std band."""
    timesteps, mean, std = seed_statistics(runs)
    colour = algo_colour(algo)
    marker = "o" if len(timesteps) == 1 else None  # a single evaluation would be an invisible line
    axis.plot(timesteps, mean, color=colour, marker=marker, label=f"{label} (n={len(runs)})")
    axis.fill_between(timesteps, mean - std, mean + std, color=colour, alpha=0.2, linewidth=0)


def draw_level(axis: Axes, algo: str, label: str, runs: Sequence[Evaluations]) -> None:
    """A horizontal dashed line at the mean final return over seeds, with a +- std band."""
    mean, std = level_statistics(runs)
    colour = algo_colour(algo)
    axis.axhline(mean, color=colour, linestyle="--", label=f"{label} (n={len(runs)})")
    axis.axhspan(mean - std, mean + std, color=colour, alpha=0.1, linewidth=0)


def curves_figure(logdir: str | Path, env_id: str, algos: Sequence[str] | None = None) -> Figure:
    """Meta-test return vs meta-training environment steps, one line per algorithm, SAC-200 as a level.

    The paper's main result figure: each line is the mean over seeds (band: std) of the mean return over
    the meta-test tasks. ``sac`` (per-task SAC, another x axis) is left out; see :func:`sac_figure`.
    """
    runs = load_env_runs(logdir, env_id, algos)
    runs = {algo: algo_runs for algo, algo_runs in runs.items() if algo not in PER_TASK_ALGOS}
    if not runs:
        raise PlotError(f"{logdir} has only per-task SAC runs of {env_id}; use the 'sac' subcommand for them.")
    figure = Figure(figsize=(6.4, 4.2), layout="constrained")
    axis = figure.add_subplot()
    for algo, algo_runs in runs.items():
        draw = draw_level if algo in LEVEL_ALGOS else draw_curve
        draw(axis, algo, algo_name(algo), algo_runs)
    axis.set(title=env_name(env_id), xlabel="meta-training environment steps", ylabel="meta-test return")
    axis.legend(loc="best")
    return figure


def explore_steps(run_dir: Path) -> int:
    """The exploration steps of a run's meta-test (config ``eval.n_explore_steps``; the paper's 200 if absent)."""
    if not (run_dir / "config.yml").is_file():
        return DEFAULT_EXPLORE_STEPS
    return int((load_config(run_dir).get("eval") or {}).get("n_explore_steps", DEFAULT_EXPLORE_STEPS))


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


# -- final-performance table ----------------------------------------------------------------------------


def final_scores(runs: Sequence[Evaluations]) -> np.ndarray:
    """The score matrix ``[seeds, tasks]`` of the final evaluation, as rliable expects it."""
    for run in runs:
        if run.task_returns is None:
            raise PlotError(f"{run.path / 'evaluations.npz'} has no 'task_returns' [evaluations, tasks, episodes].")
    n_tasks = {run.path.name: run.task_returns.shape[1] for run in runs}  # type: ignore[union-attr]
    if len(set(n_tasks.values())) != 1:
        raise PlotError(f"The {runs[0].algo} runs evaluated different numbers of tasks: {n_tasks}.")
    return np.stack([run.task_returns[-1] for run in runs])  # type: ignore[index]


def iqm_intervals(
    scores: dict[str, np.ndarray], reps: int = DEFAULT_BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """rliable's interquartile mean of each ``[seeds, tasks]`` matrix with its 95 % bootstrap CI.

    The stratified bootstrap resamples seeds within each task. Returns ``{key: (iqm, low, high)}``.
    """
    try:
        from rliable import library, metrics
    except ImportError as error:  # rliable 1.2 needs arch < 8, which fails to import with pandas >= 3
        raise PlotError(
            f"The table needs rliable, which failed to import ({error}). Install it with `pip install rliable`; "
            "with rliable 1.2 (arch 7) also `pip install 'pandas<3'`."
        ) from error
    with warnings.catch_warnings():
        # rliable passes a RandomState to arch through an argument that arch deprecates; same numbers.
        warnings.simplefilter("ignore", FutureWarning)
        points, intervals = library.get_interval_estimates(
            scores,
            lambda matrix: np.array([metrics.aggregate_iqm(matrix)]),
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
    return {key: (float(points[key][0]), float(intervals[key][0, 0]), float(intervals[key][1, 0])) for key in scores}


def column_decimals(values: Sequence[float]) -> int:
    """Decimals for a column: 0 from |value| 100 on (like the paper), 1 from 10 on, else 2."""
    largest = max(abs(value) for value in values)
    return 0 if largest >= 100 else 1 if largest >= 10 else 2


def format_cell(scores: np.ndarray, iqm: tuple[float, float, float], decimals: int, bold: bool) -> str:
    """``mean ± std (IQM iqm [low, high])`` of a ``[seeds, tasks]`` matrix, the mean bold if it is the best."""
    per_seed = scores.mean(axis=1)
    mean = f"{per_seed.mean():.{decimals}f}"
    iqm_text = ", ".join(f"{value:.{decimals}f}" for value in iqm[1:])
    return f"{f'**{mean}**' if bold else mean} ± {per_seed.std():.{decimals}f} (IQM {iqm[0]:.{decimals}f} [{iqm_text}])"


def table_envs(logdir: str | Path, envs: Sequence[str] | None) -> list[str]:
    """The env ids of the table's columns: the requested ones, or every env with runs, in the paper's order."""
    found = available_envs(logdir)
    if not found:
        raise PlotError(describe_available(logdir))
    return list(found) if envs is None else list(envs)


def column_cells(scores: dict[str, np.ndarray], reps: int, bootstrap_seed: int) -> dict[str, str]:
    """The formatted cells of one environment's column, by algorithm, with the best mean in bold.

    Full SAC is not ranked: it learns every test task from scratch with far more steps than the others.
    """
    intervals = iqm_intervals(scores, reps, bootstrap_seed)
    means = {algo: float(matrix.mean()) for algo, matrix in scores.items()}
    decimals = column_decimals(list(means.values()))
    best = max((mean for algo, mean in means.items() if algo not in PER_TASK_ALGOS), default=math.nan)
    return {
        algo: format_cell(matrix, intervals[algo], decimals, means[algo] == best) for algo, matrix in scores.items()
    }


def seed_note(columns: dict[str, dict[str, np.ndarray]]) -> str:
    """The note on seeds: one number if every cell has as many seeds, else the count of each cell."""
    counts = {(algo, env_id): len(matrix) for env_id, scores in columns.items() for algo, matrix in scores.items()}
    if len(set(counts.values())) == 1:
        return f"Seeds per cell: {next(iter(counts.values()))}."
    cells = [(algo, env_id) for algo in sort_algos([algo for algo, _ in counts]) for env_id in columns]
    listed = ", ".join(f"{algo_name(a)} / {env_name(e)} {counts[a, e]}" for a, e in cells if (a, e) in counts)
    return f"Seeds per cell: {listed}."


def final_table(
    logdir: str | Path,
    envs: Sequence[str] | None = None,
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    bootstrap_seed: int = 0,
) -> str:
    """The paper's final-performance table in Markdown: algorithms as rows, environments as columns.

    A cell is the final meta-test return (mean over the test tasks) as mean ± std over seeds, then
    rliable's IQM over seeds x tasks with its 95 % stratified-bootstrap CI. The best mean of each column
    is bold, as in the paper; an algorithm without runs of an env has "n/a".
    """
    env_ids = table_envs(logdir, envs)
    columns = {
        env_id: {algo: final_scores(runs) for algo, runs in load_env_runs(logdir, env_id).items()} for env_id in env_ids
    }
    cells = {env_id: column_cells(scores, reps, bootstrap_seed) for env_id, scores in columns.items()}
    rows = sort_algos([algo for scores in columns.values() for algo in scores])
    header = ["Algorithm", *(env_name(env_id) for env_id in env_ids)]
    lines = [f"| {' | '.join(header)} |", f"|{'|'.join([':--', *[':-:'] * len(env_ids)])}|"]
    for algo in rows:
        lines.append(f"| {algo_name(algo)} | {' | '.join(cells[env_id].get(algo, 'n/a') for env_id in env_ids)} |")
    lines += [
        "",
        "Final meta-test return (mean over the test tasks) as mean ± std over seeds; IQM: rliable's interquartile "
        f"mean over seeds x tasks with its 95 % stratified-bootstrap confidence interval ({reps} resamples). "
        "Bold: the best mean of a column (full SAC, trained on each task from scratch, is not ranked). "
        + seed_note(columns),
    ]
    return "\n".join(lines)


# -- posterior collapse ---------------------------------------------------------------------------------


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """SB3's ``progress.csv`` as float columns; empty or non-numeric entries (keys not logged in a row) are NaN."""
    with require_file(
        path, "the run's SB3 CSV log (progress.csv) holds the KL and variance per dimension"
    ).open() as file:
        rows = list(csv.DictReader(file))
    if not rows:
        raise PlotError(f"{path} has no logged rows yet.")

    def number(text: str | None) -> float:
        try:
            return float(text) if text else math.nan
        except ValueError:
            return math.nan

    return {key: np.array([number(row.get(key)) for row in rows]) for key in rows[0]}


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


def run_label(run_dir: Path) -> str:
    """``<algo>/<env slug>_<n>``: enough to tell runs apart in a panel title."""
    return f"{run_dir.parent.name}/{run_dir.name}"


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


# -- task representations -------------------------------------------------------------------------------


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


def load_run_model(run_dir: str | Path) -> tuple[PEARL, gym.Env, dict[str, Any]]:
    """A PEARL run's model, a fresh env built like the run's (config env_id and env_kwargs) and its config."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers SocialRL/*-v0)
    from sb3_pearl.pearl.pearl import PEARL

    run = require_folder(run_dir, "a PEARL run folder with config.yml and model.zip")
    config = load_config(run)
    if "env_id" not in config:
        raise PlotError(f"{run / 'config.yml'} has no env_id.")
    model_path = require_file(run / "model.zip", "only PEARL runs save a model, and only once training has ended")
    env = gym.make(config["env_id"], **(config.get("env_kwargs") or {}))
    try:
        model = PEARL.load(model_path, env=env, device="cpu")
    except Exception as error:  # e.g. a SAC model.zip: SB3 fails deep inside with an unrelated message
        raise PlotError(f"{model_path} is not a PEARL model ({error}); latents and rbf need a PEARL run.") from error
    return model, env, config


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
    if model.latent_dim > 1 and len(dims) != 2:
        raise PlotError(f"Give two latent dimensions to plot, got {dims}.")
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
    from sb3_pearl.latent_transforms import RBFTransform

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


# -- command line -----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sb3_pearl.plots`` command line, one subcommand per figure or table."""
    description = (
        "The paper's figures and final-performance table from train.py's run folders (LOGDIR/<algo>/<env>_<n>/)."
    )
    parser = argparse.ArgumentParser(prog="python -m sb3_pearl.plots", description=description)
    commands = parser.add_subparsers(dest="command", required=True)

    def add(name: str, help_text: str, output_required: bool = True) -> argparse.ArgumentParser:
        command = commands.add_parser(name, help=help_text, description=help_text)
        command.add_argument(
            "-o", "--output", required=output_required, help="file to write (a figure: .png, .pdf, .svg)"
        )
        return command

    curves = add("curves", "meta-test return vs meta-training steps, one line per algorithm")
    curves.add_argument("logdir")
    curves.add_argument("--env", required=True, help="env id, e.g. SocialRL/Racer-v0")
    curves.add_argument("--algos", nargs="+", help="algorithm folders to draw (default: all but sac)")
    sac = add("sac", "per-task SAC learning curve vs the PEARL variants' final returns")
    sac.add_argument("logdir")
    sac.add_argument("--env", required=True, help="env id, e.g. SocialRL/Racer-v0")
    table = add("table", "final-performance table in Markdown (printed; also written to -o)", output_required=False)
    table.add_argument("logdir")
    table.add_argument("--envs", nargs="+", help="env ids of the columns (default: every env with runs)")
    table.add_argument("--reps", type=int, default=DEFAULT_BOOTSTRAP_REPS, help="bootstrap resamples of the IQM CI")
    collapse = add("collapse", "per-dimension KL and posterior variance over training, one column per run")
    collapse.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    latents = add("latents", "adapted z of the tasks, coloured by task type")
    latents.add_argument("run_dir", metavar="RUN_DIR")
    latents.add_argument("--dims", nargs=2, type=int, default=[0, 1], help="two latent dimensions (0-based)")
    latents.add_argument("--tasks", choices=TASK_SETS, default="train", help="task set (default: train)")
    latents.add_argument("--seed", type=int, default=0, help="task i explores with seed SEED + i")
    rbf = add("rbf", "the RBF Gaussians of one latent dimension with the tasks' z")
    rbf.add_argument("run_dir", metavar="RUN_DIR")
    rbf.add_argument("--dim", type=int, default=0, help="latent dimension (0-based)")
    rbf.add_argument("--tasks", choices=TASK_SETS, default="train", help="task set (default: train)")
    rbf.add_argument("--seed", type=int, default=0, help="task i explores with seed SEED + i")
    return parser


def run_command(args: argparse.Namespace) -> Figure | str:
    """The figure or table that the parsed command line asks for."""
    if args.command == "curves":
        return curves_figure(args.logdir, args.env, args.algos)
    if args.command == "sac":
        return sac_figure(args.logdir, args.env)
    if args.command == "table":
        if args.reps < 1:
            raise PlotError(f"--reps must be >= 1, got {args.reps}.")
        return final_table(args.logdir, args.envs, args.reps)
    if args.command == "collapse":
        return collapse_figure(args.run_dirs)
    if args.command == "latents":
        return latents_figure(args.run_dir, args.dims, args.tasks, args.seed)
    return rbf_figure(args.run_dir, args.dim, args.tasks, args.seed)


def write_output(result: Figure | str, output: str | None) -> None:
    """Save a figure (format from the file name) or print a table and optionally write it."""
    if isinstance(result, str):
        print(result)
        if output is None:
            return
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        Path(output).write_text(result + "\n")
    else:
        assert output is not None
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        result.savefig(output, dpi=150)
    print(f"Wrote {output}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point: bad input exits with status 2 and a message that names the problem."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        write_output(run_command(args), args.output)
    except PlotError as error:
        parser.error(str(error))


if __name__ == "__main__":
    main()
