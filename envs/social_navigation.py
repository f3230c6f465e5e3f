"""Social navigation: a unicycle robot reaching goals among five walking humans (ENVIRONMENTS.md 4)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.config import (
    boolean,
    build_config,
    config_keywords,
    finite_number,
    integer,
    interval,
    number_pair,
    one_of,
    point_in_box,
    store,
)
from envs.rendering import Canvas, check_render_mode
from envs.social_force import SocialForceModel
from envs.weight_tasks import ConvexWeightTasks

COMPONENT_NAMES = ("goal", "collision", "social", "approach", "velocity")
HUMAN_FEATURES = 5  # x, y, vx, vy, heading
ROBOT_FEATURES = 7  # x, y, heading, linear velocity, angular velocity, goal x, goal y
OBSERVATION_KINDS = ("raw", "scaled")


def heading_indices(n_humans: int) -> list[int]:
    """Indices of the angles in the raw observation: each human's heading, then the robot's."""
    return [HUMAN_FEATURES * i + 4 for i in range(n_humans)] + [HUMAN_FEATURES * n_humans + 2]


class ObservationScaling:
    """The raw observation in [-1, 1]: angles as (cos, sin) in their place, the rest linear from its bounds.

    :param low: lower bounds of the raw observation.
    :param high: upper bounds of the raw observation (``> low`` for every non-angle entry).
    :param angles: indices of the raw entries that are angles (rad).
    """

    def __init__(self, low: np.ndarray, high: np.ndarray, angles: list[int]):
        linear_sources, linear_targets, angle_targets = [], [], []
        for index in range(len(low)):
            position = len(linear_targets) + 2 * len(angle_targets)
            if index in angles:
                angle_targets.append(position)
            else:
                linear_sources.append(index)
                linear_targets.append(position)
        self.size = len(low) + len(angles)
        self._angles = np.array(angles)
        self._angle_targets = np.array(angle_targets)
        self._linear_sources = np.array(linear_sources)
        self._linear_targets = np.array(linear_targets)
        self._low = low[linear_sources].astype(np.float64)
        self._span = (high[linear_sources] - low[linear_sources]).astype(np.float64)

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        scaled = np.empty(self.size, dtype=np.float32)
        scaled[self._linear_targets] = 2.0 * (raw[self._linear_sources] - self._low) / self._span - 1.0
        angles = raw[self._angles].astype(np.float64)
        scaled[self._angle_targets] = np.cos(angles)
        scaled[self._angle_targets + 1] = np.sin(angles)
        return np.clip(scaled, -1.0, 1.0)


_MAX_PLACEMENT_TRIES = 100  # batches of candidate start layouts before giving up (see _sample_humans)
# Reward constants (ENVIRONMENTS.md 4), shared by the pure reward function and the env's defaults.
ROOM_SIZE = (15.0, 10.0)
GOAL_DISTANCE_SCALE = math.hypot(*ROOM_SIZE)  # D = 18.03 m, the room's diagonal
COLLISION_DISTANCE = 0.6
SOCIAL_DISTANCE = 1.2
APPROACH_ANGLE_DEGREES = 60.0


def social_navigation_reward_components(
    robot_position: np.ndarray,
    robot_speed: float,
    goal: np.ndarray,
    human_positions: np.ndarray,
    human_headings: np.ndarray,
    goal_distance_scale: float = GOAL_DISTANCE_SCALE,
    collision_distance: float = COLLISION_DISTANCE,
    social_distance: float = SOCIAL_DISTANCE,
    approach_angle: float = math.radians(APPROACH_ANGLE_DEGREES),
    clip_social: bool = False,
) -> dict[str, float]:
    """The five raw reward components of one state (pure: no env needed).

    ``theta_i`` is the angle in [0, pi] between human ``i``'s heading and the direction from human ``i`` to
    the robot; ``theta_th`` is ``approach_angle`` (rad).

    :param robot_position: shape (2,).
    :param robot_speed: the robot's linear velocity (its absolute value is used).
    :param goal: the robot's goal, shape (2,).
    :param human_positions: shape (N, 2).
    :param human_headings: angles (rad), shape (N,).
    :return: ``goal = 1 - d(robot, goal) / D``; ``collision = -1`` if a human is closer than ``d_c``, else 0;
        ``social = min_i d_i / d_s - 1`` (capped at 0 if ``clip_social``); ``approach = min_i visible_i *
        direction_i``; ``velocity = min_i -exp(|v|) (1 - theta_i / theta_th)`` over humans facing the robot
        (``theta_i < theta_th``), 0 for the others.
    """
    offsets = robot_position - human_positions
    distances = np.hypot(offsets[:, 0], offsets[:, 1])
    # theta_i = (angle of the offset to the robot) - (heading), wrapped to [0, pi].
    theta = np.abs((np.arctan2(offsets[:, 1], offsets[:, 0]) - human_headings + math.pi) % (2 * math.pi) - math.pi)
    facing = theta < approach_angle
    closeness = 1.0 - theta / approach_angle  # 1 when looking straight at the robot, 0 at theta_th
    visible = np.where(facing, closeness, (approach_angle - theta) / (math.pi - approach_angle))
    direction = np.where(facing, 1.0 - theta / (math.pi / 2), 1.0)
    velocity = -math.exp(abs(robot_speed)) * float(closeness[facing].max()) if facing.any() else 0.0
    nearest = float(distances.min())
    social = nearest / social_distance - 1.0
    goal_distance = math.hypot(robot_position[0] - goal[0], robot_position[1] - goal[1])
    return {
        "goal": 1.0 - goal_distance / goal_distance_scale,
        "collision": -1.0 if nearest < collision_distance else 0.0,
        "social": min(social, 0.0) if clip_social else social,
        "approach": float((visible * direction).min()),
        "velocity": velocity,
    }


_POSITIVE_FIELDS = (
    "time_step",
    "robot_radius",
    "human_radius",
    "relaxation_time",
    "repulsion_range",
    "wall_range",
    "max_speed_factor",
    "social_distance",
    "goal_reach_distance",
    "human_goal_reach_distance",
)
_NON_NEGATIVE_FIELDS = (
    "max_angular_velocity",
    "max_linear_velocity",
    "min_human_separation",
    "min_robot_separation",
    "repulsion_strength",
    "wall_strength",
    "desired_speed_std",
    "collision_distance",
)


@dataclasses.dataclass(frozen=True)
class SocialNavigationConfig:
    """The constants of :class:`SocialNavigationEnv`, checked once here (ENVIRONMENTS.md 4 gives the defaults).

    Frozen: a config is a value that several envs may share. ``__post_init__`` raises a :class:`ValueError`
    naming the field and what it allows, and stores each value normalised (floats, ints, tuples), so a config
    written with YAML lists equals one written with tuples. Change a field with :func:`dataclasses.replace`.

    :param room_size: (W, H) of the room (m).
    :param time_step: seconds per step.
    :param robot_radius: robot radius (m), used to keep it inside the room.
    :param robot_start: the robot's start position.
    :param robot_start_heading: the robot's start heading (rad; an angle outside [-pi, pi] is taken
        modulo 2 pi into it, as the dynamics keep the heading).
    :param max_angular_velocity: angular velocity at ``|a| = 1`` (rad/s).
    :param max_linear_velocity: linear velocity at ``|a| = 1`` (m/s).
    :param goal_x_range: x interval of the robot's goals.
    :param goal_y_range: y interval of the robot's goals.
    :param goal_reach_distance: a new robot goal is drawn within this distance (m).
    :param n_humans: number of humans.
    :param human_radius: human radius (m), used to keep them inside the room.
    :param min_human_separation: minimum distance between human start positions (m).
    :param min_robot_separation: minimum distance between a human start position and the robot's (m).
    :param human_goal_margin: human goals are drawn this far from the walls (m).
    :param human_goal_reach_distance: a human draws a new goal within this distance (m).
    :param relaxation_time: social force relaxation time (s).
    :param repulsion_strength: agent repulsion ``V0`` (m^2/s^2).
    :param repulsion_range: agent repulsion ``sigma`` (m).
    :param interaction_horizon: time over which the repulsion ellipse stretches ahead of an agent (s);
        ``None`` uses ``time_step``, as ``pysocialforce`` does.
    :param wall_strength: wall repulsion ``U0`` (m^2/s^2).
    :param wall_range: wall repulsion ``R`` (m).
    :param fov_angle: the humans' field of view each side of their walking direction (degrees).
    :param out_of_view_weight: weight of repulsions from outside the field of view.
    :param desired_speed_mean: mean of the humans' desired speeds (m/s).
    :param desired_speed_std: standard deviation of the desired speeds (m/s).
    :param desired_speed_range: the desired speeds are clipped to this interval (m/s).
    :param max_speed_factor: human speeds are capped at this factor times their desired speed.
    :param collision_distance: ``d_c`` (m).
    :param social_distance: ``d_s`` (m).
    :param approach_angle: ``theta_th`` (degrees).
    :param goal_distance_scale: ``D`` (m); ``None`` uses the room's diagonal (18.03 m).
    :param clip_social: cap the social component at 0.
    :param observation: ``"raw"`` (the 32 values in their units) or ``"scaled"`` (38 values in [-1, 1]).
    """

    room_size: tuple[float, float] = ROOM_SIZE
    time_step: float = 0.1
    robot_radius: float = 0.3
    robot_start: tuple[float, float] = (14.0, 5.0)
    robot_start_heading: float = math.pi
    max_angular_velocity: float = 15.0
    max_linear_velocity: float = 2.0
    goal_x_range: tuple[float, float] = (0.0, 2.0)
    goal_y_range: tuple[float, float] = (0.0, 10.0)
    goal_reach_distance: float = 0.5
    n_humans: int = 5
    human_radius: float = 0.3
    min_human_separation: float = 1.0
    min_robot_separation: float = 1.5
    human_goal_margin: float = 0.5
    human_goal_reach_distance: float = 0.5
    relaxation_time: float = 0.5
    repulsion_strength: float = 2.1
    repulsion_range: float = 0.3
    interaction_horizon: float | None = None
    wall_strength: float = 10.0
    wall_range: float = 0.2
    fov_angle: float = 100.0
    out_of_view_weight: float = 0.5
    desired_speed_mean: float = 1.34
    desired_speed_std: float = 0.26
    desired_speed_range: tuple[float, float] = (0.6, 1.8)
    max_speed_factor: float = 1.3
    collision_distance: float = COLLISION_DISTANCE
    social_distance: float = SOCIAL_DISTANCE
    approach_angle: float = APPROACH_ANGLE_DEGREES
    goal_distance_scale: float | None = None
    clip_social: bool = False
    observation: str = "raw"

    def __post_init__(self) -> None:
        """Check every field (in dependency order: the room and radii before what must fit in them) and
        store it normalised."""
        width, height = number_pair("room_size", self.room_size, 0, low_open=True)
        store(
            self, room_size=(width, height), n_humans=integer("n_humans", self.n_humans, why="the scene needs humans")
        )
        store(self, **{name: finite_number(name, getattr(self, name), 0, low_open=True) for name in _POSITIVE_FIELDS})
        store(self, **{name: finite_number(name, getattr(self, name), 0) for name in _NON_NEGATIVE_FIELDS})
        radius = self.robot_radius
        store(
            self,
            robot_start=point_in_box(
                "robot_start",
                self.robot_start,
                (radius, radius),
                (width - radius, height - radius),
                why="inside the room, robot_radius from the walls",
            ),
            robot_start_heading=finite_number("robot_start_heading", self.robot_start_heading),
            goal_x_range=interval("goal_x_range", self.goal_x_range, 0, width, why="inside the room"),
            goal_y_range=interval("goal_y_range", self.goal_y_range, 0, height, why="inside the room"),
            human_goal_margin=finite_number(
                "human_goal_margin",
                self.human_goal_margin,
                0,
                min(width, height) / 2,
                high_open=True,
                why=f"human goals must fit in the {width:g} m x {height:g} m room",
            ),
            interaction_horizon=finite_number(
                "interaction_horizon", self.interaction_horizon, 0, none_means="time_step"
            ),
            fov_angle=finite_number("fov_angle", self.fov_angle, 0, 180, low_open=True, unit="degrees"),
            out_of_view_weight=finite_number("out_of_view_weight", self.out_of_view_weight, 0, 1),
            desired_speed_mean=finite_number("desired_speed_mean", self.desired_speed_mean),
            desired_speed_range=interval("desired_speed_range", self.desired_speed_range, 0, low_open=True),
            approach_angle=finite_number(
                "approach_angle", self.approach_angle, 0, 180, low_open=True, high_open=True, unit="degrees"
            ),
            goal_distance_scale=finite_number(
                "goal_distance_scale", self.goal_distance_scale, 0, low_open=True, none_means="the room's diagonal"
            ),
            clip_social=boolean("clip_social", self.clip_social),
            observation=one_of("observation", self.observation, OBSERVATION_KINDS),
        )


class SocialNavigationEnv(ConvexWeightTasks, gym.Env):
    """A unicycle robot in a 15 m x 10 m room that must reach goals while five humans walk around it.

    The humans follow the social force model (Helbing & Molnar; :mod:`envs.social_force`) toward random
    goals, drawing a new goal when within 0.5 m, and avoid each other, the walls and the robot. The robot
    starts at (14, 5) facing -x; its goal is drawn in the strip ``x in [0, 2]`` and redrawn when the robot
    comes within 0.5 m. A task weights five reward components (goal progress, collisions, social distance,
    approach from the front, slow approach), so tasks range from "rush to the goal" to "keep away politely".

    **Observation** ``Box((32,))``:

    | index  | meaning                                                                        |
    |--------|--------------------------------------------------------------------------------|
    | 0-24   | per human ``i`` (5 values at ``5 i``): x, y, vx, vy (m, m/s), heading (rad)    |
    | 25-26  | robot x, y (m)                                                                 |
    | 27     | robot heading (rad, in [-pi, pi])                                              |
    | 28-29  | robot linear velocity (m/s) and angular velocity (rad/s) of the last action    |
    | 30-31  | robot goal x, y (m)                                                            |

    With ``observation="scaled"`` the same quantities come as ``Box(-1, 1, (38,))``: every heading as
    its (cos, sin) pair in its place (per human x, y, vx, vy, cos, sin; then robot x, y, cos, sin, linear
    and angular velocity, goal x, y), every other value mapped linearly from its bounds above to [-1, 1].
    The raw layout mixes 15 m positions, 15 rad/s and a heading that jumps at +-pi; SAC told the
    goal-only task reaches goals with the scaled one and stays at the static robot's level with the raw
    one (``research/experiments/nav_sac_probe.py``), so the hyperparameter files train on ``scaled``.

    **Action** ``Box(-1, 1, (2,))``: (angular, linear), rescaled to [-15, 15] rad/s and [-2, 2] m/s.
    ``heading += omega dt``, then ``position += v dt (cos, sin)``, kept inside the room.

    **Reward components** (``info["reward_components"]``; see :func:`social_navigation_reward_components`):
    ``goal = 1 - d(robot, goal) / 18.03``; ``collision = -1`` if a human is within 0.6 m, else 0;
    ``social = min_i d_i / 1.2 - 1``; ``approach`` and ``velocity`` from the angles ``theta_i`` between each
    human's heading and the direction to the robot (threshold 60 degrees). Distances are centre to centre.
    ``info["goals_reached"]`` counts the robot's goals reached in the episode.

    **Episode end**: never terminates (collisions are penalised, not fatal); ``gym.make`` truncates after 500
    steps.

    **Task**: the weights of (goal, collision, social, approach, velocity), a float array of shape (5,);
    ``sample_tasks`` draws them uniformly on the simplex. The task persists across ``reset``.

    **Constructor**: each constant is a keyword argument, a field of :class:`SocialNavigationConfig` (documented
    there, with the defaults of ENVIRONMENTS.md 4), which checks it; ``config=`` gives them all at once. The
    env reads its constants from ``self.config``.

    :param render_mode: ``None`` or ``"rgb_array"``.
    :param config: the constants as a :class:`SocialNavigationConfig` (default: its defaults).
    :param overrides: any fields of :class:`SocialNavigationConfig` as keywords (``n_humans=3``), with the
        same meanings and defaults; given with ``config``, they replace its fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    config_class = SocialNavigationConfig

    @config_keywords(SocialNavigationConfig)
    def __init__(
        self, *, render_mode: str | None = None, config: SocialNavigationConfig | None = None, **overrides: Any
    ):
        self.config = config = build_config(self.config_class, config, overrides, type(self).__name__)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._read_config(config)
        self._build_spaces(config)
        self._goals_reached = 0
        self._reset_state(np.random.default_rng(0))
        self.set_task(self.sample_tasks(1, seed=0)[0])

    def _read_config(self, config: SocialNavigationConfig) -> None:
        """The constants as the arrays and units the dynamics use, and the humans' social force model."""
        width, height = config.room_size
        self.room_size = np.array([width, height])
        self.time_step = config.time_step
        self.robot_radius = config.robot_radius
        self.robot_start = np.array(config.robot_start, dtype=np.float64)
        self.robot_start_heading = config.robot_start_heading
        self.max_velocities = np.array([config.max_angular_velocity, config.max_linear_velocity], dtype=np.float64)
        self.goal_low = np.array([config.goal_x_range[0], config.goal_y_range[0]], dtype=np.float64)
        self.goal_high = np.array([config.goal_x_range[1], config.goal_y_range[1]], dtype=np.float64)
        self.goal_reach_distance = config.goal_reach_distance
        self.n_humans = config.n_humans
        self.human_radius = config.human_radius
        self.min_human_separation = config.min_human_separation
        self.min_robot_separation = config.min_robot_separation
        self.human_goal_margin = config.human_goal_margin
        self.human_goal_reach_distance = config.human_goal_reach_distance
        self.desired_speed_mean = config.desired_speed_mean
        self.desired_speed_std = config.desired_speed_std
        self.desired_speed_range = config.desired_speed_range
        self.collision_distance = config.collision_distance
        self.social_distance = config.social_distance
        self.approach_angle = math.radians(config.approach_angle)
        scale = config.goal_distance_scale
        self.goal_distance_scale = float(np.hypot(width, height) if scale is None else scale)
        self.clip_social = config.clip_social
        horizon = config.interaction_horizon
        self.crowd = SocialForceModel(
            room_size=(width, height),
            time_step=config.time_step,
            relaxation_time=config.relaxation_time,
            repulsion_strength=config.repulsion_strength,
            repulsion_range=config.repulsion_range,
            interaction_horizon=config.time_step if horizon is None else horizon,
            wall_strength=config.wall_strength,
            wall_range=config.wall_range,
            fov_angle=math.radians(config.fov_angle),
            out_of_view_weight=config.out_of_view_weight,
            max_speed_factor=config.max_speed_factor,
        )

    def _build_spaces(self, config: SocialNavigationConfig) -> None:
        """The observation bounds and encoding, the spaces and the observation buffer."""
        width, height = config.room_size
        max_human_speed = config.max_speed_factor * config.desired_speed_range[1]
        max_linear, max_angular = config.max_linear_velocity, config.max_angular_velocity
        human_low = np.array([0.0, 0.0, -max_human_speed, -max_human_speed, -np.pi])
        human_high = np.array([width, height, max_human_speed, max_human_speed, np.pi])
        robot_low = np.array([0.0, 0.0, -np.pi, -max_linear, -max_angular, 0.0, 0.0])
        robot_high = np.array([width, height, np.pi, max_linear, max_angular, width, height])
        low = np.concatenate([np.tile(human_low, self.n_humans), robot_low]).astype(np.float32)
        high = np.concatenate([np.tile(human_high, self.n_humans), robot_high]).astype(np.float32)
        self.observation_kind = config.observation
        self._observation_low, self._observation_high = low, high
        if config.observation == "scaled":
            self._scaling = ObservationScaling(low, high, heading_indices(self.n_humans))
            self.observation_space = spaces.Box(-1.0, 1.0, shape=(self._scaling.size,), dtype=np.float32)
        else:
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._observation = np.zeros(len(low), dtype=np.float32)
        self._human_block = self._observation[: HUMAN_FEATURES * self.n_humans].reshape(self.n_humans, HUMAN_FEATURES)

    # -- task protocol -------------------------------------------------------------------------------
    task_components = COMPONENT_NAMES

    # -- scene ----------------------------------------------------------------------------------------
    def place_agents(
        self,
        robot_position: np.ndarray,
        robot_heading: float,
        human_positions: np.ndarray,
        human_headings: np.ndarray | None = None,
        human_velocities: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        human_goals: np.ndarray | None = None,
    ) -> np.ndarray:
        """Set the scene by hand (for tests and analysis) and return its observation.

        Unset human headings point along their velocities (or +x when still); unset human goals keep theirs.
        """
        humans = np.array(human_positions, dtype=np.float64).reshape(self.n_humans, 2)
        velocities = np.zeros((self.n_humans, 2)) if human_velocities is None else np.array(human_velocities, float)
        self._robot_position = np.array(robot_position, dtype=np.float64).reshape(2)
        self._robot_heading = float(robot_heading)
        if not -math.pi <= self._robot_heading <= math.pi:  # the range the dynamics and the observation keep
            self._robot_heading = (self._robot_heading + math.pi) % (2 * math.pi) - math.pi
        self._robot_velocity = np.zeros(2)  # (linear, angular) of the last action
        self._human_positions = humans
        self._human_velocities = velocities.reshape(self.n_humans, 2)
        if human_headings is None:
            self._human_headings = np.arctan2(self._human_velocities[:, 1], self._human_velocities[:, 0])
        else:
            self._human_headings = np.array(human_headings, dtype=np.float64).reshape(self.n_humans)
        if goal is not None:
            self._goal = np.array(goal, dtype=np.float64).reshape(2)
        if human_goals is not None:
            self._human_goals = np.array(human_goals, dtype=np.float64).reshape(self.n_humans, 2)
        return self._observe()

    def scene(self) -> dict[str, np.ndarray]:
        """Copies of the positions in metres, whatever the observation's encoding: ``robot`` (2,),
        ``humans`` (n_humans, 2) and the robot's current ``goal`` (2,)."""
        return {
            "robot": self._robot_position.copy(),
            "humans": self._human_positions.copy(),
            "goal": np.array(self._goal, dtype=np.float64),
        }

    def reward_components(self) -> dict[str, float]:
        """The raw reward components of the current state."""
        return social_navigation_reward_components(
            self._robot_position,
            self._robot_velocity[0],
            self._goal,
            self._human_positions,
            self._human_headings,
            self.goal_distance_scale,
            self.collision_distance,
            self.social_distance,
            self.approach_angle,
            self.clip_social,
        )

    def _sample_humans(self, rng: np.random.Generator) -> np.ndarray:
        """Human start positions at least ``min_human_separation`` apart and from the robot (batched rejection)."""
        low, high = np.full(2, self.human_radius), self.room_size - self.human_radius
        batch = 64
        off_diagonal = ~np.eye(self.n_humans, dtype=bool)
        for _ in range(_MAX_PLACEMENT_TRIES):
            candidates = rng.uniform(low, high, size=(batch, self.n_humans, 2))
            pair = np.linalg.norm(candidates[:, :, None] - candidates[:, None], axis=-1)
            spaced = np.all((pair >= self.min_human_separation) | ~off_diagonal, axis=(1, 2))
            clear = np.all(np.linalg.norm(candidates - self.robot_start, axis=-1) >= self.min_robot_separation, axis=1)
            valid = np.flatnonzero(spaced & clear)
            if len(valid):
                return candidates[valid[0]]
        raise RuntimeError(
            f"Could not place {self.n_humans} humans {self.min_human_separation} m apart and "
            f"{self.min_robot_separation} m from the robot in a {self.room_size.tolist()} room; "
            "lower n_humans or the separations."
        )

    def _sample_human_goals(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.human_goal_margin, self.room_size - self.human_goal_margin, size=(n, 2))

    def _reset_state(self, rng: np.random.Generator) -> None:
        speeds = rng.normal(self.desired_speed_mean, self.desired_speed_std, size=self.n_humans)
        self._desired_speeds = np.clip(speeds, *self.desired_speed_range)
        humans = self._sample_humans(rng)
        self._human_goals = self._sample_human_goals(rng, self.n_humans)
        to_goal = self._human_goals - humans
        self._goal = rng.uniform(self.goal_low, self.goal_high)
        self._goals_reached = 0
        self.place_agents(self.robot_start, self.robot_start_heading, humans, np.arctan2(to_goal[:, 1], to_goal[:, 0]))

    # -- dynamics -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._reset_state(self.np_random)
        return self._observe(), {"goals_reached": 0}

    def step(self, action: np.ndarray):
        angular = min(max(float(action[0]), -1.0), 1.0) * self.max_velocities[0]
        linear = min(max(float(action[1]), -1.0), 1.0) * self.max_velocities[1]
        dt = self.time_step
        # The humans react to the robot's current motion, then everybody moves.
        motion = math.copysign(1.0, self._robot_velocity[0])
        robot_direction = np.array([[motion * math.cos(self._robot_heading), motion * math.sin(self._robot_heading)]])
        self._human_positions, self._human_velocities = self.crowd.step(
            self._human_positions,
            self._human_velocities,
            self._human_goals,
            self._desired_speeds,
            self._robot_position[None, :],
            robot_direction,
            np.array([abs(self._robot_velocity[0])]),
            self.human_radius,
        )
        speed = np.hypot(self._human_velocities[:, 0], self._human_velocities[:, 1])
        moving = speed > 1e-6
        self._human_headings[moving] = np.arctan2(self._human_velocities[moving, 1], self._human_velocities[moving, 0])
        gaps = self._human_goals - self._human_positions
        arrived = np.hypot(gaps[:, 0], gaps[:, 1]) < self.human_goal_reach_distance
        if arrived.any():
            self._human_goals[arrived] = self._sample_human_goals(self.np_random, int(arrived.sum()))

        heading = (self._robot_heading + angular * dt + math.pi) % (2 * math.pi) - math.pi
        self._robot_heading = heading
        x = self._robot_position[0] + linear * dt * math.cos(heading)
        y = self._robot_position[1] + linear * dt * math.sin(heading)
        radius = self.robot_radius
        self._robot_position = np.array(
            [min(max(x, radius), self.room_size[0] - radius), min(max(y, radius), self.room_size[1] - radius)]
        )
        self._robot_velocity = np.array([linear, angular])

        components = self.reward_components()
        weights = self._task
        reward = sum(float(weights[i]) * components[name] for i, name in enumerate(COMPONENT_NAMES))
        goal_gap = self._robot_position - self._goal
        if math.hypot(goal_gap[0], goal_gap[1]) < self.goal_reach_distance:
            self._goal = self.np_random.uniform(self.goal_low, self.goal_high)
            self._goals_reached += 1
        info = {"reward_components": components, "goals_reached": self._goals_reached}
        return self._observe(), reward, False, False, info

    def _observe(self) -> np.ndarray:
        block = self._human_block
        block[:, 0:2] = self._human_positions
        block[:, 2:4] = self._human_velocities
        block[:, 4] = self._human_headings
        robot = self._observation[HUMAN_FEATURES * self.n_humans :]
        robot[0:2] = self._robot_position
        robot[2] = self._robot_heading
        robot[3:5] = self._robot_velocity
        robot[5:7] = self._goal
        raw = np.minimum(np.maximum(self._observation, self._observation_low), self._observation_high)
        return self._scaling(raw) if self.observation_kind == "scaled" else raw

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        pixels_per_metre = 40
        width, height = (round(float(v) * pixels_per_metre) for v in self.room_size)
        canvas = Canvas(width, height, (0.0, self.room_size[0]), (0.0, self.room_size[1]), background=(248, 246, 240))
        canvas.rectangle((0.0, 0.0), self.room_size, (90, 90, 90), fill=False, width=0.08)
        canvas.rectangle(self.goal_low, self.goal_high, (225, 240, 225))
        canvas.disc(self._goal, self.goal_reach_distance, (60, 170, 60))
        for position, heading in zip(self._human_positions, self._human_headings, strict=True):
            canvas.ring(position, self.social_distance, 0.04, (240, 170, 150))
            canvas.disc(position, self.human_radius, (200, 80, 60))
            tip = position + 2 * self.human_radius * np.array([np.cos(heading), np.sin(heading)])
            canvas.segment(position, tip, 0.08, (120, 30, 20))
        canvas.disc(self._robot_position, self.robot_radius, (40, 80, 200))
        tip = self._robot_position + 2 * self.robot_radius * np.array(
            [np.cos(self._robot_heading), np.sin(self._robot_heading)]
        )
        canvas.segment(self._robot_position, tip, 0.08, (10, 30, 110))
        return canvas.image
