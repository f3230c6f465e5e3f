"""Reading ``train.py``'s run folders, and the names, colours and order of algorithms and environments.

A log folder holds one folder per algorithm and one per run below it (``LOGDIR/<algo>/<env slug>_<n>/``,
see :mod:`sb3_pearl_zoo.plots`). This module finds the run folders, reads their ``config.yml``,
``evaluations.npz`` and ``progress.csv`` with checks of what the figures rely on, loads a PEARL run's
model, and raises :class:`PlotError` with a message that names the problem when an input is wrong.
"""

from __future__ import annotations

import csv
import math
import re
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
import yaml

from sb3_pearl_zoo.experiment import ALGORITHMS, constructor_defaults, env_slug
from sb3_pearl_zoo.hyperparams import plain
from sb3_pearl_zoo.registry import canonical_name, get_algorithm
from sb3_pearl_zoo.run_config import DEFAULT_EXPLORE_STEPS  # also the plots' default: a config that does not say

if TYPE_CHECKING:
    import gymnasium as gym

    from sb3_pearl.pearl.pearl import PEARL

# Display names in the paper's row order; algorithm folders not listed here come after them, by name.
ALGO_NAMES = {
    "mlp_pearl": "PEARL",
    "vanilla_pearl": "Vanilla PEARL",
    "rbf_pearl": "RBF-PEARL",
    "rbf_pearl_fp": "RBF-PEARL-fp",
    "sac200": "SAC-200",
    "sac": "SAC",
    "maml_ppo": "MAML",
    "rl2": "RL2",
    "oracle_sac": "Oracle SAC",
    "blind_sac": "Task-blind SAC",
}
PEARL_ALGOS = ("mlp_pearl", "vanilla_pearl", "rbf_pearl", "rbf_pearl_fp")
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
SCORES = ("return", "success")  # what the plots score a meta-test by
DEFAULT_POSTERIOR = "mean"  # the meta-test z estimate of runs whose config does not say
RUN_FOLDER = re.compile(r"^(?P<slug>.+)_(?P<index>\d+)$")


class PlotError(ValueError):
    """Bad input to a plot: a missing folder or file, no runs for an env, a run of the wrong kind."""


# -- names and colours ----------------------------------------------------------------------------------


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


def run_label(run_dir: Path) -> str:
    """``<algo>/<env slug>_<n>``: enough to tell runs apart in a panel title."""
    return f"{run_dir.parent.name}/{run_dir.name}"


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
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise PlotError(f"{path} is not valid YAML (a damaged or hand-edited run record?): {error}") from error
    if not isinstance(config, dict):
        raise PlotError(f"{path} holds {type(config).__name__}, not a mapping of run settings.")
    return config


def explore_steps(run_dir: Path) -> int:
    """The exploration steps of a run's meta-test (config ``eval.n_explore_steps``; the paper's 200 if absent)."""
    if not (run_dir / "config.yml").is_file():
        return DEFAULT_EXPLORE_STEPS
    return int((load_config(run_dir).get("eval") or {}).get("n_explore_steps", DEFAULT_EXPLORE_STEPS))


def load_evaluations(run_dir: Path, algo: str, posterior: str | None = None, score: str = "return") -> Evaluations:
    """Read a run's ``evaluations.npz``, checking the keys and shapes that the plots rely on.

    :param posterior: for a PEARL run, the meta-test z estimate to read: the run's own (config
        ``eval.posterior``) or one it also scored (``task_returns_<estimate>``, train.py ``--eval-also``);
        None reads the run's own. Other algorithms have one score and ignore it.
    :param score: ``"return"``, or ``"success"``: the episodes' success rate (``task_successes``, which runs
        on envs that report ``info["success"]`` record, e.g. Meta-World) in place of the return.
    """
    if score not in SCORES:
        raise PlotError(f"Unknown score {score!r}; allowed: {', '.join(SCORES)}.")
    path = require_file(run_dir / "evaluations.npz", "the run has no evaluations (still running, or not a run?)")
    data = read_npz(path)
    files = list(data)
    missing = {"timesteps", "results"} - set(files)
    if missing:
        raise PlotError(f"{path} lacks {sorted(missing)}; it has {sorted(files)}.")
    timesteps = np.asarray(data["timesteps"]).reshape(-1)
    results = np.asarray(data["results"], dtype=np.float64)
    task_returns = np.asarray(data["task_returns"], dtype=np.float64) if "task_returns" in files else None
    if posterior is not None and algo in PEARL_ALGOS:
        key = estimate_key(run_dir, posterior, files)
        if key != "task_returns":
            task_returns = np.asarray(data[key], dtype=np.float64)
            results = task_returns.reshape(len(task_returns), -1)
    if score == "success":
        returns_key = "task_returns" if posterior is None or algo not in PEARL_ALGOS else key
        success = returns_key.replace("task_returns", "task_successes", 1)
        if success not in files:
            raise PlotError(
                f"{path} has no success record ({success!r}): only runs on envs that report "
                'info["success"] (Meta-World, say) have one.'
            )
        task_returns = np.asarray(data[success], dtype=np.float64)
        results = task_returns.reshape(len(task_returns), -1)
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


NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)


def unreadable_npz(path: Path, error: Exception) -> PlotError:
    """The error for an ``.npz`` file that ``np.load`` cannot read, naming the file."""
    return PlotError(f"{path} is not a readable .npz archive of arrays (damaged, or not train.py's): {error}")


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file (arrays only, no pickles), with a :class:`PlotError` naming the file
    where it is not a readable archive of arrays."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: np.asarray(data[key]) for key in data.files}
    except NPZ_ERRORS as error:
        raise unreadable_npz(path, error) from error


def npz_keys(path: Path) -> list[str]:
    """The array names of an ``.npz`` file, read from its index without loading the arrays."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return list(data.files)
    except NPZ_ERRORS as error:
        raise unreadable_npz(path, error) from error


def own_estimate(run_dir: Path) -> str:
    """The meta-test z estimate a PEARL run scores as its own returns (``task_returns``): its config's
    ``eval.posterior``, or DEFAULT_POSTERIOR for runs that do not record it."""
    if not (run_dir / "config.yml").is_file():
        return DEFAULT_POSTERIOR
    return (load_config(run_dir).get("eval") or {}).get("posterior", DEFAULT_POSTERIOR)


def estimate_key(run_dir: Path, posterior: str, files: Sequence[str]) -> str:
    """The ``evaluations.npz`` key of a PEARL run's returns with the z estimate ``posterior``."""
    if f"task_returns_{posterior}" in files:
        return f"task_returns_{posterior}"
    own = own_estimate(run_dir)
    if own == posterior:
        return "task_returns"
    scored = [own, *(key.removeprefix("task_returns_") for key in files if key.startswith("task_returns_"))]
    raise PlotError(
        f"{run_dir} has no meta-test with the {posterior!r} z estimate; it scored {', '.join(scored)} "
        "(train.py --eval-posterior and --eval-also choose them)."
    )


def run_folders(logdir: str | Path) -> dict[tuple[str, str], list[Path]]:
    """All run folders (with config.yml or evaluations.npz) of a log folder, by (algorithm, env slug), by run number."""
    root = require_folder(logdir, "a log folder with one folder per algorithm (LOGDIR/<algo>/<env>_<n>/)")
    runs: dict[tuple[str, str], list[tuple[int, Path]]] = {}
    for algo_dir in sorted(path for path in root.iterdir() if path.is_dir()):
        for run_dir in sorted(path for path in algo_dir.iterdir() if path.is_dir()):
            match = RUN_FOLDER.match(run_dir.name)
            # Only folders that train.py wrote count, not e.g. TensorBoard's <name>_<n> folders.
            if match and ((run_dir / "config.yml").is_file() or (run_dir / "evaluations.npz").is_file()):
                # Folders of an old algorithm name (pearl/) count as the registry's name (mlp_pearl).
                key = (canonical_name(algo_dir.name), match["slug"])
                runs.setdefault(key, []).append((int(match["index"]), run_dir))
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


def load_env_runs(
    logdir: str | Path,
    env_id: str,
    algos: Sequence[str] | None = None,
    posterior: str | None = None,
    score: str = "return",
) -> dict[str, list[Evaluations]]:
    """Every run of ``env_id`` in ``logdir`` by algorithm folder, in the paper's order.

    Run folders without ``evaluations.npz`` (a run that has not evaluated yet) are skipped with a warning.

    :param algos: algorithm folders to keep (None: all); each must have runs of the env.
    :param posterior: the PEARL runs' meta-test z estimate to read (None: each run's own), see
        :func:`load_evaluations`.
    """
    slug = env_slug(env_id)
    folders = {algo: paths for (algo, run_slug), paths in run_folders(logdir).items() if run_slug == slug}
    if not folders:
        raise PlotError(f"No runs of {env_id} (folders <algo>/{slug}_<n>/) in {logdir}. {describe_available(logdir)}")
    if algos is not None:
        algos = [canonical_name(algo) for algo in algos]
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
                runs.setdefault(algo, []).append(load_evaluations(run_dir, algo, posterior, score))
            else:
                warnings.warn(f"Skipping {run_dir}: no evaluations.npz yet.", stacklevel=2)
    if not runs:
        raise PlotError(f"No run of {env_id} in {logdir} has an evaluations.npz yet.")
    return runs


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


# -- what may be averaged as seeds ------------------------------------------------------------------------
# config.yml entries that tell runs of one cell apart without making them different experiments.
NOT_THE_EXPERIMENT = ("seed", "device", "command", "versions", "resolved")
# The run settings that config.yml repeats under "eval", by their RunConfig field.
EVAL_BLOCK_KEYS = {"eval_posterior": "posterior", "eval_also": "also", "n_explore_steps": "n_explore_steps"}


