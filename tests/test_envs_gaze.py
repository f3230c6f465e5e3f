"""Gaze control: reward components on hand-built scenes, landmark and audio maps, task families, the configs
and errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.gaze_control import (
    LANDMARK_NAMES,
    SKELETON_TEMPLATE,
    GazeControlConfig,
    GazeControlEnv,
    GazeControlNonLinearConfig,
    GazeControlNonLinearEnv,
    gaze_reward_components,
    mlp_reward,
)
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper

STILL = {"jitter_std": (0.0, 0.0), "walk_probability": 0.0, "speak_start_probability": 0.0}
STILL_SPEAKERS = {**STILL, "speak_stop_probability": 0.0}
NO_ACTION = np.zeros(2, dtype=np.float32)
LANDMARK_CELLS = 49
AUDIO_OFFSET = 18 * LANDMARK_CELLS


def still_env(**kwargs) -> GazeControlEnv:
    """A linear-task env whose people neither move nor change speaking state, reset and ready."""
    env = GazeControlEnv(**{**STILL_SPEAKERS, **kwargs})
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("env_class", [GazeControlEnv, GazeControlNonLinearEnv])
def test_spaces_match_the_paper(env_class):
    env = env_class()
    assert env.observation_space.shape == (996,)
    assert env.action_space.shape == (2,)
    assert len(LANDMARK_NAMES) == len(SKELETON_TEMPLATE) == 18


def test_pure_reward_components():
    never = np.array([np.inf])
    in_view, out_of_view = np.array([True]), np.array([False])
    speaking, silent = np.array([True]), np.array([False])
    assert gaze_reward_components(in_view, np.array([3.0]), silent, 0.0)["vis"] == pytest.approx(2 - np.exp(-3))
    assert gaze_reward_components(in_view, never, silent, 0.0)["vis"] == pytest.approx(2.0)
    assert gaze_reward_components(out_of_view, never, silent, 0.0)["vis"] == 0.0
    assert gaze_reward_components(out_of_view, never, speaking, 0.0)["aud"] == -0.5
    assert gaze_reward_components(in_view, never, silent, 0.0)["aud"] == 0.0
    two_speakers = gaze_reward_components(np.array([True, True, False]), np.ones(3), np.ones(3, bool), 0.0)
    assert two_speakers["aud"] == 4.0  # the third speaker is out of view but two are in it
    assert gaze_reward_components(out_of_view, never, silent, 0.1)["mov"] == pytest.approx(-1.6)


def test_a_face_in_view_last_seen_3_steps_ago_gives_2_minus_exp_minus_3():
    env = still_env()
    env.place_people([[1.0, 0.55]], steps_since_seen=[3], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["vis"] == pytest.approx(2 - np.exp(-3))
    _, _, _, _, info = env.step(NO_ACTION)  # seen on the previous frame
    assert info["reward_components"]["vis"] == pytest.approx(2 - np.exp(-1))


def test_the_one_step_lower_reading_pays_1_for_a_face_kept_in_view():
    env = still_env(visual_reading="one_step_lower")
    env.place_people([[1.0, 0.55], [1.1, 0.6]], steps_since_seen=[3, np.inf], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["vis"] == pytest.approx((2 - np.exp(-2)) + 2.0)  # never seen: still 2
    _, _, _, _, info = env.step(NO_ACTION)  # both seen on the previous frame: t_p = 0
    assert info["reward_components"]["vis"] == pytest.approx(2 * 1.0)
    literal = still_env()
    literal.place_people([[1.0, 0.55], [1.1, 0.6]], steps_since_seen=[3, np.inf], head=(1.0, 0.5))
    literal.step(NO_ACTION)
    _, _, _, _, info = literal.step(NO_ACTION)
    assert info["reward_components"]["vis"] == pytest.approx(2 * (2 - np.exp(-1)))


def test_a_face_in_view_at_reset_pays_1_on_the_first_step_with_the_one_step_lower_reading():
    readings = {}
    for reading in ("literal", "one_step_lower"):
        env = GazeControlEnv(**STILL_SPEAKERS, visual_reading=reading, start_head=(1.0, 0.7))
        env.reset(seed=3)
        faces_in_view = int(env.faces_in_view().sum())
        _, _, _, _, info = env.step(NO_ACTION)
        readings[reading] = info["reward_components"]["vis"]
    assert faces_in_view > 0
    assert readings["literal"] == pytest.approx(faces_in_view * (2 - np.exp(-1)))
    assert readings["one_step_lower"] == pytest.approx(faces_in_view * 1.0)


def test_a_never_seen_face_gives_2_and_faces_outside_give_nothing():
    env = still_env()
    env.place_people([[1.0, 0.55], [1.5, 0.55]], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["vis"] == pytest.approx(2.0)


def test_speakers_out_of_view_give_minus_half_and_in_view_two_each():
    env = still_env()
    env.place_people([[1.0, 0.55], [1.5, 0.6]], speaking=[False, True], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["aud"] == -0.5
    env.place_people([[1.0, 0.55], [1.1, 0.6]], speaking=[True, True], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["aud"] == 4.0
    env.place_people([[1.0, 0.55]], speaking=[False], head=(1.0, 0.5))
    _, _, _, _, info = env.step(NO_ACTION)
    assert info["reward_components"]["aud"] == 0.0


def test_movement_penalty_is_16_times_the_displacement_and_respects_clipping():
    env = still_env()
    env.place_people([[0.3, 0.7]], head=(1.0, 0.5))
    _, _, _, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert info["reward_components"]["mov"] == pytest.approx(-16 * np.hypot(0.16, 0.11))
    np.testing.assert_allclose(env._head, [1.16, 0.61])
    env.place_people([[0.3, 0.7]], head=(1.8, 0.5))  # at the right edge: the head cannot pan further
    _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert info["reward_components"]["mov"] == 0.0
    literal = still_env(movement_penalty="action")
    literal.place_people([[0.3, 0.7]], head=(1.8, 0.5))
    _, _, _, _, info = literal.step(np.array([1.0, 0.0], dtype=np.float32))
    assert info["reward_components"]["mov"] == -16.0


@pytest.mark.parametrize("weights", [[2.0, -1.0, 0.0], [0.5, 0.3, 0.3], [0.5, 0.5]])
def test_a_linear_task_must_be_convex_weights(weights):
    with pytest.raises(ValueError, match=r"convex weight vector of shape \(3,\) .* \(weights >= 0 that sum to 1\)"):
        GazeControlEnv().set_task(np.array(weights))


def test_linear_reward_is_the_weighted_sum_of_components():
    env = still_env()
    env.set_task(np.array([0.5, 0.3, 0.2]))
    env.place_people([[1.0, 0.55], [1.5, 0.6]], speaking=[False, True], head=(1.0, 0.5))
    _, reward, _, _, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
    c = info["reward_components"]
    assert reward == pytest.approx(0.5 * c["vis"] + 0.3 * c["aud"] + 0.2 * c["mov"])


def test_landmark_maps_place_each_landmark_in_its_fov_cell():
    env = still_env()
    observation = env.place_people([[1.0, 0.5]], scales=[1.0], head=(1.0, 0.5))
    maps = observation[:AUDIO_OFFSET].reshape(18, 7, 7)
    # FOV [0.8, 1.2] x [0.35, 0.65], cells of 0.4/7 x 0.3/7.
    assert maps[0, 3, 3] == 1  # nose at the centre
    assert maps[1, 3, 2] == 1  # neck 0.05 below: y cell floor(0.10 / 0.3 * 7) = 2
    assert maps[2, 2, 2] == 1  # right shoulder 0.04 left: x cell floor(0.16 / 0.4 * 7) = 2
    assert maps[10].sum() == 0 and maps[13].sum() == 0  # ankles 0.38 below are out of the FOV
    inside = np.all(np.abs(SKELETON_TEMPLATE) < [0.2, 0.15], axis=1)
    assert maps.reshape(18, -1).sum(axis=1).tolist() == inside.astype(int).tolist()
    np.testing.assert_allclose(observation[-2:], [1.0, 0.5])


def test_landmark_maps_are_relative_to_the_current_fov():
    env = still_env()
    observation = env.place_people([[1.0, 0.5]], head=(1.6, 0.5))
    assert observation[:AUDIO_OFFSET].sum() == 0  # the person is 0.6 left of the FOV centre


def test_audio_map_marks_speaking_faces_over_the_whole_scene():
    env = still_env()
    observation = env.place_people([[1.0, 0.65], [0.3, 0.7], [1.999, 0.6]], speaking=[True, False, True])
    audio = observation[AUDIO_OFFSET:-2].reshape(14, 8)
    assert audio[7, 5] == 1  # (1.0, 0.65): x cell floor(1.0 / 2 * 14) = 7, y cell floor(0.65 * 8) = 5
    assert audio[13, 4] == 1  # the right edge stays in the last column
    assert audio.sum() == 2  # the silent person is not on the map


def test_people_stay_in_the_scene_and_their_number_follows_the_range():
    env = GazeControlEnv(walk_probability=0.5)
    counts = set()
    for seed in range(30):
        env.reset(seed=seed)
        counts.add(len(env._faces))
    assert counts == {2, 3, 4, 5}
    for _ in range(500):
        env.step(NO_ACTION)
        assert np.all(env._faces >= env.face_low) and np.all(env._faces <= env.face_high)
        assert np.all(env.landmarks() >= 0) and np.all(env.landmarks() <= env.scene_size)


def test_linear_tasks_are_on_the_simplex():
    weights = np.array(GazeControlEnv().sample_tasks(100, seed=0))
    assert weights.shape == (100, 3)
    assert np.all(weights >= 0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)


def test_non_linear_tasks_are_mlps_of_1_to_3_hidden_layers_of_4_to_6_units():
    env = GazeControlNonLinearEnv()
    tasks = env.sample_tasks(200, seed=0)
    depths, widths, sigmoids = set(), set(), []
    for task in tasks:
        hidden = task["weights"][:-1]
        depths.add(len(hidden))
        widths.update(w.shape[1] for w in hidden)
        sigmoids.extend(task["sigmoid"])
        assert task["weights"][0].shape[0] == 3 and task["weights"][-1].shape[1] == 1
    assert depths == {1, 2, 3}
    assert widths == {4, 5, 6}
    assert 0.65 < np.mean(sigmoids) < 0.85


def test_non_linear_reward_is_the_task_mlp_of_the_components():
    env = GazeControlNonLinearEnv(**STILL_SPEAKERS)
    env.reset(seed=0)
    task = {
        "weights": [np.array([[1.0, -1.0, 0.5, 0.0], [0.0, 2.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]]), np.ones((4, 1))],
        "biases": [np.array([0.1, 0.2, 0.3, 0.4]), np.array([-1.0])],
        "sigmoid": np.array([True]),
    }
    env.set_task(task)
    env.place_people([[1.0, 0.55], [1.5, 0.6]], speaking=[False, True], head=(1.0, 0.5))
    _, reward, _, _, info = env.step(np.array([0.3, 0.0], dtype=np.float32))
    x = np.array([info["reward_components"][k] for k in ("vis", "aud", "mov")])
    hidden = 1 / (1 + np.exp(-(x @ task["weights"][0] + task["biases"][0])))
    assert reward == pytest.approx(float((hidden @ task["weights"][1] + task["biases"][1])[0]))


def test_non_linear_set_task_checks_the_layer_shapes():
    env = GazeControlNonLinearEnv()
    task = env.sample_tasks(1, seed=0)[0]
    broken = {**task, "weights": [np.ones((2, 4)), *task["weights"][1:]]}
    with pytest.raises(ValueError, match="Layer 0"):
        env.set_task(broken)
    with pytest.raises(ValueError, match="activations"):
        env.set_task({**task, "sigmoid": np.ones(7, bool)})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_people_range": (0, 0)}, "n_people_range"),
        ({"n_people_range": (4, 2)}, "n_people_range"),
        ({"scene_size": (-2.0, 1.0)}, "scene_size"),
        ({"fov_size": (3.0, 0.3)}, "fov_size"),
        ({"face_y_range": (0.5, 1.5)}, "face_y_range"),
        ({"walk_probability": 1.5}, "walk_probability"),
        ({"landmark_grid": (0, 7)}, "landmark_grid"),
        ({"movement_penalty": "norm"}, "movement_penalty"),
        ({"visual_reading": "paper"}, "visual_reading must be one of literal, one_step_lower, got 'paper'"),
        ({"start_head": (0.0, 0.0)}, "start_head"),
        ({"skeleton_template": np.zeros((17, 2))}, "skeleton_template"),
        ({"skeleton_template": "nose"}, "skeleton_template"),
        ({"walk_steps_range": (10, 50.5)}, r"walk_steps_range must be integers \(low, high\) with 1 <= low <= high"),
        ({"jitter_std": (0.01,)}, "jitter_std must be two finite numbers >= 0"),
        ({"audio_grid": (14, 8.5)}, "audio_grid must be two integers >= 1"),
        ({"face_reward": float("inf")}, "face_reward must be a finite number, got inf"),
    ],
)
def test_bad_constructor_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GazeControlEnv(**kwargs)
    with pytest.raises(ValueError, match=message):  # the config checks them: the env only reads them
        GazeControlConfig(**kwargs)


def test_error_messages_say_what_was_wrong_and_what_is_allowed():
    with pytest.raises(ValueError) as error:
        GazeControlConfig(fov_size=(3.0, 0.3))
    assert str(error.value) == (
        "fov_size must be two finite numbers in (0, 2] x (0, 1] (the field of view must fit in the scene), "
        "got (3.0, 0.3)."
    )
    with pytest.raises(ValueError) as error:
        GazeControlConfig(start_head=(0.0, 0.0))
    assert str(error.value) == (
        "start_head must be a point (x, y) in [0.2, 1.8] x [0.15, 0.85] (the whole FOV stays in the scene) "
        "or None (the scene centre), got (0.0, 0.0)."
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hidden_layers_range": (0, 3)}, "hidden_layers_range"),
        ({"hidden_units_range": (6, 4)}, "hidden_units_range"),
        ({"sigmoid_probability": -0.1}, "sigmoid_probability"),
        ({"n_people_range": (0, 2)}, "n_people_range"),  # the scene's constants are checked too
    ],
)
def test_bad_non_linear_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GazeControlNonLinearEnv(**kwargs)
    with pytest.raises(ValueError, match=message):
        GazeControlNonLinearConfig(**kwargs)


# The defaults of ENVIRONMENTS.md 3, as the constructors had them before the configs existed.
DOCUMENTED_DEFAULTS = {
    "scene_size": (2.0, 1.0),
    "fov_size": (0.4, 0.3),
    "pan_step": 0.16,
    "tilt_step": 0.11,
    "n_people_range": (2, 5),
    "face_x_range": (0.1, 1.9),
    "face_y_range": (0.55, 0.8),
    "body_scale_range": (0.8, 1.2),
    "skeleton_template": None,
    "jitter_std": (0.01, 0.003),
    "walk_probability": 0.02,
    "walk_speed": 0.02,
    "walk_steps_range": (10, 50),
    "speak_start_probability": 0.02,
    "speak_stop_probability": 0.1,
    "landmark_grid": (7, 7),
    "audio_grid": (14, 8),
    "movement_weight": 16.0,
    "movement_penalty": "displacement",
    "face_reward": 2.0,
    "visual_reading": "literal",
    "speaker_reward": 2.0,
    "unseen_speaker_penalty": -0.5,
    "start_head": None,
}
NON_LINEAR_DEFAULTS = {
    "hidden_layers_range": (1, 3),
    "hidden_units_range": (4, 6),
    "sigmoid_probability": 0.75,
    "task_encoding": "weights",
}


def test_config_defaults_are_the_documented_ones():
    assert dataclasses.asdict(GazeControlConfig()) == DOCUMENTED_DEFAULTS
    assert dataclasses.asdict(GazeControlNonLinearConfig()) == {**DOCUMENTED_DEFAULTS, **NON_LINEAR_DEFAULTS}
    env = GazeControlNonLinearEnv()
    assert env.config == GazeControlNonLinearConfig()
    assert env.skeleton_template is SKELETON_TEMPLATE  # None: the module's template
    np.testing.assert_array_equal(env.start_head, [1.0, 0.5])  # None: the scene centre
    assert (env.hidden_layers_range, env.hidden_units_range, env.sigmoid_probability) == ((1, 3), (4, 6), 0.75)


def test_a_skeleton_template_is_stored_as_tuples_and_used_as_given():
    template = SKELETON_TEMPLATE * 1.5
    config = GazeControlConfig(skeleton_template=template)
    assert config.skeleton_template == tuple(map(tuple, template.tolist()))
    assert config == GazeControlConfig(skeleton_template=template.tolist()) and hash(config) is not None
    env = GazeControlEnv(config=config)
    env.place_people([[1.0, 0.7]])
    np.testing.assert_array_equal(env.landmarks()[0], np.array([1.0, 0.7]) + template)


# Rewards of the first steps of an episode, recorded before the constants moved into the configs.
RECORDED_REWARDS = {
    GazeControlEnv: [
        -0.831454423305993,
        -2.212009108372089,
        -1.6556315147439238,
        -0.7585700740703354,
        -1.1905562789189585,
        -1.8207773017602928,
        -1.8546277332115115,
        -1.2363783246172633,
        -1.4070786763061598,
        -0.8003829796309995,
    ],
    GazeControlNonLinearEnv: [
        0.055190090315859794,
        -0.842216050029235,
        -0.7291548802188089,
        0.23820010811728912,
        -0.48621745486963575,
        -0.7736687360802404,
        -0.8427456675793497,
        -0.6628594187505333,
        -0.7338823976558461,
        -0.28974156155469544,
    ],
}


@pytest.mark.parametrize("env_class", [GazeControlEnv, GazeControlNonLinearEnv])
def test_rewards_are_the_recorded_ones(env_class):
    env = env_class()
    env.set_task(env.sample_tasks(4, seed=7)[1])
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rewards = [env.step(rng.uniform(-1, 1, 2).astype(np.float32))[1] for _ in RECORDED_REWARDS[env_class]]
    np.testing.assert_allclose(rewards, RECORDED_REWARDS[env_class], rtol=1e-12)


def test_mlp_reward_applies_the_layers_and_their_activations():
    # Two hidden layers of one unit, a sigmoid and then the identity, and the linear output layer.
    task = {
        "weights": [np.array([[1.0], [2.0], [-1.0]]), np.array([[3.0]]), np.array([[0.5]])],
        "biases": [np.array([0.5]), np.array([-1.0]), np.array([2.0])],
        "sigmoid": np.array([True, False]),
    }
    hidden = 1.0 / (1.0 + np.exp(-(1.0 * 0.2 + 2.0 * -0.5 - 1.0 * -1.0 + 0.5)))
    expected = 0.5 * (3.0 * hidden - 1.0) + 2.0
    assert mlp_reward(task, (0.2, -0.5, -1.0)) == pytest.approx(expected, rel=1e-12)


def test_the_encoding_grid_is_the_scenes_component_levels():
    grid = np.array(GazeControlNonLinearEnv(task_encoding="values").encoding_grid)
    assert grid.shape == (27, 3)
    face = 2.0 - np.exp(-1.0)
    np.testing.assert_allclose(np.unique(grid[:, 0]), [0.0, face, 2 * face])
    np.testing.assert_allclose(np.unique(grid[:, 1]), [-0.5, 0.0, 2.0])
    np.testing.assert_allclose(np.unique(grid[:, 2]), [-16 * 0.16, -0.4 * 16 * 0.16, 0.0])
    literal = np.array(GazeControlNonLinearEnv(task_encoding="values", movement_penalty="action").encoding_grid)
    np.testing.assert_allclose(np.unique(literal[:, 2]), [-16.0, -6.4, 0.0])  # |a| = 1 costs 16
    lower = np.array(GazeControlNonLinearEnv(task_encoding="values", visual_reading="one_step_lower").encoding_grid)
    np.testing.assert_allclose(np.unique(lower[:, 0]), [0.0, 1.0, 2.0])  # a face kept in view earns 1


def test_the_values_encoding_is_the_tasks_reward_on_the_encoding_grid_on_a_log_scale():
    env = GazeControlNonLinearEnv(task_encoding="values")
    task = env.sample_tasks(1, seed=3)[0]
    encoding = env.encode_task(task)
    assert encoding.shape == (env.task_encoding_size,) == (27,)
    env.set_task(task)
    for value, (vis, aud, mov) in zip(encoding, env.encoding_grid, strict=True):
        reward = env.combine({"vis": vis, "aud": aud, "mov": mov})
        assert value == pytest.approx(np.sign(reward) * np.log1p(abs(reward)), rel=1e-6)
    other = env.sample_tasks(2, seed=4)
    assert not np.allclose(env.encode_task(other[0]), env.encode_task(other[1]))


def test_the_default_encoding_stays_the_padded_weights_and_a_bad_name_is_refused():
    weights = GazeControlNonLinearEnv()
    task = weights.sample_tasks(1, seed=3)[0]
    assert weights.task_encoding_size == 121 == weights.encode_task(task).shape[0]
    first_row = np.asarray(task["weights"][0])[0]  # the first input's weights into the first hidden layer
    np.testing.assert_allclose(weights.encode_task(task)[: len(first_row)], first_row, rtol=1e-6)
    with pytest.raises(ValueError, match="task_encoding must be one of weights, values, got 'slopes'"):
        GazeControlNonLinearEnv(task_encoding="slopes")


def test_an_oracle_observes_the_values_encoding_after_the_scene():
    env = TaskEncodingWrapper(GazeControlNonLinearEnv(task_encoding="values"))
    task = env.unwrapped.sample_tasks(1, seed=5)[0]
    env.unwrapped.set_task(task)
    observation, _ = env.reset(seed=0)
    assert observation.shape == (996 + 27,)
    np.testing.assert_allclose(observation[996:], env.unwrapped.encode_task(task))
