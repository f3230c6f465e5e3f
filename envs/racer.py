"""Racer: a constant-speed car on a torus that must keep preferred distances to three markers (ENVIRONMENTS.md 2)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import config as checks
from envs.rendering import Canvas, check_render_mode

MARKERS = ((0.25, 0.75), (0.75, 0.75), (0.5, 0.25))
MAX_TORUS_DISTANCE = float(np.sqrt(0.5))  # half the unit square's diagonal: the farthest two points can be

TaskDict = dict[str, np.ndarray]


def torus_delta(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-axis shortest wrapped difference ``|a - b|`` on the unit torus, in [0, 0.5] (broadcasts)."""
    delta = np.abs(a - b) % 1.0
    return np.minimum(delta, 1.0 - delta)


def torus_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest wrapped Euclidean distance on the unit torus between points ``a`` and ``b`` (last axis 2)."""
    delta = torus_delta(a, b)
    return np.sqrt(np.sum(delta * delta, axis=-1))


def racer_reward(distances: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """The racer task reward ``(1/K) sum_k max_j exp(-(d_k - mu_kj)^2 / sigma_kj)``.

    :param distances: marker distances, shape ``(..., K)``.
    :param mu: preferred distances, shape ``(K, J)``; unused components must repeat a used one (the max
        ignores duplicates), which is how :class:`RacerEnv` pads markers with a single component.
    :param sigma: widths, shape ``(K, J)``.
    :return: rewards, shape ``(...)``.
    """
    bumps = np.exp(-((distances[..., None] - mu) ** 2) / sigma)
    return bumps.max(axis=-1).mean(axis=-1)


class RacerEnv(gym.Env):
    """A car driving at constant speed on the unit torus; each task prefers its own distances to three markers.

    The car can only steer. The reward of a task is high when the car's wrapped distance to each marker is
    near one of that marker's preferred distances ``mu_kj`` (one or two per marker), so a good policy drives
    circles or figure-eights that trace those rings. The task is hidden: the policy sees only its own pose.

    **Observation** ``Box(0, 1, (120,))``:

    | index    | meaning                                                                                   |
    |----------|-------------------------------------------------------------------------------------------|
    | 0-99     | position RBFs: ``exp(-d^2 / (2 * 0.1^2))`` with wrapped distance ``d`` to the centres     |
    |          | ``((i + 0.5) / 10, (j + 0.5) / 10)``, flattened as ``10 * i + j`` (i along x, j along y)   |
    | 100-119  | heading RBFs: ``exp(-c^2 / (2 * (2 pi / 20)^2))``, ``c`` the circular distance to 2 pi k / 20|

    **Action** ``Box(-1, 1, (1,))``: the turn; the heading changes by ``turn_rate * a`` (0.4 rad).

    **Dynamics**: ``theta += turn_rate * a``, then ``p = (p + speed * (cos theta, sin theta)) mod 1``.

    **Reward**: ``(1/3) sum_k max_j exp(-(d_k - mu_kj)^2 / sigma_kj)``, in [0, 1], with ``d_k`` the wrapped
    distance to marker ``k``. ``info["reward_components"]["distances"]`` holds ``d`` (shape (3,)) and
    ``info["reward_components"]["marker_rewards"]`` the three per-marker maxima.

    **Episode end**: never terminates; ``gym.make`` truncates after 200 steps.

    **Task**: a dict with ``"mu"`` and ``"sigma"`` (float arrays of shape (3, max_components)) and
    ``"n_components"`` (int array of shape (3,)); only the first ``n_components[k]`` entries of row ``k`` are
    used. ``sample_tasks`` draws ``n_k`` uniformly in ``{1, ..., max_components}``, ``mu ~ U(mu_range)`` and
    ``sigma ~ U(sigma_range)``. The task persists across ``reset``; the start pose is uniform.

    :param speed: distance driven per step.
    :param turn_rate: heading change per step at ``|a| = 1`` (rad).
    :param markers: marker positions in the unit square, shape (K, 2).
    :param max_components: largest number of preferred distances per marker.
    :param mu_range: interval of the preferred distances.
    :param sigma_range: interval of the widths ``sigma_kj`` (the reward divides the squared error by them).
    :param grid_size: position RBFs per axis.
    :param position_rbf_std: standard deviation of the position RBFs.
    :param n_heading_rbfs: number of heading RBFs (their standard deviation is their spacing).
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        speed: float = 0.02,
        turn_rate: float = 0.4,
        markers: tuple[tuple[float, float], ...] | np.ndarray = MARKERS,
        max_components: int = 2,
        mu_range: tuple[float, float] = (0.0, 0.7),
        sigma_range: tuple[float, float] = (0.001, 0.01),
        grid_size: int = 10,
        position_rbf_std: float = 0.1,
        n_heading_rbfs: int = 20,
        render_mode: str | None = None,
    ):
        speed = checks.finite_number("speed", speed, 0, low_open=True)
        turn_rate = checks.finite_number("turn_rate", turn_rate, 0, low_open=True)
        position_rbf_std = checks.finite_number("position_rbf_std", position_rbf_std, 0, low_open=True)
        max_components = checks.integer("max_components", max_components)
        grid_size = checks.integer("grid_size", grid_size)
        n_heading_rbfs = checks.integer("n_heading_rbfs", n_heading_rbfs, 2)
        mu_range = checks.interval(
            "mu_range", mu_range, 0, MAX_TORUS_DISTANCE, why="distances on the unit torus, at most sqrt(1/2)"
        )
        sigma_range = checks.interval("sigma_range", sigma_range, 0, low_open=True)
        markers = np.asarray(markers, dtype=np.float64)
        if markers.ndim != 2 or markers.shape[0] < 1 or markers.shape[1] != 2:
            raise ValueError(f"markers must have shape (K, 2) with K >= 1, got shape {markers.shape}.")
        if np.any(markers < 0) or np.any(markers >= 1):
            raise ValueError(f"markers must lie in the unit square [0, 1)^2, got {markers.tolist()}.")
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.speed = float(speed)
        self.turn_rate = float(turn_rate)
        self.markers = markers
        self.max_components = int(max_components)
        self.mu_range = (float(mu_range[0]), float(mu_range[1]))
        self.sigma_range = (float(sigma_range[0]), float(sigma_range[1]))
        self.grid_size = int(grid_size)
        self.position_rbf_std = float(position_rbf_std)
        self.n_heading_rbfs = int(n_heading_rbfs)
        self.render_mode = render_mode

        n_features = self.grid_size**2 + self.n_heading_rbfs
        self.observation_space = spaces.Box(0.0, 1.0, shape=(n_features,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._grid_centres = (np.arange(self.grid_size) + 0.5) / self.grid_size
        self._heading_centres = 2 * np.pi * np.arange(self.n_heading_rbfs) / self.n_heading_rbfs
        self._position_scale = -0.5 / self.position_rbf_std**2
        self._heading_scale = -0.5 / (2 * np.pi / self.n_heading_rbfs) ** 2
        self._observation = np.zeros(n_features, dtype=np.float32)
        # A (grid, grid) view of the first grid^2 entries, filled in place by the outer product.
        self._position_features = self._observation[: self.grid_size**2].reshape(self.grid_size, self.grid_size)
        self._position = np.zeros(2)
        self._heading = 0.0
        self.set_task(self.sample_tasks(1, seed=0)[0])

    # -- task protocol -------------------------------------------------------------------------------
    def sample_tasks(self, n: int, seed: int) -> list[TaskDict]:
        """Draw ``n`` tasks (preferred marker distances and widths); a pure function of ``seed``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        rng = np.random.default_rng(seed)
        shape = (n, len(self.markers), self.max_components)
        counts = rng.integers(1, self.max_components + 1, size=shape[:2])
        mu = rng.uniform(*self.mu_range, size=shape)
        sigma = rng.uniform(*self.sigma_range, size=shape)
        return [{"mu": mu[i], "sigma": sigma[i], "n_components": counts[i]} for i in range(n)]

    def set_task(self, task: TaskDict) -> None:
        """Set the preferred distances for the following episodes (they persist across ``reset``)."""
        shape = (len(self.markers), self.max_components)
        if not isinstance(task, dict) or set(task) != {"mu", "sigma", "n_components"}:
            raise ValueError(f"A racer task is a dict with keys 'mu', 'sigma', 'n_components', got {task!r}.")
        mu = np.asarray(task["mu"], dtype=np.float64)
        sigma = np.asarray(task["sigma"], dtype=np.float64)
        counts = np.asarray(task["n_components"])
        if mu.shape != shape or sigma.shape != shape or counts.shape != shape[:1]:
            raise ValueError(
                f"A racer task needs 'mu' and 'sigma' of shape {shape} and 'n_components' of shape {shape[:1]}, "
                f"got {mu.shape}, {sigma.shape} and {counts.shape}."
            )
        if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
            raise ValueError("A racer task needs finite 'mu' and finite, positive 'sigma'.")
        if not np.issubdtype(counts.dtype, np.integer) or np.any(counts < 1) or np.any(counts > self.max_components):
            raise ValueError(f"'n_components' must be integers in [1, {self.max_components}], got {counts.tolist()}.")
        self._task = {"mu": mu.copy(), "sigma": sigma.copy(), "n_components": counts.astype(np.int64)}
        # Unused components repeat the first one so that the reward's max over components can be vectorised.
        unused = np.arange(self.max_components) >= counts[:, None]
        self._mu = np.where(unused, mu[:, :1], mu)
        self._neg_inv_sigma = -1.0 / np.where(unused, sigma[:, :1], sigma)

    def get_task(self) -> TaskDict:
        """Return a copy of the current task."""
        return {key: value.copy() for key, value in self._task.items()}

    @property
    def task_encoding_size(self) -> int:
        """Length of :meth:`encode_task`: (used, mu, sigma) per marker and component slot."""
        return 3 * len(self.markers) * self.max_components

    def encode_task(self, task: TaskDict) -> np.ndarray:
        """The task as a fixed-length vector for an oracle policy.

        Per marker (in marker order), ``max_components`` slots of ``(1, mu, sigma)`` for the used
        components sorted by ``mu`` (the reward is a maximum over them, so their order carries nothing),
        then ``(0, 0, 0)`` for each unused slot.
        """
        mu, sigma = np.asarray(task["mu"]), np.asarray(task["sigma"])
        slots = np.zeros((len(self.markers), self.max_components, 3), dtype=np.float32)
        for marker, count in enumerate(np.asarray(task["n_components"])):
            order = np.argsort(mu[marker, :count])
            slots[marker, :count] = np.stack([np.ones(count), mu[marker, order], sigma[marker, order]], axis=1)
        return slots.reshape(-1)

    # -- dynamics -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._position = self.np_random.uniform(0.0, 1.0, size=2)
        self._heading = float(self.np_random.uniform(0.0, 2 * np.pi))
        return self._observe(), {}

    def step(self, action: np.ndarray):
        turn = min(max(float(action[0]), -1.0), 1.0)
        self._heading = (self._heading + self.turn_rate * turn) % (2 * np.pi)
        self._position[0] = (self._position[0] + self.speed * math.cos(self._heading)) % 1.0
        self._position[1] = (self._position[1] + self.speed * math.sin(self._heading)) % 1.0
        # Inline torus_distance: both points lie in [0, 1)^2, so no modulo is needed (hot path).
        delta = np.abs(self._position - self.markers)
        np.minimum(delta, 1.0 - delta, out=delta)
        distances = np.hypot(delta[:, 0], delta[:, 1])
        marker_rewards = np.exp(np.square(distances[:, None] - self._mu) * self._neg_inv_sigma).max(axis=1)
        info = {"reward_components": {"distances": distances, "marker_rewards": marker_rewards}}
        return self._observe(), float(marker_rewards.mean()), False, False, info

    def set_state(self, position: np.ndarray, heading: float) -> np.ndarray:
        """Place the car (for tests and planners) and return the observation of that pose."""
        self._position = np.asarray(position, dtype=np.float64) % 1.0
        self._heading = float(heading) % (2 * np.pi)
        return self._observe()

    def _observe(self) -> np.ndarray:
        # The 2-D Gaussian of a wrapped distance factorises into x and y parts: an outer product of 10 x 10.
        delta = np.abs(self._position[:, None] - self._grid_centres)
        np.minimum(delta, 1.0 - delta, out=delta)
        features = np.exp(self._position_scale * delta * delta)
        np.multiply.outer(features[0], features[1], out=self._position_features)
        circular = np.abs(self._heading - self._heading_centres)
        np.minimum(circular, 2 * np.pi - circular, out=circular)
        self._observation[self.grid_size**2 :] = np.exp(self._heading_scale * circular * circular)
        return self._observation.copy()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(width=300, height=300, x_range=(0.0, 1.0), y_range=(0.0, 1.0), background=(245, 245, 240))
        palette = ((200, 60, 60), (60, 140, 60), (60, 90, 200))
        offsets = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]  # the rings wrap around the torus
        for k, marker in enumerate(self.markers):
            color = palette[k % len(palette)]
            light = tuple(int(c + 0.55 * (255 - c)) for c in color)
            for j in range(int(self._task["n_components"][k])):
                # The band where the marker's bump exceeds half its peak: |d - mu| < sqrt(sigma ln 2).
                width = 2 * np.sqrt(self._task["sigma"][k, j] * np.log(2))
                for dx, dy in offsets:
                    canvas.ring(marker + np.array([dx, dy]), self._task["mu"][k, j], width, light)
                    canvas.ring(marker + np.array([dx, dy]), self._task["mu"][k, j], 0.004, color)
        for k, marker in enumerate(self.markers):
            canvas.disc(marker, 0.025, palette[k % len(palette)])
        nose = self._position + 0.05 * np.array([np.cos(self._heading), np.sin(self._heading)])
        canvas.segment(self._position, nose, 0.012, (20, 20, 20))
        canvas.disc(self._position, 0.018, (20, 20, 20))
        return canvas.image
