"""``train.py --algo rl2``: train RL2 in a run folder with meta-tests and checkpoints, or resume it.

Meta-tests run every ``eval_freq`` environment steps on the model's test tasks with
:func:`~sb3_pearl.rl2.rl2.evaluate_rl2` (exploration trial, then one deterministic episode from the
start state of PEARL's meta-test) into ``evaluations.npz``. Checkpoints (model and random states; an
on-policy model has no replay buffer) are taken at the first rollout end after every ``save_freq``
steps; a resumed run starts a fresh trial there.
"""

from __future__ import annotations

import functools
import pathlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_pearl.callbacks import PeriodicEvalCallback
from sb3_pearl.checkpoints import (
    CHECKPOINT_DIR,
    MODEL_FILE,
    ResumableCheckpointCallback,
    find_checkpoint,
    load_rng_states,
    save_checkpoint,
)
from sb3_pearl.rl2.rl2 import RL2, evaluate_rl2
from sb3_pearl.run_logger import PROGRESS_FILE, make_run_logger, truncate_progress

EVALUATIONS_FILE = "evaluations.npz"


class RolloutEndCheckpointCallback(ResumableCheckpointCallback):
    """Checkpoint at the first rollout end after every ``save_freq`` environment steps (0: never)."""

    def __init__(self, folder: str | pathlib.Path, save_freq: int, rng_states: dict[str, Any] | None = None):
        super().__init__(folder, save_freq, rng_states)
        self.next_save = save_freq

    def _on_training_start(self) -> None:
        super()._on_training_start()
        if self.save_freq > 0:
            self.next_save = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_rollout_end(self) -> None:
        if self.save_freq > 0 and self.num_timesteps >= self.next_save:
            save_checkpoint(self.model, self.folder)
            self.next_save = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_iteration_logged(self) -> None:
        pass


def train_rl2(
    make_env: Callable[[], gym.Env],
    hyperparams: dict[str, Any],
    n_timesteps: int,
    eval_freq: int,
    save_freq: int,
    seed: int,
    run_dir: pathlib.Path,
    device: str = "auto",
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
    resume: bool = False,
    eval_seed: int = 0,
) -> RL2:
    """Train RL2 with ``hyperparams`` (its constructor arguments) in ``run_dir``, or continue it.

    :param n_timesteps: environment steps in all (trials on the training tasks).
    :param eval_freq: environment steps between meta-tests.
    :param save_freq: environment steps between checkpoints (0: none).
    """
    checkpoint = find_checkpoint(run_dir / CHECKPOINT_DIR, with_buffer=False) if resume else None
    rng_states = None
    if checkpoint is not None:
        model = RL2.load(checkpoint / MODEL_FILE, env=make_env(), device=device)
        rng_states = load_rng_states(checkpoint)
    else:
        for stale in (PROGRESS_FILE, EVALUATIONS_FILE):
            (run_dir / stale).unlink(missing_ok=True)
        model = RL2(env=make_env(), seed=seed, device=device, verbose=verbose, **hyperparams)
    model.set_logger(make_run_logger(run_dir, verbose=verbose))
    evaluate = functools.partial(evaluate_rl2, env=make_env(), tasks=model.test_tasks, seed=eval_seed)
    evaluation = PeriodicEvalCallback(evaluate, eval_freq, str(run_dir), label="meta_return", verbose=verbose)
    if checkpoint is not None:
        evaluation.evaluations.continue_from(str(run_dir / EVALUATIONS_FILE), model.num_timesteps)
        truncate_progress(run_dir / PROGRESS_FILE, model.num_timesteps)
    saver = RolloutEndCheckpointCallback(run_dir / CHECKPOINT_DIR, save_freq, rng_states)
    remaining = n_timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList([evaluation, saver, *(callbacks or [])]),
            progress_bar=progress,
            reset_num_timesteps=checkpoint is None,
        )
    model.save(run_dir / MODEL_FILE)
    return model
