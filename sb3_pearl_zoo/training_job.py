"""What every trainer of the registry takes (:class:`TrainingJob`), and the training of SB3 algorithms that
checkpoint by environment steps (:func:`train_sb3_model`: the multi-task SACs and RL2)."""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pearl.common.safe_storage import restore_from_zip
from sb3_pearl_zoo.checkpoints import CHECKPOINT_DIR, StepCheckpointCallback
from sb3_pearl_zoo.run_config import EVAL_SEED, RunConfig
from sb3_pearl_zoo.run_training import learn_in_run_folder


@dataclasses.dataclass(frozen=True)
class TrainingJob:
    """One training call: the run, its folder, the algorithm's constructor arguments and how to train.

    :param config: the run's configuration (``n_timesteps``, ``eval_freq``, ``save_freq``, the env, ...).
    :param run_dir: the run folder, which receives the model, the logs and the checkpoints.
    :param kwargs: the algorithm's constructor arguments (``constructor_kwargs(config)``).
    :param progress: draw a progress bar.
    :param verbose: 0 quiet, 1 one line per evaluation and the SB3 log tables.
    :param callbacks: further callbacks, run with the trainer's own.
    :param resume: continue from the run folder's checkpoint instead of starting afresh.
    :param eval_seed: the seed of the meta-tests (task ``i``: ``eval_seed + i``).
    """

    config: RunConfig
    run_dir: pathlib.Path
    kwargs: dict[str, Any]
    progress: bool = False
    verbose: int = 1
    callbacks: list[BaseCallback] = dataclasses.field(default_factory=list)
    resume: bool = False
    eval_seed: int = EVAL_SEED

    def build(
        self, algorithm: Callable[..., BaseAlgorithm], env: Any, kwargs: dict[str, Any] | None = None
    ) -> BaseAlgorithm:
        """``algorithm`` on ``env`` with the run's seed, device and verbosity and the constructor arguments
        ``kwargs`` (default: the job's)."""
        arguments = self.kwargs if kwargs is None else kwargs
        return algorithm(env=env, seed=self.config.seed, device=self.config.device, verbose=self.verbose, **arguments)


def train_sb3_model(
    job: TrainingJob,
    build: Callable[[], BaseAlgorithm],
    evaluation: BaseCallback,
    checkpoint_at: str = "episode_end",
) -> BaseAlgorithm:
    """Train an SB3 algorithm in ``job.run_dir``, checkpointing every ``save_freq`` environment steps at a
    safe point (``checkpoint_at``); a resume rebuilds the model with ``build`` and takes only the zip's
    JSON counters and tensors (:func:`sb3_pearl.common.safe_storage.restore_from_zip`)."""
    return learn_in_run_folder(
        job.run_dir,
        make_model=build,
        load_model=lambda path: restore_from_zip(build(), path),
        evaluation=evaluation,
        make_saver=lambda rng_states, run_files: StepCheckpointCallback(
            job.run_dir / CHECKPOINT_DIR, job.config.save_freq, rng_states, at=checkpoint_at, run_files=run_files
        ),
        n_timesteps=job.config.n_timesteps,
        resume=job.resume,
        progress=job.progress,
        verbose=job.verbose,
        callbacks=job.callbacks,
    )
