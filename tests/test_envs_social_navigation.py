"""Social navigation: reward components on hand-built states, robot and human dynamics, the social force
model (against ``pysocialforce`` where installed), the config and constructor errors."""

from __future__ import annotations

import dataclasses
import logging
import math
import os

import numpy as np
import pytest

from envs.social_force import SocialForceModel, desired_forces, field_of_view_weights, repulsive_forces, wall_forces
from envs.social_navigation import SocialNavigationConfig, SocialNavigationEnv, social_navigation_reward_components

FAR_HUMANS = np.array([[2.0, 8.0], [4.0, 8.0], [6.0, 8.0], [8.0, 8.0], [10.0, 8.0]])
SOCIAL_FORCE_CONSTANTS = {"strength": 2.1, "interaction_range": 0.3}


def components_with_one_human(offset_angle: float, heading: float, distance: float = 2.0, speed: float = 0.0):
    """Components for one human at ``distance`` from the robot, the robot at angle ``offset_angle`` from it."""
    robot = np.array([5.0, 5.0])
    human = robot - distance * np.array([math.cos(offset_angle), math.sin(offset_angle)])
    return social_navigation_reward_components(robot, speed, np.array([5.0, 5.0]), human[None], np.array([heading]))


def test_spaces():
    env = SocialNavigationEnv()
    assert env.observation_space.shape == (32,)
    assert env.action_space.shape == (2,)


@pytest.mark.parametrize("observation", ["raw", "scaled"])
def test_a_start_heading_outside_minus_pi_pi_is_the_same_angle_within_it(observation):
    outside = SocialNavigationEnv(robot_start_heading=1.5 * math.pi, observation=observation).reset(seed=0)[0]
    inside = SocialNavigationEnv(robot_start_heading=-0.5 * math.pi, observation=observation).reset(seed=0)[0]
    np.testing.assert_allclose(outside, inside, atol=1e-6)


def test_scaled_observation_is_the_raw_one_in_minus_one_one_with_angles_as_cos_sin():
    raw_env, scaled_env = SocialNavigationEnv(), SocialNavigationEnv(observation="scaled")
    assert scaled_env.observation_space.shape == (38,)
    raw, _ = raw_env.reset(seed=3)
    scaled, _ = scaled_env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):  # the same actions from the same start: the same state in both encodings
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        raw, *_ = raw_env.step(action)
        scaled, *_ = scaled_env.step(action)
    assert scaled_env.observation_space.contains(scaled)
    width, height = 15.0, 10.0
    human_speed = 1.3 * 1.8
    for i in range(5):
        x, y, vx, vy, heading = raw[5 * i : 5 * i + 5]
        expected = [2 * x / width - 1, 2 * y / height - 1, vx / human_speed, vy / human_speed]
        np.testing.assert_allclose(scaled[6 * i : 6 * i + 4], expected, atol=1e-5)
        np.testing.assert_allclose(scaled[6 * i + 4 : 6 * i + 6], [math.cos(heading), math.sin(heading)], atol=1e-5)
    x, y, heading, linear, angular, goal_x, goal_y = raw[25:]
    expected = [
        2 * x / width - 1,
        2 * y / height - 1,
        math.cos(heading),
        math.sin(heading),
        linear / 2.0,
        angular / 15.0,
        2 * goal_x / width - 1,
        2 * goal_y / height - 1,
    ]
    np.testing.assert_allclose(scaled[30:], expected, atol=1e-5)


def test_a_robot_half_a_metre_from_a_human_is_penalised():
    env = SocialNavigationEnv()
    env.reset(seed=0)
    humans = FAR_HUMANS.copy()
    humans[0] = (7.5, 5.0)
    env.place_agents(robot_position=(7.0, 5.0), robot_heading=0.0, human_positions=humans)
    components = env.reward_components()
    assert components["collision"] == -1.0
    assert components["social"] == pytest.approx(0.5 / 1.2 - 1)
    humans[0] = (8.0, 5.0)
    env.place_agents(robot_position=(7.0, 5.0), robot_heading=0.0, human_positions=humans)
    assert env.reward_components()["collision"] == 0.0
    clipped = SocialNavigationEnv(clip_social=True)
    clipped.reset(seed=0)
    clipped.place_agents((1.0, 1.0), 0.0, FAR_HUMANS)
    assert clipped.reward_components()["social"] == 0.0  # far away: capped at 0


