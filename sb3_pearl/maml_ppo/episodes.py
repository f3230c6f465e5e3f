"""MAML-PPO's episode batch: the episodes of several tasks, padded into ``[tasks, episodes, steps, ...]`` tensors."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch as th


@dataclass
class EpisodeBatch:
    """Episodes of several tasks, padded to ``[tasks, episodes, steps, ...]``.

    ``mask`` is 1 on the steps taken; padding steps (after an episode's end, or whole padding episodes) are 0.
    ``log_probs`` are the log-probabilities of the actions under the policy that collected them.
    """

    observations: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    log_probs: th.Tensor
    mask: th.Tensor

    def flat(self, tensor: th.Tensor) -> th.Tensor:
        """``tensor`` with its episode and step axes merged: ``[tasks, episodes * steps, ...]``."""
        return tensor.flatten(1, 2)

    def episode_returns(self) -> th.Tensor:
        """The undiscounted return of every real episode, all tasks together."""
        returns = (self.rewards * self.mask).sum(dim=-1)
        return returns[self.mask[..., 0] > 0]

    def episode_lengths(self) -> th.Tensor:
        """The length of every real episode, all tasks together."""
        lengths = self.mask.sum(dim=-1)
        return lengths[lengths > 0]


def stack_episodes(tasks: Sequence[Sequence[dict[str, np.ndarray]]], device: th.device) -> EpisodeBatch:
    """Pad per-task lists of episodes (dicts of ``observations``, ``actions``, ``rewards``, ``log_probs``)."""
    n_episodes = max(len(episodes) for episodes in tasks)
    n_steps = max(len(episode["rewards"]) for episodes in tasks for episode in episodes)
    first = tasks[0][0]
    shape = (len(tasks), n_episodes, n_steps)
    arrays = {
        "observations": np.zeros(shape + first["observations"].shape[1:], dtype=np.float32),
        "actions": np.zeros(shape + first["actions"].shape[1:], dtype=np.float32),
        "rewards": np.zeros(shape, dtype=np.float32),
        "log_probs": np.zeros(shape, dtype=np.float32),
        "mask": np.zeros(shape, dtype=np.float32),
    }
    for task, episodes in enumerate(tasks):
        for index, episode in enumerate(episodes):
            length = len(episode["rewards"])
            for key in ("observations", "actions", "rewards", "log_probs"):
                arrays[key][task, index, :length] = episode[key]
            arrays["mask"][task, index, :length] = 1.0
    return EpisodeBatch(**{key: th.as_tensor(value, device=device) for key, value in arrays.items()})
