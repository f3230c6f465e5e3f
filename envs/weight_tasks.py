"""Task protocol shared by the envs whose tasks are convex weights over named reward components."""

from __future__ import annotations

import numpy as np

# How far from 1 a task's weights may sum (float rounding of a stored or computed task).
CONVEX_TOLERANCE = 1e-6


class ConvexWeightTasks:
    """Mixin: a task is a weight vector over ``task_components``, drawn uniformly on the simplex.

    Subclasses set ``task_components`` (the component names, in weight order) and combine the weights
    stored in ``self._task`` with their reward components.
    """

    task_components: tuple[str, ...]
    _task: np.ndarray

    def sample_tasks(self, n: int, seed: int) -> list[np.ndarray]:
        """Draw ``n`` weight vectors uniformly on the simplex (Dirichlet(1, ..., 1)); a pure function of ``seed``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        return list(np.random.default_rng(seed).dirichlet(np.ones(len(self.task_components)), size=n))

    def set_task(self, task: np.ndarray) -> None:
        """Set the component weights for the following episodes (they persist across ``reset``); a
        ValueError unless they are convex (the reward is their mix of the components)."""
        try:
            weights = np.asarray(task, dtype=np.float64)
        except (TypeError, ValueError):
            weights = np.full(0, np.nan)
        convex = weights.shape == (len(self.task_components),) and bool(np.all(np.isfinite(weights)))
        convex = convex and bool(np.all(weights >= 0)) and abs(float(weights.sum()) - 1.0) <= CONVEX_TOLERANCE
        if not convex:
            raise ValueError(
                f"A {type(self).__name__} task is a convex weight vector of shape ({len(self.task_components)},) "
                f"for {self.task_components} (weights >= 0 that sum to 1), got {task!r}."
            )
        self._task = weights.copy()

    def get_task(self) -> np.ndarray:
        """Return a copy of the weights."""
        return self._task.copy()

    @property
    def task_encoding_size(self) -> int:
        """Length of :meth:`encode_task`: one entry per component."""
        return len(self.task_components)

    def encode_task(self, task: np.ndarray) -> np.ndarray:
        """The task as a fixed-length vector for an oracle policy: the weights themselves."""
        return np.asarray(task, dtype=np.float32).reshape(self.task_encoding_size)