def test_goal_component_is_one_minus_distance_over_the_diagonal():
    env = SocialNavigationEnv()
    env.reset(seed=0)
    env.place_agents((10.0, 5.0), 0.0, FAR_HUMANS, goal=(1.0, 5.0))
    assert env.reward_components()["goal"] == pytest.approx(1 - 9.0 / np.hypot(15, 10))
    assert np.hypot(15, 10) == pytest.approx(18.03, abs=0.01)


@pytest.mark.parametrize(
    ("theta_degrees", "approach", "velocity_factor"),
    [
        (0.0, 1.0, 1.0),  # looking straight at the robot
        (30.0, 0.5 * (1 - 30 / 90), 0.5),
        (60.0, 0.0, 0.0),  # on the threshold: visible 0, no velocity penalty
        (120.0, -0.5, 0.0),  # (120 - 60) / (180 - 60) behind the threshold, direction 1
        (180.0, -1.0, 0.0),  # back to the robot
    ],
)
def test_approach_and_velocity_components_follow_the_angle(theta_degrees, approach, velocity_factor):
    heading = 0.3 + math.radians(theta_degrees)  # the robot lies along 0.3 rad from the human
    components = components_with_one_human(0.3, heading, speed=1.5)
    assert components["approach"] == pytest.approx(approach, abs=1e-9)
    assert components["velocity"] == pytest.approx(-math.exp(1.5) * velocity_factor, abs=1e-9)


def test_components_take_the_minimum_over_humans():
    robot = np.array([5.0, 5.0])
    humans = np.array([[3.0, 5.0], [5.0, 8.0]])  # the robot is along 0 rad from the first, -90 deg from the second
    headings = np.array([0.0, math.pi / 2])  # the first looks at the robot, the second away from it
    components = social_navigation_reward_components(robot, 0.0, robot, humans, headings)
    assert components["approach"] == pytest.approx(-1.0)
    assert components["velocity"] == pytest.approx(-1.0)
    assert components["social"] == pytest.approx(2.0 / 1.2 - 1)


def test_robot_unicycle_dynamics_and_walls():
    env = SocialNavigationEnv()
    env.reset(seed=0)
    env.place_agents((7.0, 5.0), 0.0, FAR_HUMANS)
    env.step(np.array([0.0, 1.0], dtype=np.float32))  # full speed ahead: 2 m/s for 0.1 s
    np.testing.assert_allclose(env._robot_position, [7.2, 5.0])
    env.step(np.array([1.0, 0.0], dtype=np.float32))  # turn 15 rad/s for 0.1 s
    assert env._robot_heading == pytest.approx((1.5 + math.pi) % (2 * math.pi) - math.pi)
    env.place_agents((14.65, 5.0), 0.0, FAR_HUMANS)
    env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert env._robot_position[0] == pytest.approx(15.0 - 0.3)  # kept inside the room


def test_robot_goal_is_redrawn_within_half_a_metre():
    env = SocialNavigationEnv()
    env.reset(seed=0)
    env.place_agents((1.0, 5.0), 0.0, FAR_HUMANS, goal=(1.3, 5.0))
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["goals_reached"] == 1
    assert not np.allclose(env._goal, (1.3, 5.0))
    assert 0 <= env._goal[0] <= 2 and 0 <= env._goal[1] <= 10


def test_human_starts_are_spread_out_and_clear_of_the_robot():
    env = SocialNavigationEnv()
    for seed in range(20):
        env.reset(seed=seed)
        humans = env._human_positions
        gaps = np.linalg.norm(humans[:, None] - humans[None], axis=-1)[~np.eye(5, dtype=bool)]
        assert gaps.min() >= 1.0
        assert np.linalg.norm(humans - env.robot_start, axis=1).min() >= 1.5
        np.testing.assert_allclose(env._robot_position, (14.0, 5.0))
        assert env._robot_heading == pytest.approx(math.pi)


