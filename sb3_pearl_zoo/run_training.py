"""The learning loop of a run folder: ``model.learn`` from scratch or from a checkpoint, with evaluations.

Every algorithm of ``train.py`` but the per-task SAC baselines goes through :func:`learn_in_run_folder`:
a fresh start removes what an earlier attempt left (``progress.csv``, ``evaluations.npz``); a resume
loads the checkpoint's model (and replay buffer), hands its random states to the checkpoint callback,
puts back the checkpoint's copies of ``evaluations.npz`` and ``progress.csv`` (or, for older
checkpoints, drops the evaluations and log rows after it), and learns the remaining steps. At the end the
final ``model.zip`` (written beside and renamed into place) replaces the checkpoint.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_pearl.common.atomic_files import save_model
from sb3_pearl.common.guards import NonFiniteGuardCallback
from sb3_pearl.common.safe_storage import load_buffer
from sb3_pearl_zoo.checkpoints import (
    BUFFER_FILE,
    CHECKPOINT_DIR,
    MODEL_FILE,
    find_checkpoint,
    load_rng_states,
    restore_run_files,
)
from sb3_pearl_zoo.config_file import record_restart_cpu
from sb3_pearl_zoo.run_logger import PROGRESS_FILE, make_run_logger, truncate_progress

EVALUATIONS_FILE = "evaluations.npz"
# The logs a run appends to; each checkpoint keeps a copy, which a resume puts back.
RUN_LOGS = (EVALUATIONS_FILE, PROGRESS_FILE)


class RunFileError(RuntimeError):
    """A run folder's file is damaged in a way a resume cannot repair (the message names the file)."""


def learn_in_run_folder(
    run_dir: pathlib.Path,
    make_model: Callable[[], BaseAlgorithm],
    load_model: Callable[[pathlib.Path], BaseAlgorithm],
    evaluation: BaseCallback,
    make_saver: Callable[[dict[str, Any] | None, list[pathlib.Path]], BaseCallback],
    n_timesteps: int,
    resume: bool = False,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> BaseAlgorithm:
    """``model.learn`` the run in ``run_dir`` up to ``n_timesteps`` steps; returns the trained model.

    :param make_model: builds the model of a fresh start.
    :param load_model: loads a checkpoint's ``model.zip`` (with the training env).
    :param evaluation: the evaluation callback (with ``continue_from``), writing into ``run_dir``.
    :param make_saver: builds the checkpoint callback from the random states to restore (None: fresh start)
        and the run's log files that each checkpoint keeps a copy of.
    :param resume: continue from the checkpoint in ``run_dir`` if there is one.
    """
    # Only off-policy checkpoints hold a replay buffer; whether one is needed is known once the model is loaded.
    checkpoint = find_checkpoint(run_dir / CHECKPOINT_DIR, with_buffer=False) if resume else None
    rng_states = None
    if resume and checkpoint is None and verbose >= 1:
        print(f"{run_dir} has no complete checkpoint: the run starts again from the beginning.")
    if resume:
        record_restart_cpu(run_dir, continued=checkpoint is not None)
    if checkpoint is not None:
        model = load_model(checkpoint / MODEL_FILE)
        if isinstance(model, OffPolicyAlgorithm):
            if not (checkpoint / BUFFER_FILE).is_file():
                raise FileNotFoundError(f"The checkpoint {checkpoint} of an off-policy model has no {BUFFER_FILE}.")
            load_buffer(model.replay_buffer, checkpoint / BUFFER_FILE)
        rng_states = load_rng_states(checkpoint)
        restore_run_files(checkpoint, run_dir, RUN_LOGS)
    else:
        for stale in RUN_LOGS:
            (run_dir / stale).unlink(missing_ok=True)
        model = make_model()
    model.set_logger(make_run_logger(run_dir, verbose=verbose))
    if checkpoint is not None:
        evaluations = run_dir / EVALUATIONS_FILE
        try:
            evaluation.continue_from(str(evaluations), model.num_timesteps)  # type: ignore[attr-defined]
        except (OSError, ValueError, KeyError, EOFError) as error:
            raise RunFileError(
                f"{evaluations} is damaged ({type(error).__name__}: {error}) and the checkpoint {checkpoint} "
                f"holds no copy of it, so the run cannot continue its evaluations. Delete {evaluations} to "
                f"resume without the evaluations before step {model.num_timesteps}, or start the run anew."
            ) from error
        truncate_progress(run_dir / PROGRESS_FILE, model.num_timesteps)
    saver = make_saver(rng_states, [run_dir / name for name in RUN_LOGS])
    remaining = n_timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList([NonFiniteGuardCallback(), evaluation, saver, *(callbacks or [])]),
            progress_bar=progress,
            reset_num_timesteps=checkpoint is None,
        )
    save_model(model, run_dir / MODEL_FILE)
    for leftover in (CHECKPOINT_DIR, f"{CHECKPOINT_DIR}.partial", f"{CHECKPOINT_DIR}.previous"):
        shutil.rmtree(run_dir / leftover, ignore_errors=True)
    for stale in run_dir.glob(".*.partial*"):  # what a kill during a write left; its file was written again
        stale.unlink()
    return model


def model_file_is_complete(path: pathlib.Path, min_timesteps: int = 0) -> bool:
    """Whether ``path`` is a whole SB3 model zip (its ``data`` and ``policy.pth`` present, every member's
    checksum right) trained for at least ``min_timesteps`` environment steps."""
    try:
        with zipfile.ZipFile(path) as archive:
            if not {"data", "policy.pth"} <= set(archive.namelist()) or archive.testzip() is not None:
                return False
            data = json.loads(archive.read("data"))
    except (OSError, zipfile.BadZipFile, ValueError):
        return False
    return isinstance(data, dict) and int(data.get("num_timesteps", 0)) >= min_timesteps


def npz_is_complete(path: pathlib.Path, keys: tuple[str, ...] = ()) -> bool:
    """Whether ``path`` is a whole ``.npz`` of plain arrays holding ``keys``, every array readable."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if not set(keys) <= set(data.files):
                return False
            for name in data.files:
                data[name]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return False
    return True
