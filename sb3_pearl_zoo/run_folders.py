"""Run folders: ``LOGDIR/<algo>/<env slug>_<n>/``, found again by their configuration, and when a run in
one is finished."""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Iterator
from typing import Any

from sb3_pearl_zoo.checkpoints import MODEL_FILE
from sb3_pearl_zoo.config import constructor_defaults
from sb3_pearl_zoo.config_file import CONFIG_FILE, read_config
from sb3_pearl_zoo.hyperparams import plain
from sb3_pearl_zoo.registry import ALGOS, canonical_name, get_algorithm, names_of
from sb3_pearl_zoo.run_config import RunConfig
from sb3_pearl_zoo.run_training import EVALUATIONS_FILE, model_file_is_complete, npz_is_complete


def env_slug(env_id: str) -> str:
    """The env id as one folder name."""
    return env_id.replace("/", "-")


def new_run_dir(log_folder: str | pathlib.Path, algo: str, env_id: str) -> pathlib.Path:
    """A new folder ``log_folder/algo/<env slug>_<n>`` with the next free ``n`` (from 1)."""
    parent = pathlib.Path(log_folder) / algo
    parent.mkdir(parents=True, exist_ok=True)
    prefix = f"{env_slug(env_id)}_"
    taken = [int(path.name[len(prefix) :]) for path in parent.glob(f"{prefix}*") if path.name[len(prefix) :].isdigit()]
    number = max(taken, default=0) + 1
    while True:
        run_dir = parent / f"{prefix}{number}"
        try:
            run_dir.mkdir()  # atomic: parallel sweep runs never share a folder
            return run_dir
        except FileExistsError:
            number += 1


def same_config(a: RunConfig, b: RunConfig) -> bool:
    """Whether two configurations describe the same run: every value equal (as the plain data config.yml
    holds) but the device, which says where a run trains, not what it is, and the settings its algorithm
    never reads (a SAC's meta-test z estimate, which runs made before train.py refused it may record).

    A hyperparameter that one config lacks and the other holds at the constructor's default counts as
    equal: a config.yml written before that constructor argument existed describes the same run.
    """

    def identity(config: RunConfig) -> dict[str, Any]:
        data = {key: value for key, value in plain(dataclasses.asdict(config)).items() if key != "device"}
        data["algo"] = canonical_name(config.algo)
        if data["algo"] in ALGOS:
            for field in ALGOS[data["algo"]].unread_run_settings:
                data.pop(field)
        defaults = plain(constructor_defaults(data["algo"])) if data["algo"] in ALGOS else {}
        data["hyperparams"] = {
            key: value
            for key, value in (data.get("hyperparams") or {}).items()
            if key not in defaults or value != defaults[key]
        }
        return data

    return identity(a) == identity(b)


def find_run(log_folder: str | pathlib.Path, config: RunConfig) -> pathlib.Path | None:
    """The run folder under ``log_folder`` whose ``config.yml`` holds exactly ``config``, or None.

    If several hold it (the same run started twice), the finished one with the lowest number wins, else
    the lowest number: a grid continued from here then completes the earliest attempt.
    """
    prefix = f"{env_slug(config.env_id)}_"
    candidates = [
        path
        for name in names_of(config.algo)  # folders of the registry's name first, then of its old names
        for path in sorted(
            (
                path
                for path in (pathlib.Path(log_folder) / name).glob(f"{prefix}*")
                if path.name[len(prefix) :].isdigit()
            ),
            key=lambda path: int(path.name[len(prefix) :]),
        )
    ]
    matches = [path for path in candidates if (path / CONFIG_FILE).is_file() and same_config(read_config(path), config)]
    finished = [path for path in matches if is_finished(path, config)]
    return (finished or matches or [None])[0]


def configured_runs(log_folder: str | pathlib.Path) -> Iterator[tuple[pathlib.Path, RunConfig]]:
    """Every run folder ``log_folder/<algo>/<name>/`` that holds a ``config.yml``, with its configuration,
    in path order: what scripts that walk a whole log folder (export, analyses) start from."""
    for config_file in sorted(pathlib.Path(log_folder).glob(f"*/*/{CONFIG_FILE}")):
        yield config_file.parent, read_config(config_file.parent)


def is_finished(run_dir: pathlib.Path, config: RunConfig) -> bool:
    """Whether the run in ``run_dir`` is complete: its final file whole (the model, trained for the run's
    steps, or the SAC baselines' evaluations over every task) and its evaluation log readable. A file a
    kill cut short, or an empty one, does not count, so ``--resume`` and ``sweep --continue`` take the
    run up again from its checkpoint."""
    evaluations = run_dir / EVALUATIONS_FILE
    if final_file(config) == EVALUATIONS_FILE:
        return npz_is_complete(evaluations, ("timesteps", "task_returns"))
    if not model_file_is_complete(run_dir / MODEL_FILE, config.n_timesteps):
        return False
    return not evaluations.exists() or npz_is_complete(evaluations, ("timesteps", "task_returns"))


def final_file(config: RunConfig) -> str:
    """The file a run writes last, whose presence marks it finished."""
    return get_algorithm(config.algo).final_file
