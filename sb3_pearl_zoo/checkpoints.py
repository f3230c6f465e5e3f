"""Checkpoints that a killed run resumes from: model, replay buffer (off-policy) and random states.

A PEARL checkpoint is taken at the end of an iteration (after its evaluation and its log row), where no
episode is in flight: every collection round resets the env. (The multi-task SACs checkpoint at an
episode end, RL2 at a rollout start, after the previous rollout's update; SB3 resets their env when
learning restarts, so their resumed runs continue from the checkpoint without being step-for-step the
uninterrupted run.) It holds the model zip
(networks, optimizers, counters such as ``num_timesteps``, ``n_iterations`` and ``_n_updates``), the
replay buffer and the states of every random generator that training draws from (Python, NumPy's global
generator, torch, the training env's ``np_random``, RL2's task draws), all as data: the buffer as ``.npz`` arrays, the
random states as JSON, so that resuming unpickles nothing. Restoring the generators after ``learn()``'s own
setup makes a resumed run take the same steps as an uninterrupted one. Writes go to a temporary folder
that replaces the previous checkpoint only when complete, so a kill during the write leaves the previous
checkpoint intact. Each checkpoint also keeps copies of the run's logs (``evaluations.npz``,
``progress.csv``) as they were when it was taken, which a resume puts back.
"""

from __future__ import annotations

import json
import pathlib
import random
import shutil
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_pearl.common.atomic_files import replaced_on_success
from sb3_pearl.common.callbacks import IterationCallback
from sb3_pearl.common.guards import check_finite_model
from sb3_pearl.common.safe_storage import rng_states_from_plain, rng_states_to_plain, save_buffer, write_json

CHECKPOINT_DIR = "checkpoint"
MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.npz"  # arrays only (safe_storage.save_buffer): loading unpickles nothing
RNG_FILE = "rng_states.json"


# Generators that wrappers keep besides the env's own ``np_random``: RL2's trial wrapper draws each trial's
# task with ``task_rng`` (sb3_pearl.rl2.trial).
WRAPPER_GENERATORS = ("task_rng",)


def wrapper_generators(env: VecEnv, name: str) -> list[np.random.Generator] | None:
    """Each sub-env's generator ``name`` (found through its wrappers), or None where the envs have none."""
    return env.get_attr(name) if env.has_attr(name) else None


def capture_rng_states(env: VecEnv | None) -> dict[str, Any]:
    """The states of Python's, NumPy's and torch's global generators, of each sub-env's ``np_random`` and
    of the wrappers' generators (:data:`WRAPPER_GENERATORS`)."""
    states: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": th.get_rng_state(),
        "cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else None,
        "envs": None,
        "wrappers": {},
    }
    if env is not None:
        states["envs"] = [generator.bit_generator.state for generator in env.get_attr("np_random")]
        for name in WRAPPER_GENERATORS:
            if (generators := wrapper_generators(env, name)) is not None:
                states["wrappers"][name] = [generator.bit_generator.state for generator in generators]
    return states


def restore_rng_states(states: dict[str, Any], env: VecEnv | None) -> None:
    """Put back the generator states of :func:`capture_rng_states`."""
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    th.set_rng_state(states["torch"])
    if states["cuda"] is not None and th.cuda.is_available():
        th.cuda.set_rng_state_all(states["cuda"])
    if env is not None and states["envs"] is not None:
        for index, state in enumerate(states["envs"]):
            generator = env.get_attr("np_random", indices=[index])[0]
            generator.bit_generator.state = state
    if env is not None:
        for name, generator_states in states.get("wrappers", {}).items():
            for index, state in enumerate(generator_states):
                env.get_attr(name, indices=[index])[0].bit_generator.state = state


def save_checkpoint(model: BaseAlgorithm, folder: str | pathlib.Path, run_files: Sequence[pathlib.Path] = ()) -> None:
    """Write model, replay buffer (off-policy models), random states and copies of ``run_files`` (the
    run's evaluation log and ``progress.csv`` as they are now, for :func:`restore_run_files`) to
    ``folder``, replacing an older checkpoint whole. A model with non-finite parameters is refused."""
    folder = pathlib.Path(folder)
    partial = folder.with_name(folder.name + ".partial")
    previous = folder.with_name(folder.name + ".previous")
    shutil.rmtree(partial, ignore_errors=True)
    check_finite_model(model, f"the checkpoint {folder}")
    partial.mkdir(parents=True)
    model.save(partial / MODEL_FILE)
    if isinstance(model, OffPolicyAlgorithm):
        save_buffer(model.replay_buffer, partial / BUFFER_FILE)
    write_json(partial / RNG_FILE, rng_states_to_plain(capture_rng_states(model.get_env())))
    for path in run_files:
        if path.is_file():
            shutil.copy2(path, partial / path.name)
    if folder.exists():
        shutil.rmtree(previous, ignore_errors=True)
        folder.rename(previous)
    partial.rename(folder)
    shutil.rmtree(previous, ignore_errors=True)


