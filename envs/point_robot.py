"""Point robot: PEARL's 2-D navigation sanity task (ENVIRONMENTS.md section 1)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import config as checks
from envs.rendering import Canvas, check_render_mode


class PointRobotEnv(gym.Env):
    """A point in the plane that must reach a goal it cannot see.

    The task is the goal position; the policy only observes its own position, so it must infer the goal
    from rewards. This is the meta-RL sanity task of the PEARL paper.

    **Observation** ``Box(-inf, inf, (2,))``: the point's position (x, y).

    **Action** ``Box(-1, 1, (2,))``: the displacement, scaled by ``max_step`` (0.1) per axis.

    **Reward**: minus the Euclidean distance from the position after the move to the goal.
    ``info["reward_components"]["distance"]`` holds that distance.

    **Episode end**: never terminates; ``gym.make`` truncates after 20 steps.

    **Task**: the goal, a float array of shape (2,); ``sample_tasks`` draws goals uniformly in
    ``[-goal_range, goal_range]^2``. The start position is uniform in ``[-start_range, start_range]^2``.

    :param max_step: largest displacement per axis and step.
    :param start_range: half-width of the square of start positions.
    :param goal_range: half-width of the square of goals drawn by ``sample_tasks``.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        max_step: float = 0.1,
        start_range: float = 1.0,
        goal_range: float = 1.0,
        render_mode: str | None = None,
    ):
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.max_step = checks.finite_number("max_step", max_step, 0, low_open=True)
        self.start_range = checks.finite_number("start_range", start_range, 0, low_open=True)
        self.goal_range = checks.finite_number("goal_range", goal_range, 0, low_open=True)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._goal = np.zeros(2)
        self._position = np.zeros(2)

    # -- task protocol -------------------------------------------------------------------------------
    def sample_tasks(self, n: int, seed: int) -> list[np.ndarray]:
        """Draw ``n`` goals uniformly in the goal square; a pure function of ``seed``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        goals = np.random.default_rng(seed).uniform(-self.goal_range, self.goal_range, size=(n, 2))
        return list(goals)

    def set_task(self, task: np.ndarray) -> None:
        """Set the goal for the following episodes (it persists across ``reset``)."""
        goal = np.asarray(task, dtype=np.float64)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"A point-robot task is a finite goal of shape (2,), got {task!r}.")
        self._goal = goal.copy()

    def get_task(self) -> np.ndarray:
        """Return a copy of the current goal."""
        return self._goal.copy()

    task_encoding_size = 2

    def encode_task(self, task: np.ndarray) -> np.ndarray:
        """The task as a fixed-length vector for an oracle policy: the goal (x, y)."""
        return np.asarray(task, dtype=np.float32).reshape(2)

    # -- dynamics -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._position = self.np_random.uniform(-self.start_range, self.start_range, size=2)
        return self._position.astype(np.float32), {}

    def step(self, action: np.ndarray):
        displacement = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * self.max_step
        self._position = self._position + displacement
        distance = float(np.hypot(*(self._position - self._goal)))
        info = {"reward_components": {"distance": distance}}
        return self._position.astype(np.float32), -distance, False, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        extent = max(self.start_range, self.goal_range) + 0.5
        canvas = Canvas(width=256, height=256, x_range=(-extent, extent), y_range=(-extent, extent))
        canvas.rectangle((-self.goal_range, -self.goal_range), (self.goal_range, self.goal_range), (220, 220, 220))
        canvas.disc(self._goal, 0.06, (40, 160, 40))
        canvas.disc(self._position, 0.04, (30, 60, 200))
        return canvas.image
