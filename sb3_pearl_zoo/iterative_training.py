"""Training of the iterative meta-learners (the PEARL variants and MAML-PPO) in a run folder.

Both iterate (collect on a few tasks, then update), meta-test every ``eval_freq`` iterations on their
test tasks and checkpoint every ``save_freq`` iterations at an iteration's end, where a resumed run
continues exactly as the uninterrupted one would."""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from typing import TypeVar

from sb3_pearl.common.callbacks import MetaTestCallback
from sb3_pearl.common.safe_storage import restore_from_zip
from sb3_pearl.maml_ppo import MAMLPPO, MAMLEvalCallback
from sb3_pearl.pearl import PEARL
from sb3_pearl.pearl.callbacks import MetaEvalCallback
from sb3_pearl_zoo.checkpoints import CHECKPOINT_DIR, ResumableCheckpointCallback
from sb3_pearl_zoo.config_file import record_resolved
from sb3_pearl_zoo.run_training import learn_in_run_folder
from sb3_pearl_zoo.training_job import TrainingJob

Model = TypeVar("Model", PEARL, MAMLPPO)


def train_pearl(job: TrainingJob) -> PEARL:
    """Meta-train a PEARL variant: ``n_envs`` training tasks collect side by side, and each meta-test runs
    all test tasks side by side (the seeded meta-test's returns do not depend on the width)."""
    config = job.config
    env = config.make_vec_env(config.n_envs)

    def make_model() -> PEARL:
        model = job.build(PEARL, env)
        if config.frozen_encoder is not None:
            model.load_encoder(config.frozen_encoder)
        record_resolved(job.run_dir, model)
        return model

    evaluation = MetaEvalCallback(
        config.make_vec_env(max(1, int(config.hyperparams.get("n_test_tasks", 1)))),
        config.eval_freq,
        n_explore_steps=config.n_explore_steps,
        log_path=str(job.run_dir),
        posterior=config.eval_posterior,
        extra_posteriors=config.eval_also,
        seed=job.eval_seed,
        verbose=job.verbose,
    )
    # PEARL.load unpickles nothing (it rebuilds its pickled entries from their JSON copy).
    return train_iterations(job, make_model, lambda path: PEARL.load(path, env=env, device=config.device), evaluation)


def train_maml_ppo(job: TrainingJob) -> MAMLPPO:
    """Meta-train MAML-PPO; a resume rebuilds it from the config and takes the checkpoint zip's data."""
    config = job.config
    env = config.make_env()

    def make_model() -> MAMLPPO:
        return job.build(MAMLPPO, env)

    evaluation = MAMLEvalCallback(
        config.make_env(),
        config.eval_freq,
        n_explore_steps=config.n_explore_steps,
        log_path=str(job.run_dir),
        seed=job.eval_seed,
        verbose=job.verbose,
    )
    return train_iterations(job, make_model, lambda path: restore_from_zip(make_model(), path), evaluation)


def train_iterations(
    job: TrainingJob,
    make_model: Callable[[], Model],
    load_model: Callable[[pathlib.Path], Model],
    evaluation: MetaTestCallback,
) -> Model:
    """:func:`learn_in_run_folder` with checkpoints every ``save_freq`` iterations."""
    return learn_in_run_folder(  # type: ignore[return-value]
        job.run_dir,
        make_model=make_model,
        load_model=load_model,
        evaluation=evaluation,
        make_saver=lambda rng_states, run_files: ResumableCheckpointCallback(
            job.run_dir / CHECKPOINT_DIR, job.config.save_freq, rng_states, run_files
        ),
        n_timesteps=job.config.n_timesteps,
        resume=job.resume,
        progress=job.progress,
        verbose=job.verbose,
        callbacks=job.callbacks,
    )