def find_checkpoint(folder: str | pathlib.Path, with_buffer: bool = True) -> pathlib.Path | None:
    """The complete checkpoint in ``folder`` (or the previous one, if a replacement was interrupted);
    ``with_buffer=False`` for on-policy models, whose checkpoints hold no replay buffer."""
    folder = pathlib.Path(folder)
    needed = (MODEL_FILE, BUFFER_FILE, RNG_FILE) if with_buffer else (MODEL_FILE, RNG_FILE)
    for candidate in (folder, folder.with_name(folder.name + ".previous")):
        if all((candidate / name).is_file() for name in needed):
            return candidate
    return None


def restore_run_files(checkpoint: pathlib.Path, run_dir: pathlib.Path, names: Sequence[str]) -> list[str]:
    """Put the checkpoint's copies of the run files ``names`` back into ``run_dir`` (each renamed into
    place), so that a resumed run continues its logs exactly as they were at the checkpoint, whatever a
    kill after it did to them. Returns the names restored (a checkpoint written before copies existed
    has none; the logs are then truncated instead)."""
    restored = []
    for name in names:
        if (checkpoint / name).is_file():
            with replaced_on_success(run_dir / name) as partial:
                shutil.copy2(checkpoint / name, partial)
            restored.append(name)
    return restored


def load_rng_states(folder: str | pathlib.Path) -> dict[str, Any]:
    """The random states stored in a checkpoint folder."""
    return rng_states_from_plain(json.loads((pathlib.Path(folder) / RNG_FILE).read_text()))


class ResumableCheckpointCallback(IterationCallback):
    """Checkpoint every ``save_freq`` iterations; on a resumed run, restore the random states first.

    :param folder: the checkpoint folder (replaced whole at every checkpoint).
    :param save_freq: iterations between checkpoints (0: never).
    :param rng_states: random states to restore when training starts (from the checkpoint resumed).
    :param run_files: files of the run folder each checkpoint keeps a copy of (its logs).
    """

    def __init__(
        self,
        folder: str | pathlib.Path,
        save_freq: int,
        rng_states: dict[str, Any] | None = None,
        run_files: Sequence[pathlib.Path] = (),
    ):
        super().__init__()
        self.run_files = tuple(run_files)
        if save_freq < 0:
            raise ValueError(f"save_freq must be >= 0 (iterations; 0 disables checkpoints), got {save_freq}.")
        self.folder = pathlib.Path(folder)
        self.save_freq = save_freq
        self.rng_states = rng_states

    def _on_training_start(self) -> None:
        # learn() has reset the env and seeded nothing after this point, so the restored states hold.
        if self.rng_states is not None:
            restore_rng_states(self.rng_states, self.model.get_env())
            self.rng_states = None

    def _on_iteration_logged(self) -> None:
        # After the iteration's evaluation and log row, so that a resumed run repeats neither.
        if self.save_freq > 0 and self.model.n_iterations % self.save_freq == 0:
            save_checkpoint(self.model, self.folder, self.run_files)


class StepCheckpointCallback(ResumableCheckpointCallback):
    """Checkpoint once every ``save_freq`` environment steps (0: never), at the first safe point after
    them: an episode end (``at="episode_end"``, off-policy SB3 algorithms) or a rollout start
    (``at="rollout_start"``, on-policy ones: SB3 trains on a rollout after its ``on_rollout_end``, so only
    at the next rollout's start do the weights hold every collected rollout; a checkpoint at the rollout's
    end would keep the weights from before its update, and a resume would lose the update, since the
    rollout buffer is not saved)."""

    SAFE_POINTS = ("episode_end", "rollout_start")

    def __init__(
        self,
        folder: str | pathlib.Path,
        save_freq: int,
        rng_states: dict[str, Any] | None = None,
        at: str = "episode_end",
        run_files: Sequence[pathlib.Path] = (),
    ):
        super().__init__(folder, save_freq, rng_states, run_files)
        if at not in self.SAFE_POINTS:
            raise ValueError(f"Unknown checkpoint point {at!r}; allowed: {', '.join(self.SAFE_POINTS)}.")
        self.at = at
        self.next_save = save_freq

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._schedule_next()

    def _schedule_next(self) -> None:
        if self.save_freq > 0:
            self.next_save = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _save_if_due(self) -> None:
        if self.save_freq > 0 and self.num_timesteps >= self.next_save:
            save_checkpoint(self.model, self.folder, self.run_files)
            self._schedule_next()

    def _on_step(self) -> bool:
        if self.at == "episode_end" and bool(self.locals["dones"][0]):
            self._save_if_due()
        return True

    def _on_rollout_start(self) -> None:
        if self.at == "rollout_start":
            self._save_if_due()

    def _on_iteration_logged(self) -> None:
        pass  # SB3 algorithms have no PEARL iterations
