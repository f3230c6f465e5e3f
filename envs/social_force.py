"""A vectorised numpy social force model (Helbing & Molnar 1995) for the humans of social navigation.

Each human ``a`` feels

- a driving force ``(v0_a e_a - v_a) / tau`` toward its goal (``e_a`` the unit direction to the goal);
- a repulsion from every other agent ``b`` (the robot included): ``f_ab = -grad_r V(b)`` with
  ``V(b) = V0 exp(-b / sigma)`` and the ellipse semi-minor axis
  ``2 b = sqrt((|r| + |r - s_b e_b|)^2 - s_b^2)``, ``r = r_a - r_b``, ``s_b = |v_b| dt_b`` the distance ``b``
  covers in the interaction horizon ``dt_b``; the force is weighted by 1 inside ``a``'s field of view
  (``phi`` each side of ``e_a``) and by ``c`` outside it;
- a repulsion from each wall ``f_aW = (U0 / R) exp(-d / R) n`` with ``d`` the distance to the wall and ``n``
  the wall's inward normal.

The gradient is analytic (no finite differences), so one force evaluation is a few dozen numpy operations
on ``(humans, agents, 2)`` arrays, with no per-person loop. ``tests/test_envs_social_navigation.py`` checks
these forces against the ``pysocialforce`` package on the same states.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-9  # guards the norms of coincident points; the speed cap bounds the resulting push


def desired_forces(
    velocities: np.ndarray, directions: np.ndarray, desired_speeds: np.ndarray, relaxation_time: float
) -> np.ndarray:
    """The driving forces ``(v0 e - v) / tau``; shapes (N, 2), (N, 2), (N,) -> (N, 2)."""
    return (desired_speeds[:, None] * directions - velocities) / relaxation_time


def repulsive_forces(
    positions: np.ndarray,
    other_positions: np.ndarray,
    other_directions: np.ndarray,
    other_speeds: np.ndarray,
    strength: float,
    interaction_range: float,
    interaction_horizon: float,
    self_mask: np.ndarray | None = None,
) -> np.ndarray:
    """Unweighted pairwise repulsions ``f_ab = -grad_{r_ab} V0 exp(-b / sigma)``, shape (N, M, 2).

    :param positions: positions ``r_a`` of the N agents that feel the forces, shape (N, 2).
    :param other_positions: positions ``r_b`` of the M agents that repel, shape (M, 2).
    :param other_directions: unit directions of motion ``e_b``, shape (M, 2).
    :param other_speeds: speeds ``|v_b|``, shape (M,).
    :param strength: ``V0`` (m^2/s^2).
    :param interaction_range: ``sigma`` (m).
    :param interaction_horizon: ``dt_b`` (s): the ellipse stretches over ``|v_b| dt_b`` along ``e_b``.
    :param self_mask: bool (N, M), true where ``a`` and ``b`` are the same agent (its force is zeroed).
    """
    r = positions[:, None, :] - other_positions[None, :, :]
    step = (other_speeds * interaction_horizon)[:, None] * other_directions  # s_b e_b, shape (M, 2)
    r_ahead = r - step
    # np.hypot on the two coordinates is the cheapest norm for these tiny arrays (hot path).
    r_norm = np.hypot(r[..., 0], r[..., 1]) + _EPS
    ahead_norm = np.hypot(r_ahead[..., 0], r_ahead[..., 1]) + _EPS
    total = r_norm + ahead_norm
    step_len = other_speeds * interaction_horizon
    b = 0.5 * np.sqrt(np.maximum(total * total - step_len * step_len, 0.0)) + _EPS
    # dV/db = -(V0/sigma) exp(-b/sigma); db/dr = (|r| + |r - s e|) (r/|r| + (r - s e)/|r - s e|) / (4 b).
    magnitude = strength / interaction_range * np.exp(-b / interaction_range) * total / (4.0 * b)
    forces = magnitude[..., None] * (r / r_norm[..., None] + r_ahead / ahead_norm[..., None])
    if self_mask is not None:
        forces[self_mask] = 0.0
    return forces


def field_of_view_weights(
    directions: np.ndarray, forces: np.ndarray, fov_angle: float, out_of_view_weight: float
) -> np.ndarray:
    """Weights 1 where the source of force ``f_ab`` lies within ``fov_angle`` (rad) of ``e_a``, else ``c``.

    The source of a repulsion lies along ``-f_ab``, so the test is ``e_a . (-f_ab) >= |f_ab| cos(phi)``.
    Shapes (N, 2), (N, M, 2) -> (N, M).
    """
    toward_source = -np.einsum("nj,nmj->nm", directions, forces)
    in_view = toward_source >= np.hypot(forces[..., 0], forces[..., 1]) * np.cos(fov_angle)
    return np.where(in_view, 1.0, out_of_view_weight)


def wall_forces(positions: np.ndarray, room_size: np.ndarray, strength: float, wall_range: float) -> np.ndarray:
    """Repulsions ``(U0 / R) exp(-d / R)`` of the four walls of the room ``[0, W] x [0, H]``, shape (N, 2).

    For an axis-aligned wall the nearest point is the foot of the perpendicular, so ``d`` is the
    coordinate distance and the force points along the axis, into the room.
    """
    near = np.exp(-positions / wall_range)  # walls x = 0 and y = 0 push toward +
    far = np.exp(-(room_size - positions) / wall_range)  # walls x = W and y = H push toward -
    return strength / wall_range * (near - far)


class SocialForceModel:
    """Humans moved by the social force model; the other agents (the robot) repel but are not moved.

    :param room_size: (W, H) of the room (m).
    :param time_step: integration step (s).
    :param relaxation_time: ``tau`` of the driving force (s).
    :param repulsion_strength: ``V0`` of the agent repulsion (m^2/s^2).
    :param repulsion_range: ``sigma`` of the agent repulsion (m).
    :param interaction_horizon: ``dt_b`` of the repulsion ellipse (s); ``pysocialforce`` uses its time step.
    :param wall_strength: ``U0`` of the wall repulsion (m^2/s^2).
    :param wall_range: ``R`` of the wall repulsion (m).
    :param fov_angle: half-angle of the field of view (rad).
    :param out_of_view_weight: weight ``c`` of repulsions from outside the field of view.
    :param max_speed_factor: speeds are capped at this factor times the desired speed.
    """

    def __init__(
        self,
        room_size: tuple[float, float],
        time_step: float,
        relaxation_time: float,
        repulsion_strength: float,
        repulsion_range: float,
        interaction_horizon: float,
        wall_strength: float,
        wall_range: float,
        fov_angle: float,
        out_of_view_weight: float,
        max_speed_factor: float,
    ):
        self.room_size = np.asarray(room_size, dtype=np.float64)
        self.time_step = float(time_step)
        self.relaxation_time = float(relaxation_time)
        self.repulsion_strength = float(repulsion_strength)
        self.repulsion_range = float(repulsion_range)
        self.interaction_horizon = float(interaction_horizon)
        self.wall_strength = float(wall_strength)
        self.wall_range = float(wall_range)
        self.fov_angle = float(fov_angle)
        self.out_of_view_weight = float(out_of_view_weight)
        self.max_speed_factor = float(max_speed_factor)
        self._mask_cache: np.ndarray | None = None

    def _self_mask(self, n: int, m: int) -> np.ndarray:
        # Cached: the (humans, agents) mask of self-pairs is the same every step.
        if self._mask_cache is None or self._mask_cache.shape != (n, m):
            self._mask_cache = np.eye(n, m, dtype=bool)
        return self._mask_cache

    def forces(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        goals: np.ndarray,
        desired_speeds: np.ndarray,
        obstacle_positions: np.ndarray,
        obstacle_directions: np.ndarray,
        obstacle_speeds: np.ndarray,
    ) -> np.ndarray:
        """Total force on each of the N humans, shape (N, 2).

        The repelling agents are the humans themselves (their ``e_b`` is the direction to their goal) and
        the ``obstacle_*`` agents (K of them, e.g. the robot, with their own direction of motion).
        """
        n = len(positions)
        to_goal = goals - positions
        directions = to_goal / (np.hypot(to_goal[:, 0], to_goal[:, 1])[:, None] + _EPS)
        speeds = np.hypot(velocities[:, 0], velocities[:, 1])
        all_positions = np.concatenate([positions, obstacle_positions])
        all_directions = np.concatenate([directions, obstacle_directions])
        all_speeds = np.concatenate([speeds, obstacle_speeds])
        self_mask = self._self_mask(n, len(all_positions))
        pair = repulsive_forces(
            positions,
            all_positions,
            all_directions,
            all_speeds,
            self.repulsion_strength,
            self.repulsion_range,
            self.interaction_horizon,
            self_mask,
        )
        weights = field_of_view_weights(directions, pair, self.fov_angle, self.out_of_view_weight)
        social = np.einsum("nm,nmj->nj", weights, pair)
        walls = wall_forces(positions, self.room_size, self.wall_strength, self.wall_range)
        return desired_forces(velocities, directions, desired_speeds, self.relaxation_time) + social + walls

    def step(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        goals: np.ndarray,
        desired_speeds: np.ndarray,
        obstacle_positions: np.ndarray,
        obstacle_directions: np.ndarray,
        obstacle_speeds: np.ndarray,
        radius: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One semi-implicit Euler step; returns the new (positions, velocities), kept inside the room.

        ``v <- cap(v + dt F)`` with the speed capped at ``max_speed_factor * v0``, then ``r <- r + dt v``.
        A human pushed against a wall stops moving into it.
        """
        force = self.forces(
            positions, velocities, goals, desired_speeds, obstacle_positions, obstacle_directions, obstacle_speeds
        )
        velocities = velocities + self.time_step * force
        speed = np.hypot(velocities[:, 0], velocities[:, 1])
        cap = self.max_speed_factor * desired_speeds
        velocities *= np.minimum(1.0, cap / (speed + _EPS))[:, None]
        moved = positions + self.time_step * velocities
        kept = np.minimum(np.maximum(moved, radius), self.room_size - radius)
        velocities[kept != moved] = 0.0
        return kept, velocities