def test_humans_keep_walking_to_new_goals_inside_the_room():
    env = SocialNavigationEnv()
    env.reset(seed=1)
    first_goals = env._human_goals.copy()
    speeds = []
    for _ in range(500):
        env.step(np.zeros(2, dtype=np.float32))
        speeds.append(np.linalg.norm(env._human_velocities, axis=1))
        assert np.all(env._human_positions >= 0.3) and np.all(env._human_positions <= env.room_size - 0.3)
    assert np.all(np.any(env._human_goals != first_goals, axis=1))  # everybody reached a goal and got a new one
    assert np.mean(speeds[-100:]) > 0.8  # still walking at the end
    speed_cap = 1.3 * env._desired_speeds
    assert np.all(np.array(speeds) <= speed_cap + 1e-9)


def test_the_robot_repels_humans():
    model = SocialNavigationEnv().crowd
    human = np.array([[5.0, 5.0]])
    args = (human, np.array([[1.0, 0.0]]), np.array([[10.0, 5.0]]), np.array([1.3]))
    alone = model.forces(*args, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    with_robot = model.forces(*args, np.array([[5.5, 5.0]]), np.array([[-1.0, 0.0]]), np.array([1.0]))
    push = (with_robot - alone)[0]
    assert push[0] < -1.0 and abs(push[1]) < 1e-9  # straight back, away from the robot ahead


def test_forces_have_the_expected_directions():
    positions = np.array([[1.0, 1.0], [1.5, 1.0]])
    directions = np.array([[1.0, 0.0], [1.0, 0.0]])
    pair = repulsive_forces(positions, positions, directions, np.zeros(2), 2.1, 0.3, 0.1, np.eye(2, dtype=bool))
    assert pair[0, 1, 0] < 0 < pair[1, 0, 0]  # pushed apart
    expected = 2.1 / 0.3 * math.exp(-0.5 / 0.3)  # a still agent: a circular potential, |grad| = V0/sigma exp(-d/sigma)
    assert np.linalg.norm(pair[0, 1]) == pytest.approx(expected)
    weights = field_of_view_weights(directions, pair, math.radians(100), 0.5)
    assert weights[0, 1] == 1.0 and weights[1, 0] == 0.5  # the first sees the second ahead; the second has it behind
    walls = wall_forces(np.array([[0.1, 5.0]]), np.array([15.0, 10.0]), 10.0, 0.2)
    assert walls[0, 0] == pytest.approx(10 / 0.2 * math.exp(-0.5)) and abs(walls[0, 1]) < 1e-12
    drive = desired_forces(np.zeros((1, 2)), np.array([[0.0, 1.0]]), np.array([1.2]), 0.5)
    np.testing.assert_allclose(drive, [[0.0, 2.4]])


@pytest.fixture(scope="module")
def pysocialforce(tmp_path_factory):
    """Import pysocialforce from a scratch directory: importing it creates ``file.log`` in the working
    directory and sets its ``root`` logger to DEBUG, which would flood the test output with numba logs."""
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("pysocialforce"))
    try:
        module = pytest.importorskip("pysocialforce")
    finally:
        os.chdir(cwd)
    logging.getLogger("root").setLevel(logging.WARNING)
    return module


