"""train.py's engine: resolve a run's configuration, create its folder, train, evaluate, checkpoint, resume.

A run folder ``LOGDIR/<algo>/<env slug>_<n>/`` (the env id with ``/`` replaced by ``-``; ``n`` counts up
from 1) holds ``config.yml`` (everything needed to run it again, read back with ``yaml.safe_load``),
``evaluations.npz``, ``progress.csv``, TensorBoard events, the final ``model.zip`` and, while a run is in
progress, ``checkpoint/``. The functions here are what ``train.py`` and ``sweep.py`` call; what differs
between the algorithms is in the registry (:mod:`sb3_pearl_zoo.registry`), config resolution in
:mod:`sb3_pearl_zoo.config`, run folders in :mod:`sb3_pearl_zoo.run_folders`.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pearl.common.callbacks import ProcessTimeCallback
from sb3_pearl_zoo.config import (
    DEVICES,
    HYPERPARAMS_DIR,
    check_constructible,
    check_hyperparameter_values,
    constructor_defaults,
    constructor_kwargs,
    env_arguments,
    resolve_config,
)
from sb3_pearl_zoo.config_file import CONFIG_FILE, read_config, write_config
from sb3_pearl_zoo.hyperparams import ConfigError
from sb3_pearl_zoo.registry import ALGORITHMS, ALGOS, PEARL_ALGORITHMS, get_algorithm
from sb3_pearl_zoo.run_config import EVAL_SEED, RunConfig
from sb3_pearl_zoo.run_folders import (
    configured_runs,
    env_slug,
    final_file,
    find_run,
    is_finished,
    new_run_dir,
    same_config,
)
from sb3_pearl_zoo.run_training import EVALUATIONS_FILE
from sb3_pearl_zoo.training_job import TrainingJob

# What scripts and tests import from here (the engine's whole surface in one place).
__all__ = [
    "ALGORITHMS",
    "ALGOS",
    "CONFIG_FILE",
    "DEVICES",
    "EVALUATIONS_FILE",
    "EVAL_SEED",
    "HYPERPARAMS_DIR",
    "PEARL_ALGORITHMS",
    "REFERENCES_FILE",
    "RunConfig",
    "check_constructible",
    "check_hyperparameter_values",
    "configured_runs",
    "constructor_defaults",
    "constructor_kwargs",
    "env_arguments",
    "env_slug",
    "final_summary",
    "find_run",
    "is_finished",
    "read_config",
    "reference_levels",
    "resolve_config",
    "resume",
    "run",
    "run_or_continue",
    "same_config",
    "train",
    "write_config",
]


def train(
    config: RunConfig,
    run_dir: pathlib.Path,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
    resume: bool = False,
) -> pathlib.Path:
    """Train (or, with ``resume``, continue) the run in ``run_dir`` with its algorithm's trainer (the
    registry's); returns ``run_dir``."""
    job = TrainingJob(
        config,
        run_dir,
        constructor_kwargs(config),
        progress=progress,
        verbose=verbose,
        callbacks=[*(callbacks or []), ProcessTimeCallback()],
        resume=resume,
    )
    get_algorithm(config.algo).trainer(job)
    return run_dir


def run(
    config: RunConfig,
    log_folder: str | pathlib.Path,
    command: Sequence[str] = (),
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> pathlib.Path:
    """Create a new run folder for ``config``, write ``config.yml`` and train; returns the folder."""
    run_dir = new_run_dir(log_folder, config.algo, config.env_id)
    write_config(run_dir, config, command)
    if verbose >= 1:
        print(f"Run folder: {run_dir}")
    train(config, run_dir, progress=progress, verbose=verbose, callbacks=callbacks)
    if verbose >= 1:
        print(final_summary(config, run_dir))
    return run_dir


REFERENCES_FILE = HYPERPARAMS_DIR / "references.yml"


def reference_levels(env_id: str) -> dict[str, Any] | None:
    """The env's task-blind and oracle meta-test returns from ``hyperparams/references.yml`` (or None)."""
    if not REFERENCES_FILE.is_file():
        return None
    with REFERENCES_FILE.open() as file:
        return (yaml.safe_load(file) or {}).get(env_id)


def final_summary(config: RunConfig, run_dir: pathlib.Path) -> str:
    """One line: the run's last evaluation over its test tasks, next to the env's reference levels."""
    path = run_dir / EVALUATIONS_FILE
    if not path.is_file():
        return f"Finished: {run_dir} (no evaluation was scheduled)."
    with np.load(path) as data:
        steps, returns = int(data["timesteps"][-1]), float(data["results"][-1].mean())
        others = {name: float(data[f"task_returns_{name}"][-1].mean()) for name in config.eval_also}
    line = f"Finished: final evaluation at {steps} steps: return {returns:.2f} on the test tasks"
    if others:
        scored = ", ".join(f"{value:.2f} ({name} z)" for name, value in others.items())
        line += f" with the {config.eval_posterior} z estimate, {scored}"
    levels = reference_levels(config.env_id)
    if levels is not None:
        differences = differing_test_tasks(config)
        if differences:
            source = REFERENCES_FILE.name
            line += f" (the reference levels in {source} were measured on other test tasks: {differences})"
        else:
            line += f" (task-blind {levels['task_blind']}, oracle {levels['oracle']}: {levels['source']})"
    return line + "."


# The settings that decide which test tasks a run meets: the task family and the draw.
TEST_TASK_SETTINGS = ("task_seed", "n_test_tasks")


def differing_test_tasks(config: RunConfig) -> str:
    """How the run's test tasks differ from those of the references (the cpu-scale file's), or ''."""
    try:
        default = resolve_config(config.algo, config.env_id)
    except ConfigError:  # no packaged entry to compare with: the levels' test tasks cannot be vouched for
        return f"{config.algo} has no cpu-scale entry for {config.env_id} to compare the test tasks with"
    differences = [
        f"{key} {config.hyperparams.get(key)} instead of {default.hyperparams.get(key)}"
        for key in TEST_TASK_SETTINGS
        if config.hyperparams.get(key) != default.hyperparams.get(key)
    ]
    if config.env_kwargs != default.env_kwargs:
        differences.append(f"env_kwargs {config.env_kwargs} instead of {default.env_kwargs}")
    return ", ".join(differences)


def resume(
    run_dir: str | pathlib.Path,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> pathlib.Path:
    """Continue a killed run from its folder: the latest checkpoint (PEARL) or the unfinished tasks (SAC)."""
    run_dir = pathlib.Path(run_dir)
    config = read_config(run_dir)
    if is_finished(run_dir, config):
        raise ConfigError(f"{run_dir} is finished (it has its final {final_file(config)}); nothing to resume.")
    return train(config, run_dir, progress=progress, verbose=verbose, callbacks=callbacks, resume=True)


def run_or_continue(
    config: RunConfig,
    log_folder: str | pathlib.Path,
    command: Sequence[str] = (),
    verbose: int = 1,
) -> tuple[pathlib.Path, str]:
    """Make sure the run ``config`` exists finished under ``log_folder``: skip it if a finished folder
    holds it, resume an unfinished one, otherwise start it. Returns ``(run folder, "skipped" |
    "resumed" | "started")``; what ``sweep.py --continue`` does per grid cell."""
    run_dir = find_run(log_folder, config)
    if run_dir is None:
        return run(config, log_folder, command=command, verbose=verbose), "started"
    if is_finished(run_dir, config):
        return run_dir, "skipped"
    return resume(run_dir, verbose=verbose), "resumed"
