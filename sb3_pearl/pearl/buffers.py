"""Per-task replay storage for PEARL: RL batches from everything, encoder context from the latest round.

Layout: one ring of ``buffer_size`` slots per task, all tasks in one array ``[n_tasks, buffer_size, dim]``
so that a meta-batch is one vectorised gather. Observations are stored once: slot ``i`` holds the
observation of transition ``i`` and slot ``i + 1`` its next observation. When an episode (or a
collection run) ends, the final next observation gets a slot of its own that starts no transition, so
next observations cost one extra slot per episode instead of a second full copy.

The encoder buffer of a task is a list of slot indices: the transitions of the task's most recent
collection round that were flagged for the encoder. It copies no data.

Memory is allocated with ``np.zeros`` (lazily committed by the OS), so a large per-task capacity only
costs what is written.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import get_device


class MultiTaskSamples(NamedTuple):
    """An RL batch for a meta-batch of tasks; every tensor is ``[tasks, batch, dim]``."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor


class MultiTaskReplayBuffer:
    """Replay buffer with one ring per task and a per-task encoder buffer of the latest round.

    :param buffer_size: capacity in slots *per task* (a transition takes one slot, each episode end one
        more).
    :param observation_space: a ``Box`` observation space (stored flattened).
    :param action_space: a ``Box`` action space (stored flattened, already scaled to [-1, 1]).
    :param n_tasks: number of tasks.
    :param encoder_capacity: most transitions one encoder round may hold per task.
    :param use_next_obs_in_context: whether context transitions include s'.
    :param device: where sampled tensors are put.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        n_tasks: int,
        encoder_capacity: int,
        use_next_obs_in_context: bool = False,
        device: th.device | str = "auto",
    ):
        if buffer_size < 2:
            raise ValueError(f"buffer_size (per task) must be >= 2, got {buffer_size}.")
        if n_tasks < 1:
            raise ValueError(f"n_tasks must be >= 1, got {n_tasks}.")
        self.buffer_size = int(buffer_size)
        self.n_tasks = int(n_tasks)
        self.encoder_capacity = max(int(encoder_capacity), 1)
        self.use_next_obs_in_context = use_next_obs_in_context
        self.observation_space = observation_space
        self.action_space = action_space
        self.obs_dim = int(np.prod(observation_space.shape))
        self.action_dim = int(np.prod(action_space.shape))
        self.device = get_device(device)
        shape = (self.n_tasks, self.buffer_size)
        try:
            self.observations = np.zeros((*shape, self.obs_dim), dtype=np.float32)
        except MemoryError as error:
            gigabytes = self.n_tasks * self.buffer_size * self.obs_dim * 4 / 1e9
            raise MemoryError(
                f"Cannot allocate {gigabytes:.1f} GB of observations for {self.n_tasks} tasks x buffer_size "
                f"{self.buffer_size} x {self.obs_dim} features; lower buffer_size (it is per task)."
            ) from error
        self.actions = np.zeros((*shape, self.action_dim), dtype=np.float32)
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.dones = np.zeros(shape, dtype=np.float32)
        # True where the slot starts a stored transition (its next observation is in the next slot).
        self.is_transition = np.zeros(shape, dtype=bool)
        self.pos = np.zeros(self.n_tasks, dtype=np.int64)
        self.filled = np.zeros(self.n_tasks, dtype=np.int64)
        self.episode_open = np.zeros(self.n_tasks, dtype=bool)
        self.encoder_slots = np.zeros((self.n_tasks, self.encoder_capacity), dtype=np.int64)
        self.encoder_count = np.zeros(self.n_tasks, dtype=np.int64)
        self.slots_since_round_start = np.zeros(self.n_tasks, dtype=np.int64)

    # -- sizes ------------------------------------------------------------------------------------------
    @property
    def context_dim(self) -> int:
        """Features of one context transition: s, a, r and, optionally, s'."""
        return self.obs_dim * (2 if self.use_next_obs_in_context else 1) + self.action_dim + 1

    def sizes(self) -> np.ndarray:
        """Number of stored transitions per task."""
        return self.is_transition.sum(axis=1)

    # -- writing ----------------------------------------------------------------------------------------
    def start_encoder_round(self, task: int) -> None:
        """Empty the task's encoder buffer: the following flagged transitions form its new context pool."""
        self.encoder_count[task] = 0
        self.slots_since_round_start[task] = 0

    def add(
        self,
        task: int,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        terminated: bool,
        episode_end: bool,
        to_encoder: bool,
    ) -> None:
        """Store one transition of ``task``.

        :param terminated: the MDP ended (no bootstrapping); a time-limit truncation is not a termination.
        :param episode_end: the episode or the collection run stops after this transition, so the next
            call starts a new one.
        :param to_encoder: also add the transition to the task's current encoder round.
        """
        capacity = self.buffer_size
        slot = int(self.pos[task])
        if not self.episode_open[task]:
            # A new episode: its first observation needs a slot; within an episode the previous
            # transition already wrote this observation as its next observation.
            self.observations[task, slot] = np.asarray(obs, dtype=np.float32).reshape(-1)
        next_slot = (slot + 1) % capacity
        self.actions[task, slot] = np.asarray(action, dtype=np.float32).reshape(-1)
        self.rewards[task, slot] = reward
        self.dones[task, slot] = float(terminated)
        self.is_transition[task, slot] = True
        self.observations[task, next_slot] = np.asarray(next_obs, dtype=np.float32).reshape(-1)
        self.is_transition[task, next_slot] = False
        if to_encoder:
            count = int(self.encoder_count[task])
            if count >= self.encoder_capacity:
                raise ValueError(
                    f"The encoder round of task {task} exceeds its capacity of {self.encoder_capacity} transitions; "
                    "call start_encoder_round() before each collection round or raise encoder_capacity."
                )
            self.encoder_slots[task, count] = slot
            self.encoder_count[task] = count + 1
        advance = 2 if episode_end else 1
        self.slots_since_round_start[task] += advance
        if self.encoder_count[task] > 0 and self.slots_since_round_start[task] >= capacity:
            raise ValueError(
                f"One collection round of task {task} wrote {self.slots_since_round_start[task]} slots, which "
                f"overwrites its own encoder context; buffer_size per task ({capacity}) must exceed the steps "
                "of a round plus one slot per episode."
            )
        self.pos[task] = (slot + advance) % capacity
        self.filled[task] = min(capacity, self.filled[task] + advance)
        self.episode_open[task] = not episode_end

    def end_episode(self, task: int) -> None:
        """Close the task's open episode after its last stored transition, if one is open: its next
        observation keeps its slot, and the next :meth:`add` starts a new episode. For a collection that
        stops between steps (a callback's stop, an interrupt), so that the next episode's first transition
        does not take the stopped episode's last observation as its own."""
        if not self.episode_open[task]:
            return
        self.pos[task] = (self.pos[task] + 1) % self.buffer_size
        self.filled[task] = min(self.buffer_size, self.filled[task] + 1)
        self.slots_since_round_start[task] += 1
        self.episode_open[task] = False

    # -- sampling ---------------------------------------------------------------------------------------
    def _gather(self, array: np.ndarray, tasks: np.ndarray, slots: np.ndarray) -> th.Tensor:
        flat = array.reshape(self.n_tasks * self.buffer_size, *array.shape[2:])
        values = flat[(tasks[:, None] * self.buffer_size + slots).ravel()]
        return th.as_tensor(values.reshape(*slots.shape, *array.shape[2:]), device=self.device)

    def _check_tasks(self, tasks: np.ndarray, counts: np.ndarray, what: str) -> None:
        empty = tasks[counts[tasks] == 0]
        if empty.size:
            raise ValueError(f"Cannot sample {what} for tasks {empty.tolist()}: they hold no transitions yet.")

    def sample_slots(self, tasks: np.ndarray, batch_size: int) -> np.ndarray:
        """Uniform slot indices ``[tasks, batch_size]`` among each task's stored transitions."""
        tasks = np.asarray(tasks, dtype=np.int64)
        # ``filled`` (not ``sizes()``, a pass over the whole ring) is enough: every write stores a transition.
        self._check_tasks(tasks, self.filled, "an RL batch")
        high = np.broadcast_to(self.filled[tasks, None], (len(tasks), batch_size))
        slots = np.random.randint(0, high)
        # Slots that only hold a final next observation start no transition: redraw them (rejection
        # sampling keeps the draw uniform over transitions; they are one slot per episode).
        invalid = ~self.is_transition[tasks[:, None], slots]
        while invalid.any():
            slots[invalid] = np.random.randint(0, high[invalid])
            invalid = ~self.is_transition[tasks[:, None], slots]
        return slots

    def sample(self, tasks: np.ndarray, batch_size: int) -> MultiTaskSamples:
        """An RL batch of ``batch_size`` transitions per task, drawn from all of the task's data."""
        tasks = np.asarray(tasks, dtype=np.int64)
        slots = self.sample_slots(tasks, batch_size)
        next_slots = (slots + 1) % self.buffer_size
        return MultiTaskSamples(
            observations=self._gather(self.observations, tasks, slots),
            actions=self._gather(self.actions, tasks, slots),
            next_observations=self._gather(self.observations, tasks, next_slots),
            rewards=self._gather(self.rewards, tasks, slots).unsqueeze(-1),
            dones=self._gather(self.dones, tasks, slots).unsqueeze(-1),
        )

    def sample_context(self, tasks: np.ndarray, n_transitions: int) -> th.Tensor:
        """Context ``[tasks, n_transitions, context_dim]`` drawn (with replacement) from each task's
        encoder buffer, i.e. from its most recent collection round."""
        tasks = np.asarray(tasks, dtype=np.int64)
        self._check_tasks(tasks, self.encoder_count, "context")
        picks = np.random.randint(0, np.broadcast_to(self.encoder_count[tasks, None], (len(tasks), n_transitions)))
        slots = self.encoder_slots[tasks[:, None], picks]
        return self.context_from_slots(tasks, slots)

    def context_from_slots(self, tasks: np.ndarray, slots: np.ndarray) -> th.Tensor:
        """Context transitions (s, a, r[, s']) of the given slots, ``[tasks, slots, context_dim]``."""
        parts = [
            self._gather(self.observations, tasks, slots),
            self._gather(self.actions, tasks, slots),
            self._gather(self.rewards, tasks, slots).unsqueeze(-1),
        ]
        if self.use_next_obs_in_context:
            parts.append(self._gather(self.observations, tasks, (slots + 1) % self.buffer_size))
        return th.cat(parts, dim=-1)

    # -- storing as arrays (checkpoints, no pickle): only the written part of the rings ----------------
    _BOOKKEEPING_ARRAYS = ("pos", "filled", "episode_open", "encoder_slots", "encoder_count", "slots_since_round_start")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Everything the buffer holds, as arrays, for an ``.npz`` that :meth:`load_state_arrays` reads back
        into a buffer built with the same arguments: each ring's written slots only, task after task
        (``[sum of filled, ...]``; ``filled`` says where each task's part ends), so that a checkpoint of
        many tasks costs what they collected, not tasks times the fullest task."""
        arrays = {
            name: np.concatenate([getattr(self, name)[task, :count] for task, count in enumerate(self.filled)])
            for name in self._RING_ARRAYS
        }
        arrays.update({name: getattr(self, name) for name in self._BOOKKEEPING_ARRAYS})
        arrays["layout"] = np.array(
            [self.n_tasks, self.buffer_size, self.obs_dim, self.action_dim, self.encoder_capacity]
        )
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Take over :meth:`state_arrays` of a buffer of the same layout (tasks, capacity, dims), into this
        freshly built (empty) buffer: slots beyond each task's stored part are left as they are, so that
        the lazily allocated rings are not touched where nothing was collected.

        :raises ValueError: if the arrays come from a buffer of another layout, or are incomplete.
        """
        expected = {"layout", *self._RING_ARRAYS, *self._BOOKKEEPING_ARRAYS}
        if set(arrays) != expected:
            raise ValueError(f"A buffer's arrays are {sorted(expected)}; got {sorted(arrays)}.")
        layout = [self.n_tasks, self.buffer_size, self.obs_dim, self.action_dim, self.encoder_capacity]
        if arrays["layout"].tolist() != layout:
            raise ValueError(
                f"The stored buffer has (tasks, buffer_size, obs dim, action dim, encoder capacity) = "
                f"{tuple(arrays['layout'].tolist())}, this model's {tuple(layout)}."
            )
        filled = arrays["filled"].astype(np.int64)
        if filled.shape != (self.n_tasks,) or filled.min(initial=0) < 0 or filled.max(initial=0) > self.buffer_size:
            raise ValueError(
                f"The stored fill counts {filled.tolist()} do not fit {self.n_tasks} rings of {self.buffer_size}."
            )
        ends = np.cumsum(filled)
        for name in self._RING_ARRAYS:
            stored, ring = arrays[name], getattr(self, name)
            if stored.shape != (int(ends[-1]), *ring.shape[2:]) or stored.dtype != ring.dtype:
                raise ValueError(
                    f"The stored {name} has shape {stored.shape} ({stored.dtype}); {int(ends[-1])} slots of "
                    f"{ring.shape[2:]} ({ring.dtype}) were expected."
                )
            for task, (start, end) in enumerate(zip(ends - filled, ends, strict=True)):
                ring[task, : end - start] = stored[start:end]
        for name in self._BOOKKEEPING_ARRAYS:
            current = getattr(self, name)
            if arrays[name].shape != current.shape:
                raise ValueError(f"The stored {name} has shape {arrays[name].shape}, this buffer's {current.shape}.")
            setattr(self, name, arrays[name].astype(current.dtype))

    # -- pickling: only the written part of the rings --------------------------------------------------
    _RING_ARRAYS = ("observations", "actions", "rewards", "dones", "is_transition")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        used = int(self.filled.max()) if self.n_tasks else 0
        for name in self._RING_ARRAYS:
            state[name] = np.ascontiguousarray(state[name][:, :used])
        return state

    def __setstate__(self, state: dict) -> None:
        for name in self._RING_ARRAYS:
            stored = state[name]
            full = np.zeros((stored.shape[0], state["buffer_size"], *stored.shape[2:]), dtype=stored.dtype)
            full[:, : stored.shape[1]] = stored
            state[name] = full
        self.__dict__.update(state)