def random_crowd(seed: int, n: int = 6):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(1.0, 4.0, size=(n, 2))
    velocities = rng.normal(0.0, 1.0, size=(n, 2))
    goals = rng.uniform(0.0, 5.0, size=(n, 2))
    to_goal = goals - positions
    return positions, velocities, to_goal / np.linalg.norm(to_goal, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("horizon", [0.1, 0.4])
def test_pair_forces_match_pysocialforce(pysocialforce, seed, horizon):
    from pysocialforce.fieldofview import FieldOfView
    from pysocialforce.potentials import PedPedPotential

    positions, velocities, directions = random_crowd(seed)
    speeds = np.linalg.norm(velocities, axis=1)
    # PedPedPotential.grad_r_ab passes desired_directions' (directions, distances) tuple where it needs the
    # directions (pysocialforce 1.1.2), so differentiate its potential value here with central differences.
    potential = PedPedPotential(horizon, v0=2.1, sigma=0.3)
    r_ab = positions[:, None] - positions[None]
    h = 1e-6
    grad = [
        (potential.value_r_ab(r_ab + e, speeds, directions) - potential.value_r_ab(r_ab - e, speeds, directions))
        / (2 * h)
        for e in (np.array([h, 0.0]), np.array([0.0, h]))
    ]
    reference = -np.stack(grad, axis=-1)
    reference[np.eye(len(positions), dtype=bool)] = 0.0
    mine = repulsive_forces(
        positions,
        positions,
        directions,
        speeds,
        **SOCIAL_FORCE_CONSTANTS,
        interaction_horizon=horizon,
        self_mask=np.eye(len(positions), dtype=bool),
    )
    np.testing.assert_allclose(mine, reference, atol=1e-6)
    reference_weights = FieldOfView(100.0, 0.5)(directions, -reference)
    weights = field_of_view_weights(directions, mine, math.radians(100), 0.5)
    weights[np.eye(len(positions), dtype=bool)] = 0.0
    np.testing.assert_array_equal(weights, reference_weights)


def test_wall_forces_match_pysocialforce(pysocialforce):
    from pysocialforce.potentials import PedSpacePotential

    # Walls sampled every centimetre and positions on that grid, so the nearest sampled point is the foot.
    xs, ys = np.linspace(0, 15, 1501), np.linspace(0, 10, 1001)
    walls = [np.stack([xs, np.zeros_like(xs)], 1), np.stack([xs, np.full_like(xs, 10.0)], 1)]
    walls += [np.stack([np.zeros_like(ys), ys], 1), np.stack([np.full_like(ys, 15.0), ys], 1)]
    positions = np.array([[0.12, 5.0], [7.0, 0.25], [14.7, 9.81], [3.0, 4.0]])
    state = np.concatenate([positions, np.zeros((4, 4))], axis=1)
    potential = PedSpacePotential(walls, u0=10, r=0.2)
    r_aB = potential.r_aB(state)
    h = 1e-6
    grad = [
        (potential.value_r_aB(r_aB + e) - potential.value_r_aB(r_aB - e)) / (2 * h)
        for e in (np.array([h, 0.0]), np.array([0.0, h]))
    ]
    reference = -np.stack(grad, axis=-1).sum(axis=1)
    np.testing.assert_allclose(wall_forces(positions, np.array([15.0, 10.0]), 10.0, 0.2), reference, atol=1e-5)


def test_social_force_model_step_caps_speed():
    model = SocialForceModel((15.0, 10.0), 0.1, 0.5, 2.1, 0.3, 0.1, 10.0, 0.2, math.radians(100), 0.5, 1.3)
    positions, velocities = np.array([[5.0, 5.0]]), np.array([[5.0, 0.0]])
    _, new_velocities = model.step(
        positions,
        velocities,
        np.array([[10.0, 5.0]]),
        np.array([1.0]),
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros(0),
        0.3,
    )
    assert np.linalg.norm(new_velocities) == pytest.approx(1.3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_humans": 0}, "n_humans"),
        ({"room_size": (-15.0, 10.0)}, "room_size"),
        ({"time_step": 0.0}, "time_step"),
        ({"goal_x_range": (0.0, 20.0)}, "goal_x_range"),
        ({"desired_speed_range": (1.0, 0.5)}, "desired_speed_range"),
        ({"fov_angle": 200.0}, "fov_angle"),
        ({"robot_start": (20.0, 5.0)}, "robot_start"),
        ({"repulsion_strength": -1.0}, "repulsion_strength"),
        ({"observation": "normalised"}, "observation must be one of raw, scaled"),
        ({"n_humans": 2.5}, "n_humans must be an integer >= 1"),
        ({"approach_angle": 180.0}, r"approach_angle must be a finite number in \(0, 180\) degrees"),
        ({"human_goal_margin": 5.0}, r"human_goal_margin must be a finite number in \[0, 5\)"),
        ({"goal_distance_scale": 0.0}, r"goal_distance_scale must be a finite number > 0 or None"),
        ({"interaction_horizon": -0.1}, r"interaction_horizon must be a finite number >= 0 or None \(time_step\)"),
        ({"desired_speed_mean": float("nan")}, "desired_speed_mean must be a finite number, got nan"),
        ({"clip_social": "no"}, "clip_social must be True or False"),
    ],
)
def test_bad_constructor_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SocialNavigationEnv(**kwargs)
    with pytest.raises(ValueError, match=message):  # the config checks them: the env only reads them
        SocialNavigationConfig(**kwargs)


