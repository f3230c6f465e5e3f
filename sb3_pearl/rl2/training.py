"""``train.py --algo rl2``: train RL2 in a run folder with meta-tests and checkpoints, or resume it.

Meta-tests run every ``eval_freq`` environment steps on the model's test tasks with
:func:`~sb3_pearl.rl2.rl2.evaluate_rl2` (exploration trial, then one deterministic episode from the
start state of PEARL's meta-test) into ``evaluations.npz``. Checkpoints (model and random states; an
on-policy model has no replay buffer) are taken at the first rollout end after every ``save_freq``
steps; a resumed run starts a fresh trial there.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pearl.callbacks import PeriodicEvalCallback
from sb3_pearl.checkpoints import CHECKPOINT_DIR, StepCheckpointCallback
from sb3_pearl.rl2.rl2 import RL2, evaluate_rl2
from sb3_pearl.run_training import train_in_run_folder
from sb3_pearl.safe_storage import restore_from_zip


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
    eval_env = make_env()
    evaluation = PeriodicEvalCallback(
        lambda model: evaluate_rl2(model, env=eval_env, tasks=model.test_tasks, seed=eval_seed),
        eval_freq,
        str(run_dir),
        label="meta_return",
        verbose=verbose,
    )
    return train_in_run_folder(  # type: ignore[return-value]
        run_dir,
        make_model=lambda: RL2(env=make_env(), seed=seed, device=device, verbose=verbose, **hyperparams),
        load_model=lambda path: restore_from_zip(
            RL2(env=make_env(), seed=seed, device=device, verbose=verbose, **hyperparams), path
        ),
        evaluation=evaluation,
        make_saver=lambda rng_states, run_files: StepCheckpointCallback(
            run_dir / CHECKPOINT_DIR, save_freq, rng_states, at="rollout_end", run_files=run_files
        ),
        n_timesteps=n_timesteps,
        resume=resume,
        progress=progress,
        verbose=verbose,
        callbacks=callbacks,
    )
