"""Non-finite guards: stop training at the first NaN or infinity, with what, where and when.

A reward of NaN or 1e30 from an env, or a loss that overflows, would otherwise train on silently and end
in a model whose every weight is NaN (saved over the last good checkpoint, exit 0). The checks here are
cheap: the collected rewards and observations are small NumPy arrays checked as they arrive, the losses
are checked on the device and read once per :meth:`train` call (one synchronisation per iteration), and
the parameters once before a model is written.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback


class NonFiniteError(FloatingPointError):
    """Training met a NaN or infinite value (or a model to be saved holds one)."""


def check_finite_transitions(
    what: dict[str, np.ndarray],
    tasks: Sequence[Any] | Callable[[], Sequence[Any]],
    timestep: int,
    source: str = "the env",
) -> None:
    """Raise :class:`NonFiniteError` if an array of ``what`` (``{"reward": [n_envs], "observation":
    [n_envs, ...]}``) holds a NaN or infinity; row ``j`` belongs to ``tasks[j]`` (``tasks`` may be a
    function, called only when something is wrong)."""
    for name, values in what.items():
        values = np.asarray(values)
        if np.isfinite(values).all():
            continue
        rows = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if rows.any():
            row = int(np.flatnonzero(rows)[0])
            tasks = tasks() if callable(tasks) else tasks
            raise NonFiniteError(
                f"A non-finite {name} ({_first_bad(values[row])}) came from {source} on task {tasks[row]!r} "
                f"(sub-env {row}) at timestep {timestep}; training stopped before storing it. Check the "
                "env's reward and observation code (or wrap it to clip them)."
            )


def _first_bad(values: np.ndarray) -> str:
    flat = np.asarray(values, dtype=np.float64).ravel()
    index = int(np.flatnonzero(~np.isfinite(flat))[0])
    return f"{flat[index]}" if flat.size == 1 else f"{flat[index]} at index {index}"


# What usually makes a loss non-finite, as LossWatch's error says it.
OFF_POLICY_CAUSES = (
    "Usual causes: rewards too large for reward_scale (the critic targets overflow), a learning rate too high, "
    "or non-finite values from the env."
)
POLICY_GRADIENT_CAUSES = (
    "Usual causes: learning_rate or inner_lr too high (the inner step overshoots), or non-finite values from the env."
)


class LossWatch:
    """Tracks, on the device, the first gradient step at which each named loss was non-finite.

    ``update(step, values)`` costs a few tiny tensor operations and no synchronisation; ``check()``
    reads the result once and raises for the earliest non-finite loss.
    """

    def __init__(self, names: Sequence[str], device: th.device, causes: str = OFF_POLICY_CAUSES):
        self.names = list(names)
        self.causes = causes
        self.first_bad = th.full((len(self.names),), -1, dtype=th.long, device=device)

    def update(self, step: int, values: Iterable[th.Tensor]) -> None:
        stacked = th.stack([value.detach().float().reshape(()) for value in values])
        newly_bad = ~th.isfinite(stacked) & (self.first_bad < 0)
        self.first_bad = th.where(newly_bad, th.full_like(self.first_bad, step), self.first_bad)

    def check(self, first_update: int, timestep: int) -> None:
        """Raise :class:`NonFiniteError` naming the earliest non-finite loss; ``first_update`` is the
        global update number of step 0, ``timestep`` the environment steps collected so far."""
        first_bad = self.first_bad.tolist()
        bad = [(step, name) for step, name in zip(first_bad, self.names, strict=True) if step >= 0]
        if bad:
            step = min(step for step, _ in bad)
            found = [name for bad_step, name in bad if bad_step == step]
            names = found[0] if len(found) == 1 else ", the ".join(found[:-1]) + " and the " + found[-1]
            raise NonFiniteError(
                f"The {names} became non-finite at gradient step {first_update + step} (timestep {timestep}); "
                f"training stopped, and no model was saved from this iteration on. {self.causes}"
            )


def non_finite_parameters(model: BaseAlgorithm) -> list[str]:
    """Names of the model's parameters (in ``get_parameters()``) that hold a NaN or infinity."""
    bad = []
    for owner, state in model.get_parameters().items():
        for name, value in state.items():
            if isinstance(value, th.Tensor) and value.is_floating_point() and not bool(th.isfinite(value).all()):
                bad.append(f"{owner}.{name}")
    return bad


def check_finite_model(model: BaseAlgorithm, what: str) -> None:
    """Raise :class:`NonFiniteError` before ``what`` is written if any parameter is non-finite."""
    bad = non_finite_parameters(model)
    if bad:
        shown = ", ".join(bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
        raise NonFiniteError(f"Refusing to write {what}: non-finite values in {shown}.")


class NonFiniteGuardCallback(BaseCallback):
    """For SB3's own algorithms (the SAC baselines, RL2, MAML-PPO): check each step's rewards and new
    observations before they enter the buffer, and the logged training losses at each rollout end."""

    def _on_step(self) -> bool:
        rewards, new_obs = self.locals.get("rewards"), self.locals.get("new_obs")
        if rewards is not None and new_obs is not None and not isinstance(new_obs, dict):
            check_finite_transitions(
                {"reward": rewards, "observation": new_obs}, lambda: self._tasks(len(rewards)), self.num_timesteps
            )
        return True

    def _tasks(self, n: int) -> list[Any]:
        try:
            return list(self.training_env.env_method("get_task"))
        except (AttributeError, NotImplementedError):
            return [f"sub-env {index}" for index in range(n)]

    def _on_rollout_end(self) -> None:
        values = self.model.logger.name_to_value
        for key, value in values.items():
            if key.startswith("train/") and isinstance(value, float) and not np.isfinite(value):
                raise NonFiniteError(
                    f"{key} is {value} at timestep {self.num_timesteps}; training stopped before saving."
                )