def test_error_messages_say_what_was_wrong_and_what_is_allowed():
    with pytest.raises(ValueError) as error:
        SocialNavigationConfig(time_step=0.0)
    assert str(error.value) == "time_step must be a finite number > 0, got 0.0."
    with pytest.raises(ValueError) as error:
        SocialNavigationConfig(robot_start=(20.0, 5.0))
    assert str(error.value) == (
        "robot_start must be a point (x, y) in [0.3, 14.7] x [0.3, 9.7] "
        "(inside the room, robot_radius from the walls), got (20.0, 5.0)."
    )


# The defaults of ENVIRONMENTS.md 4, as the constructor had them before the config existed.
DOCUMENTED_DEFAULTS = {
    "room_size": (15.0, 10.0),
    "time_step": 0.1,
    "robot_radius": 0.3,
    "robot_start": (14.0, 5.0),
    "robot_start_heading": math.pi,
    "max_angular_velocity": 15.0,
    "max_linear_velocity": 2.0,
    "goal_x_range": (0.0, 2.0),
    "goal_y_range": (0.0, 10.0),
    "goal_reach_distance": 0.5,
    "n_humans": 5,
    "human_radius": 0.3,
    "min_human_separation": 1.0,
    "min_robot_separation": 1.5,
    "human_goal_margin": 0.5,
    "human_goal_reach_distance": 0.5,
    "relaxation_time": 0.5,
    "repulsion_strength": 2.1,
    "repulsion_range": 0.3,
    "interaction_horizon": None,
    "wall_strength": 10.0,
    "wall_range": 0.2,
    "fov_angle": 100.0,
    "out_of_view_weight": 0.5,
    "desired_speed_mean": 1.34,
    "desired_speed_std": 0.26,
    "desired_speed_range": (0.6, 1.8),
    "max_speed_factor": 1.3,
    "collision_distance": 0.6,
    "social_distance": 1.2,
    "approach_angle": 60.0,
    "goal_distance_scale": None,
    "clip_social": False,
    "observation": "raw",
}


def test_config_defaults_are_the_documented_ones():
    assert dataclasses.asdict(SocialNavigationConfig()) == DOCUMENTED_DEFAULTS
    env = SocialNavigationEnv()
    assert env.config == SocialNavigationConfig()
    assert env.goal_distance_scale == pytest.approx(18.03, abs=0.01)  # None: the room's diagonal
    assert env.crowd.interaction_horizon == env.time_step  # None: time_step
    assert env.approach_angle == pytest.approx(math.pi / 3)  # the config in degrees, the env in radians


# Rewards of the first steps of an episode, recorded before the constants moved into the config.
RECORDED_REWARDS = [
    1.0909770084450405,
    0.9946147499778989,
    1.026597090233013,
    1.1231853863065457,
    1.0003478490731375,
    0.9624535295940457,
    0.9701345138482127,
    1.0648838278954067,
    1.1879318638969438,
    1.210184480144586,
]


@pytest.mark.parametrize("observation", ["raw", "scaled"])
def test_rewards_are_the_recorded_ones(observation):
    env = SocialNavigationEnv(config=SocialNavigationConfig(observation=observation))
    env.set_task(env.sample_tasks(4, seed=7)[1])
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rewards = [env.step(rng.uniform(-1, 1, 2).astype(np.float32))[1] for _ in RECORDED_REWARDS]
    np.testing.assert_allclose(rewards, RECORDED_REWARDS, rtol=1e-12)


def test_impossible_human_placement_is_reported():
    with pytest.raises(RuntimeError, match="Could not place"):
        SocialNavigationEnv(n_humans=40, min_human_separation=3.0)