def run_identity(run_dir: Path) -> dict[str, Any]:
    """What a run's config.yml says about the experiment: every setting but the seed and where it ran,
    with ``precision: auto`` replaced by what it resolved to (an fp32 run is an fp32 run however asked)
    and hyperparameters at their constructor defaults left out."""
    config = load_config(run_dir)
    identity = {key: value for key, value in config.items() if key not in NOT_THE_EXPERIMENT}
    resolved = (config.get("resolved") or {}).get("precision")
    hyperparams = dict(identity.get("hyperparams") or {})
    if resolved is not None and hyperparams.get("precision") == "auto":
        hyperparams["precision"] = resolved
    # A hyperparameter at its constructor default is the same whether or not config.yml lists it (a run
    # written before the argument existed does not).
    algo = canonical_name(str(config.get("algo")))
    identity["algo"] = algo
    if algo in ALGORITHMS:
        defaults = plain(constructor_defaults(algo))
        hyperparams = {
            key: value for key, value in hyperparams.items() if key not in defaults or value != defaults[key]
        }
    identity["hyperparams"] = hyperparams
    if algo in ALGORITHMS:  # settings it never reads (a SAC's z estimate) do not make another experiment
        eval_block = dict(identity.get("eval") or {})
        for field in get_algorithm(algo).unread_run_settings:
            identity.pop(field, None)
            if field in EVAL_BLOCK_KEYS:
                eval_block.pop(EVAL_BLOCK_KEYS[field], None)
        identity["eval"] = eval_block
    # Seeds of a frozen-encoder experiment each copy their own source run; what matters is that they do.
    identity["frozen_encoder"] = identity.get("frozen_encoder") is not None
    return identity


def is_unfinished(run: Evaluations, config: dict[str, Any]) -> bool:
    """Whether the run's last evaluation lies more than one evaluation interval before its step budget."""
    budget = config.get("n_timesteps")
    if budget is None:
        return False
    last = float(run.timesteps[-1])
    interval = float(np.diff(run.timesteps)[-1]) if len(run.timesteps) > 1 else last
    return last + interval < float(budget)


def cell_problems(algo: str, runs: Sequence[Evaluations]) -> list[str]:
    """Why the runs of one table cell (one algorithm on one env) should not be averaged as seeds:
    duplicate seeds, unfinished runs, runs of other settings, non-finite scores."""
    problems: list[str] = []
    configs = {run.path: load_config(run.path) if (run.path / "config.yml").is_file() else {} for run in runs}
    by_seed: dict[Any, list[str]] = {}
    for run in runs:
        if "seed" in configs[run.path]:
            by_seed.setdefault(configs[run.path]["seed"], []).append(run_label(run.path))
    for seed, labels in by_seed.items():
        if len(labels) > 1:
            problems.append(f"seed {seed} appears {len(labels)} times ({', '.join(labels)})")
    for run in runs:
        if is_unfinished(run, configs[run.path]):
            problems.append(
                f"{run_label(run.path)} is unfinished (last evaluation at {int(run.timesteps[-1])} of "
                f"{configs[run.path]['n_timesteps']} steps)"
            )
        if not np.all(np.isfinite(run.returns)):
            problems.append(f"{run_label(run.path)} has non-finite meta-test returns")
    identities = {run.path: run_identity(run.path) for run in runs if configs[run.path]}
    if identities:
        reference_path, reference = next(iter(identities.items()))
        for path, identity in identities.items():
            differing = settings_that_differ(reference, identity)
            if differing:
                problems.append(f"{run_label(path)} differs from {run_label(reference_path)} in {', '.join(differing)}")
    return [f"{algo_name(algo)}: {problem}" for problem in problems]


def settings_that_differ(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two nested settings mappings."""
    differing = []
    for key in sorted(set(a) | set(b), key=str):
        left, right = a.get(key), b.get(key)
        if isinstance(left, dict) and isinstance(right, dict):
            differing += settings_that_differ(left, right, f"{prefix}{key}.")
        elif left != right:
            differing.append(f"{prefix}{key} ({left!r} vs {right!r})")
    return differing


def check_cells(runs: dict[str, list[Evaluations]], env_id: str, allow_mixed: bool = False) -> None:
    """Refuse (:class:`PlotError`) to average the runs of a cell that :func:`cell_problems` objects to;
    with ``allow_mixed`` warn instead."""
    problems = [problem for algo, algo_runs in runs.items() for problem in cell_problems(algo, algo_runs)]
    if not problems:
        return
    message = f"{env_name(env_id)}: " + "; ".join(problems)
    if not allow_mixed:
        raise PlotError(
            f"{message}. Move those folders out of the log folder, or pass --allow-mixed to average anyway."
        )
    warnings.warn(message, stacklevel=2)
