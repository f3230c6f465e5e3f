"""Training an algorithm in a run folder: from scratch or from its checkpoint, with evaluations and checkpoints.

Every algorithm of ``train.py`` but the per-task SAC baselines goes through :func:`train_in_run_folder`:
a fresh start removes what an earlier attempt left (``progress.csv``, ``evaluations.npz``); a resume
loads the checkpoint's model (and replay buffer), hands its random states to the checkpoint callback,
drops the evaluations and log rows after the checkpoint, and learns the remaining steps. At the end the
final ``model.zip`` replaces the checkpoint.
"""

from __future__ import annotations

import pathlib
import shutil
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_pearl.checkpoints import BUFFER_FILE, CHECKPOINT_DIR, MODEL_FILE, find_checkpoint, load_rng_states
from sb3_pearl.run_logger import PROGRESS_FILE, make_run_logger, truncate_progress

EVALUATIONS_FILE = "evaluations.npz"


def train_in_run_folder(
    run_dir: pathlib.Path,
    make_model: Callable[[], BaseAlgorithm],
    load_model: Callable[[pathlib.Path], BaseAlgorithm],
    evaluation: BaseCallback,
    make_saver: Callable[[dict[str, Any] | None], BaseCallback],
    n_timesteps: int,
    resume: bool = False,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> BaseAlgorithm:
    """Train the run in ``run_dir`` up to ``n_timesteps`` steps; returns the trained model.

    :param make_model: builds the model of a fresh start.
    :param load_model: loads a checkpoint's ``model.zip`` (with the training env).
    :param evaluation: the evaluation callback (with ``continue_from``), writing into ``run_dir``.
    :param make_saver: builds the checkpoint callback from the random states to restore (None: fresh start).
    :param resume: continue from the checkpoint in ``run_dir`` if there is one.
    """
    # Only off-policy checkpoints hold a replay buffer; whether one is needed is known once the model is loaded.
    checkpoint = find_checkpoint(run_dir / CHECKPOINT_DIR, with_buffer=False) if resume else None
    rng_states = None
    if checkpoint is not None:
        model = load_model(checkpoint / MODEL_FILE)
        if isinstance(model, OffPolicyAlgorithm):
            if not (checkpoint / BUFFER_FILE).is_file():
                raise FileNotFoundError(f"The checkpoint {checkpoint} of an off-policy model has no {BUFFER_FILE}.")
            model.load_replay_buffer(checkpoint / BUFFER_FILE)
        rng_states = load_rng_states(checkpoint)
    else:
        for stale in (PROGRESS_FILE, EVALUATIONS_FILE):
            (run_dir / stale).unlink(missing_ok=True)
        model = make_model()
    model.set_logger(make_run_logger(run_dir, verbose=verbose))
    if checkpoint is not None:
        evaluation.continue_from(str(run_dir / EVALUATIONS_FILE), model.num_timesteps)  # type: ignore[attr-defined]
        truncate_progress(run_dir / PROGRESS_FILE, model.num_timesteps)
    saver = make_saver(rng_states)
    remaining = n_timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList([evaluation, saver, *(callbacks or [])]),
            progress_bar=progress,
            reset_num_timesteps=checkpoint is None,
        )
    model.save(run_dir / MODEL_FILE)
    shutil.rmtree(run_dir / CHECKPOINT_DIR, ignore_errors=True)
    return model
