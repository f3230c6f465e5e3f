"""Gaze control: a pan-tilt camera that should look at people, especially speakers (ENVIRONMENTS.md 3).

Two task families share one scene: :class:`GazeControlEnv` (a task is a convex weighting of the three reward
components) and :class:`GazeControlNonLinearEnv` (a task is a small random MLP of them).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.config import (
    build_config,
    config_error,
    config_keywords,
    finite_number,
    integer_pair,
    interval,
    number_pair,
    one_of,
    point_in_box,
    probability,
    store,
)
from envs.rendering import Canvas, check_render_mode
from envs.weight_tasks import ConvexWeightTasks

# The OpenPose/COCO body landmarks, in COCO order, and a skeleton template: offsets (x, y) from the face
# point in scene units for a body of scale 1. The person faces the camera, so their right is the image left.
LANDMARK_NAMES = (
    "nose",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_eye",
    "left_eye",
    "right_ear",
    "left_ear",
)
SKELETON_TEMPLATE = np.array(
    [
        (0.0, 0.0),
        (0.0, -0.05),
        (-0.04, -0.05),
        (-0.06, -0.11),
        (-0.06, -0.17),
        (0.04, -0.05),
        (0.06, -0.11),
        (0.06, -0.17),
        (-0.03, -0.18),
        (-0.03, -0.28),
        (-0.03, -0.38),
        (0.03, -0.18),
        (0.03, -0.28),
        (0.03, -0.38),
        (-0.01, 0.01),
        (0.01, 0.01),
        (-0.02, 0.0),
        (0.02, 0.0),
    ]
)
# Bones drawn by ``render`` (pairs of landmark indices).
SKELETON_EDGES = ((0, 1), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7), (1, 8), (8, 9), (9, 10), (1, 11))
SKELETON_EDGES += ((11, 12), (12, 13), (0, 14), (0, 15), (14, 16), (15, 17))
COMPONENT_NAMES = ("vis", "aud", "mov")
# Reward constants (ENVIRONMENTS.md 3), shared by the pure reward function and the env's defaults.
FACE_REWARD = 2.0  # the 2 of 2 - exp(-t_p)
SPEAKER_REWARD = 2.0
UNSEEN_SPEAKER_PENALTY = -0.5
MOVEMENT_WEIGHT = 16.0
MOVEMENT_PENALTIES = ("displacement", "action")
# How R_vis reads t_p, as the steps subtracted from "steps since the face was last seen, before this frame":
# literally (a face seen in the previous frame has t_p = 1), or one step lower (t_p = 0 there, so a face kept in
# view earns face_reward - 1, the paper's "close to 1"); docs/environments.md has what each gives the reference
# policies.
VISUAL_OFFSETS = {"literal": 0.0, "one_step_lower": 1.0}
VISUAL_READINGS = tuple(VISUAL_OFFSETS)
# Oracle task encodings of the non-linear tasks: the MLP's parameters, or the reward it gives at 27 component
# values (see encoding_grid), which a policy can read without having to emulate the MLP.
TASK_ENCODINGS = ("weights", "values")
# Of the movement component's full-pan value, the "some movement" level of the encoding grid.
SOME_MOVEMENT = 0.4


def gaze_reward_components(
    face_in_view: np.ndarray,
    steps_since_seen: np.ndarray,
    speaking: np.ndarray,
    movement: float,
    movement_weight: float = MOVEMENT_WEIGHT,
    unseen_speaker_penalty: float = UNSEEN_SPEAKER_PENALTY,
    speaker_reward: float = SPEAKER_REWARD,
    face_reward: float = FACE_REWARD,
) -> dict[str, float]:
    """The three raw gaze reward components of one frame.

    :param face_in_view: bool per person, whether the face point is in the field of view.
    :param steps_since_seen: steps since each person was last seen, before this frame (``inf`` = never).
    :param speaking: bool per person.
    :param movement: the displacement norm of the head (or the action norm, for the literal reading).
    :return: ``{"vis": sum over faces in view of 2 - exp(-t), "aud": 0 if nobody speaks, -0.5 if no speaker is
        in view, else 2 * speakers in view, "mov": -16 * movement}``.
    """
    vis = float(np.sum(face_reward - np.exp(-steps_since_seen[face_in_view])))
    speakers_in_view = int(np.count_nonzero(speaking & face_in_view))
    aud = unseen_speaker_penalty if np.any(speaking) else 0.0
    if speakers_in_view:
        aud = speaker_reward * speakers_in_view
    return {"vis": vis, "aud": float(aud), "mov": -movement_weight * float(movement)}


@dataclasses.dataclass(frozen=True)
class GazeControlConfig:
    """The constants of the gaze-control scene (ENVIRONMENTS.md 3 gives the defaults), checked once here.

    Frozen: a config is a value that several envs may share. ``__post_init__`` raises a :class:`ValueError`
    naming the field and what it allows, and stores each value normalised (floats, ints, tuples; the skeleton
    template as a tuple of (x, y) tuples), so a config written with YAML lists equals one written with tuples.
    Change a field with :func:`dataclasses.replace`.

    :param scene_size: (width, height) of the scene.
    :param fov_size: (width, height) of the field of view.
    :param pan_step: head displacement along x at ``|a_pan| = 1``.
    :param tilt_step: head displacement along y at ``|a_tilt| = 1``.
    :param n_people_range: interval of the number of people per episode (integers, at least 1).
    :param face_x_range: interval of the face x positions (people stay in it).
    :param face_y_range: interval of the face y positions (people stay in it).
    :param body_scale_range: interval of the skeleton scales.
    :param skeleton_template: landmark offsets from the face, shape (18, 2) (default ``SKELETON_TEMPLATE``).
    :param jitter_std: standard deviations (x, y) of the per-step jitter.
    :param walk_probability: probability per step that a standing person starts walking.
    :param walk_speed: walking speed (scene units per step).
    :param walk_steps_range: interval of the number of steps of a walk.
    :param speak_start_probability: silent -> speaking probability per step.
    :param speak_stop_probability: speaking -> silent probability per step.
    :param landmark_grid: cells (x, y) of each landmark map over the FOV.
    :param audio_grid: cells (x, y) of the audio map over the scene.
    :param movement_weight: the 16 of ``R_mov``.
    :param movement_penalty: ``"displacement"`` (default) or ``"action"`` (the literal reading).
    :param face_reward: the 2 of ``2 - exp(-t_p)``.
    :param visual_reading: how ``R_vis`` reads ``t_p``: ``"literal"`` (default; the steps since the face was
        last seen, before this frame: a face kept in view earns ``2 - exp(-1)`` = 1.63 a frame) or
        ``"one_step_lower"`` (one step fewer: it earns 1, the paper's "close to 1").
    :param speaker_reward: ``R_aud`` per speaker in the FOV.
    :param unseen_speaker_penalty: ``R_aud`` when people speak but none is in the FOV.
    :param start_head: the head position at reset (default the scene centre).
    """

    scene_size: tuple[float, float] = (2.0, 1.0)
    fov_size: tuple[float, float] = (0.4, 0.3)
    pan_step: float = 0.16
    tilt_step: float = 0.11
    n_people_range: tuple[int, int] = (2, 5)
    face_x_range: tuple[float, float] = (0.1, 1.9)
    face_y_range: tuple[float, float] = (0.55, 0.8)
    body_scale_range: tuple[float, float] = (0.8, 1.2)
    skeleton_template: tuple[tuple[float, float], ...] | None = None
    jitter_std: tuple[float, float] = (0.01, 0.003)
    walk_probability: float = 0.02
    walk_speed: float = 0.02
    walk_steps_range: tuple[int, int] = (10, 50)
    speak_start_probability: float = 0.02
    speak_stop_probability: float = 0.10
    landmark_grid: tuple[int, int] = (7, 7)
    audio_grid: tuple[int, int] = (14, 8)
    movement_weight: float = MOVEMENT_WEIGHT
    movement_penalty: str = "displacement"
    face_reward: float = FACE_REWARD
    visual_reading: str = "literal"
    speaker_reward: float = SPEAKER_REWARD
    unseen_speaker_penalty: float = UNSEEN_SPEAKER_PENALTY
    start_head: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        """Check every field (the scene and FOV before what must fit in them) and store it normalised."""
        width, height = number_pair("scene_size", self.scene_size, 0, low_open=True)
        fov = number_pair("fov_size", self.fov_size, 0, low_open=True)
        if fov[0] > width or fov[1] > height:
            requirement = f"two finite numbers in (0, {width:g}] x (0, {height:g}]"
            raise config_error("fov_size", requirement, self.fov_size, why="the field of view must fit in the scene")
        head_low, head_high = (fov[0] / 2, fov[1] / 2), (width - fov[0] / 2, height - fov[1] / 2)
        store(
            self,
            scene_size=(width, height),
            fov_size=fov,
            pan_step=finite_number("pan_step", self.pan_step, 0),
            tilt_step=finite_number("tilt_step", self.tilt_step, 0),
            n_people_range=interval(
                "n_people_range", self.n_people_range, 1, integers=True, why="a scene needs people"
            ),
            face_x_range=interval("face_x_range", self.face_x_range, 0, width, why="inside the scene"),
            face_y_range=interval("face_y_range", self.face_y_range, 0, height, why="inside the scene"),
            body_scale_range=interval("body_scale_range", self.body_scale_range, 0, low_open=True),
            skeleton_template=_skeleton_template(self.skeleton_template),
            jitter_std=number_pair("jitter_std", self.jitter_std, 0),
            walk_probability=probability("walk_probability", self.walk_probability),
            walk_speed=finite_number("walk_speed", self.walk_speed, 0),
            walk_steps_range=interval("walk_steps_range", self.walk_steps_range, 1, integers=True),
            speak_start_probability=probability("speak_start_probability", self.speak_start_probability),
            speak_stop_probability=probability("speak_stop_probability", self.speak_stop_probability),
            landmark_grid=integer_pair("landmark_grid", self.landmark_grid),
            audio_grid=integer_pair("audio_grid", self.audio_grid),
            movement_weight=finite_number("movement_weight", self.movement_weight, 0),
            movement_penalty=one_of("movement_penalty", self.movement_penalty, MOVEMENT_PENALTIES),
            face_reward=finite_number("face_reward", self.face_reward),
            visual_reading=one_of("visual_reading", self.visual_reading, VISUAL_READINGS),
            speaker_reward=finite_number("speaker_reward", self.speaker_reward),
            unseen_speaker_penalty=finite_number("unseen_speaker_penalty", self.unseen_speaker_penalty),
            start_head=point_in_box(
                "start_head",
                self.start_head,
                head_low,
                head_high,
                why="the whole FOV stays in the scene",
                none_means="the scene centre",
            ),
        )


def _skeleton_template(template: Any) -> tuple[tuple[float, float], ...] | None:
    """``None`` (``SKELETON_TEMPLATE``) or finite landmark offsets of ``SKELETON_TEMPLATE``'s shape, as tuples."""
    if template is None:
        return None
    try:
        offsets = np.array(template, dtype=np.float64)
    except (TypeError, ValueError):
        offsets = np.full(0, np.nan)
    if offsets.shape != SKELETON_TEMPLATE.shape or not np.all(np.isfinite(offsets)):
        raise ValueError(
            f"skeleton_template must be finite (x, y) offsets of the {len(LANDMARK_NAMES)} landmarks "
            f"{LANDMARK_NAMES}, shape {SKELETON_TEMPLATE.shape}; got shape {offsets.shape}."
        )
    return tuple((float(x), float(y)) for x, y in offsets)


@dataclasses.dataclass(frozen=True)
class GazeControlNonLinearConfig(GazeControlConfig):
    """The constants of :class:`GazeControlNonLinearEnv`: the scene's and those of its random reward MLPs.

    :param hidden_layers_range: interval of the number of hidden layers.
    :param hidden_units_range: interval of the width of each hidden layer.
    :param sigmoid_probability: probability that a hidden layer's activation is a sigmoid.
    :param task_encoding: what ``encode_task`` gives an oracle: ``"weights"`` (default; the MLP's parameters)
        or ``"values"`` (the reward at the 27 component values of :func:`encoding_grid`).
    """

    hidden_layers_range: tuple[int, int] = (1, 3)
    hidden_units_range: tuple[int, int] = (4, 6)
    sigmoid_probability: float = 0.75
    task_encoding: str = "weights"

    def __post_init__(self) -> None:
        """Check the scene's fields, then the MLPs'."""
        super().__post_init__()
        store(
            self,
            hidden_layers_range=interval("hidden_layers_range", self.hidden_layers_range, 1, integers=True),
            hidden_units_range=interval("hidden_units_range", self.hidden_units_range, 1, integers=True),
            sigmoid_probability=probability("sigmoid_probability", self.sigmoid_probability),
            task_encoding=one_of("task_encoding", self.task_encoding, TASK_ENCODINGS),
        )


class _GazeControlBase(gym.Env):
    """The gaze-control scene and dynamics; subclasses define the task family (how components combine).

    :param render_mode: ``None`` or ``"rgb_array"``.
    :param config: the constants, of the class's ``config_class`` (default: its defaults).
    :param overrides: any fields of ``config_class`` as keywords (``n_people_range=(3, 3)``), with the same
        meanings and defaults; given with ``config``, they replace its fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    config_class: type[GazeControlConfig] = GazeControlConfig

    @config_keywords(GazeControlConfig)
    def __init__(self, *, render_mode: str | None = None, config: GazeControlConfig | None = None, **overrides: Any):
        self.config = config = build_config(self.config_class, config, overrides, type(self).__name__)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._read_config(config)
        self._build_spaces()
        self._head = self.start_head.copy()
        self._step_count = 0
        self.place_people(self.scene_size / 2 * np.array([[1.0, 1.3]]))  # a placeholder scene until reset
        self._task: Any = None
        self.set_task(self.sample_tasks(1, seed=0)[0])

    def _read_config(self, config: GazeControlConfig) -> None:
        """The constants as the arrays the dynamics use."""
        self.scene_size = np.array(config.scene_size)
        self.fov_size = np.array(config.fov_size, dtype=np.float64)
        self.head_step = np.array([config.pan_step, config.tilt_step], dtype=np.float64)
        self.n_people_range = config.n_people_range
        self.face_low = np.array([config.face_x_range[0], config.face_y_range[0]], dtype=np.float64)
        self.face_high = np.array([config.face_x_range[1], config.face_y_range[1]], dtype=np.float64)
        self.body_scale_range = config.body_scale_range
        template = config.skeleton_template
        self.skeleton_template = SKELETON_TEMPLATE if template is None else np.array(template, dtype=np.float64)
        self.jitter_std = np.array(config.jitter_std, dtype=np.float64)
        self.walk_probability = config.walk_probability
        self.walk_speed = config.walk_speed
        self.walk_steps_range = config.walk_steps_range
        self.speak_start_probability = config.speak_start_probability
        self.speak_stop_probability = config.speak_stop_probability
        self.landmark_grid = config.landmark_grid
        self.audio_grid = config.audio_grid
        self.movement_weight = config.movement_weight
        self.movement_penalty = config.movement_penalty
        self.face_reward = config.face_reward
        self._visual_offset = VISUAL_OFFSETS[config.visual_reading]
        self.speaker_reward = config.speaker_reward
        self.unseen_speaker_penalty = config.unseen_speaker_penalty
        # The head (FOV centre) is clipped so that the whole FOV stays in the scene.
        self.head_low = self.fov_size / 2
        self.head_high = self.scene_size - self.fov_size / 2
        start = config.start_head
        self.start_head = self.scene_size / 2 if start is None else np.array(start, dtype=np.float64)

    def _build_spaces(self) -> None:
        """The observation layout (landmark maps, audio map, head), the spaces and the observation buffer."""
        n_landmarks = len(LANDMARK_NAMES)
        self._landmark_cells = self.landmark_grid[0] * self.landmark_grid[1]
        self._audio_offset = n_landmarks * self._landmark_cells
        self._head_offset = self._audio_offset + self.audio_grid[0] * self.audio_grid[1]
        high = np.ones(self._head_offset + 2, dtype=np.float32)
        high[self._head_offset :] = self.scene_size
        self.observation_space = spaces.Box(np.zeros_like(high), high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._landmark_index_base = np.arange(n_landmarks) * self._landmark_cells
        self._observation = np.zeros(self._head_offset + 2, dtype=np.float32)

    # -- task family (subclasses) ---------------------------------------------------------------------
    def sample_tasks(self, n: int, seed: int) -> list:
        """Draw ``n`` tasks of the family; a pure function of ``seed``."""
        raise NotImplementedError

    def set_task(self, task: Any) -> None:
        """Validate and set the task for the following episodes."""
        raise NotImplementedError

    def get_task(self) -> Any:
        """Return a copy of the current task."""
        raise NotImplementedError

    def combine(self, components: dict[str, float]) -> float:
        """The task's reward from the raw components ``{"vis", "aud", "mov"}``."""
        raise NotImplementedError

    # -- scene ----------------------------------------------------------------------------------------
    def place_people(
        self,
        faces: np.ndarray,
        scales: np.ndarray | None = None,
        speaking: np.ndarray | None = None,
        steps_since_seen: np.ndarray | None = None,
        head: np.ndarray | None = None,
    ) -> np.ndarray:
        """Set the scene by hand (for tests and analysis) and return its observation.

        :param faces: face points, shape (N, 2); N may differ from ``n_people_range``.
        :param scales: body scales, shape (N,) (default 1).
        :param speaking: bool per person (default nobody speaks).
        :param steps_since_seen: ``t_p`` as the next ``step`` will count it: 1 = seen in the current frame
            (default ``inf``, never seen).
        :param head: the FOV centre (default: keep the current one), clipped to the allowed box.
        """
        faces = np.array(faces, dtype=np.float64).reshape(-1, 2)
        n = len(faces)
        if n == 0:
            raise ValueError("place_people needs at least one face.")
        self._faces = faces
        self._scales = np.ones(n) if scales is None else np.array(scales, dtype=np.float64).reshape(n)
        self._speaking = np.zeros(n, dtype=bool) if speaking is None else np.array(speaking, dtype=bool).reshape(n)
        since = np.full(n, np.inf) if steps_since_seen is None else np.array(steps_since_seen, dtype=np.float64)
        self._last_seen = self._step_count + 1 - since.reshape(n)
        self._walk_velocity = np.zeros(n)
        self._walk_steps_left = np.zeros(n, dtype=np.int64)
        if head is not None:
            self._head = np.clip(np.asarray(head, dtype=np.float64), self.head_low, self.head_high)
        return self._observe()

    def landmarks(self) -> np.ndarray:
        """All body landmarks in scene coordinates, shape (N, 18, 2)."""
        return self._faces[:, None, :] + self._scales[:, None, None] * self.skeleton_template

    def faces_in_view(self) -> np.ndarray:
        """Bool per person: whether the face point lies in the current FOV."""
        return np.all(np.abs(self._faces - self._head) < self.fov_size / 2, axis=1)

    # -- dynamics -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        n = int(rng.integers(self.n_people_range[0], self.n_people_range[1] + 1))
        faces = rng.uniform(self.face_low, self.face_high, size=(n, 2))
        scales = rng.uniform(*self.body_scale_range, size=n)
        # Start the speaking chain in its stationary distribution so the first steps look like the rest.
        p_speaking = self.speak_start_probability / max(
            self.speak_start_probability + self.speak_stop_probability, 1e-12
        )
        speaking = rng.random(n) < p_speaking
        self._step_count = 0
        self._head = self.start_head.copy()
        observation = self.place_people(faces, scales, speaking, head=self._head)
        # The first frame counts as a sighting of the faces already in view.
        self._last_seen[self.faces_in_view()] = 0
        return observation, {}

    def step(self, action: np.ndarray):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        previous = self._head
        self._head = np.minimum(np.maximum(previous + self.head_step * action, self.head_low), self.head_high)
        if self.movement_penalty == "displacement":
            movement = math.hypot(self._head[0] - previous[0], self._head[1] - previous[1])
        else:
            movement = math.hypot(action[0], action[1])
        self._step_count += 1
        self._move_people()
        in_view = self.faces_in_view()
        components = gaze_reward_components(
            in_view,
            self._step_count - self._last_seen - self._visual_offset,
            self._speaking,
            movement,
            self.movement_weight,
            self.unseen_speaker_penalty,
            self.speaker_reward,
            self.face_reward,
        )
        self._last_seen[in_view] = self._step_count
        info = {"reward_components": components}
        return self._observe(), self.combine(components), False, False, info

    def _move_people(self) -> None:
        """Jitter, occasional horizontal walks and the speaking Markov chain, vectorised over people."""
        n = len(self._faces)
        uniforms = self.np_random.random((4, n))
        jitter = self.np_random.standard_normal((n, 2)) * self.jitter_std
        start = (self._walk_steps_left == 0) & (uniforms[0] < self.walk_probability)
        low, high = self.walk_steps_range
        self._walk_steps_left[start] = low + (uniforms[2][start] * (high - low + 1)).astype(np.int64)
        self._walk_velocity[start] = np.where(uniforms[1][start] < 0.5, -self.walk_speed, self.walk_speed)
        self._faces += jitter
        self._faces[:, 0] += self._walk_velocity
        self._walk_steps_left[self._walk_steps_left > 0] -= 1
        self._walk_velocity[self._walk_steps_left == 0] = 0.0
        # Keep people inside their band; a walker reaching a side turns back.
        clipped = np.clip(self._faces, self.face_low, self.face_high)
        bounced = clipped[:, 0] != self._faces[:, 0]
        self._walk_velocity[bounced] *= -1.0
        self._faces = clipped
        self._speaking = np.where(
            self._speaking, uniforms[3] >= self.speak_stop_probability, uniforms[3] < self.speak_start_probability
        )

    def _observe(self) -> np.ndarray:
        observation = self._observation
        observation.fill(0.0)
        grid = self.landmark_grid
        # Landmark cells over the FOV: 18 maps, each flattened as x cell * grid_y + y cell.
        corner = self._head - self.fov_size / 2
        cells = np.floor((self.landmarks() - corner) * (np.array(grid) / self.fov_size)).astype(np.int64)
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < grid[0]) & (cells[..., 1] >= 0) & (cells[..., 1] < grid[1])
        flat = self._landmark_index_base + cells[..., 0] * grid[1] + cells[..., 1]
        observation[flat[inside]] = 1.0
        # Audio cells over the whole scene, where a speaking face is.
        audio = self.audio_grid
        speaker_cells = np.floor(self._faces[self._speaking] * (np.array(audio) / self.scene_size)).astype(np.int64)
        speaker_cells = np.minimum(speaker_cells, np.array(audio) - 1)
        observation[self._audio_offset + speaker_cells[:, 0] * audio[1] + speaker_cells[:, 1]] = 1.0
        observation[self._head_offset :] = self._head
        return observation.copy()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        pixels_per_unit = 250
        width, height = (round(float(v) * pixels_per_unit) for v in self.scene_size)
        canvas = Canvas(width, height, (0.0, self.scene_size[0]), (0.0, self.scene_size[1]), background=(235, 235, 228))
        landmarks = self.landmarks()
        for person, points in enumerate(landmarks):
            body = (200, 70, 50) if self._speaking[person] else (90, 90, 110)
            for a, b in SKELETON_EDGES:
                canvas.segment(points[a], points[b], 0.008, body)
            for point in points:
                canvas.disc(point, 0.008, (40, 40, 40))
            if self._speaking[person]:
                canvas.ring(self._faces[person], 0.05, 0.01, (220, 40, 40))
            canvas.disc(self._faces[person], 0.025, (240, 180, 140))
        lower, upper = self._head - self.fov_size / 2, self._head + self.fov_size / 2
        canvas.rectangle(lower, upper, (30, 90, 220), fill=False, width=0.008)
        canvas.disc(self._head, 0.01, (30, 90, 220))
        return canvas.image


_DOCSTRING_COMMON = """
    **Scene**: ``[0, 2] x [0, 1]`` with 2-5 people (drawn per episode). Each person has a face point
    (``x ~ U(0.1, 1.9)``, ``y ~ U(0.55, 0.8)``) and 18 COCO body landmarks from one skeleton template below it,
    scaled by ``U(0.8, 1.2)``. People jitter (std 0.01 horizontally, 0.003 vertically), start walking sideways
    at 0.02 per step for 10-50 steps with probability 0.02 per step, and speak by a two-state Markov chain
    (silent -> speaking 0.02, speaking -> silent 0.10). The camera's field of view (FOV) is 0.4 x 0.3,
    centred on the head position ``c``, which starts at the scene centre and is clipped to
    ``[0.2, 1.8] x [0.15, 0.85]``.

    **Observation** ``Box(0, high, (996,))``:

    | index    | meaning                                                                                    |
    |----------|--------------------------------------------------------------------------------------------|
    | 0-881    | 18 landmark maps of 7 x 7 cells over the FOV (landmark ``l``, x cell ``i``, y cell ``j`` at |
    |          | ``49 l + 7 i + j``); a cell is 1 where that landmark of any person falls                   |
    | 882-993  | audio map of 14 x 8 cells over the scene (``882 + 8 i + j``); 1 where a speaking face is     |
    | 994-995  | the head position ``c`` (scene units)                                                      |

    **Action** ``Box(-1, 1, (2,))``: pan and tilt, ``c += (0.16 a_pan, 0.11 a_tilt)``, then clipped.

    **Reward components** (``info["reward_components"]``):

    - ``vis``: sum over faces in the FOV of ``2 - exp(-t_p)``, ``t_p`` the steps since person ``p`` was last
      in view before this frame (never seen: ``+2``). Faces in view at ``reset`` count as seen at step 0.
      ``visual_reading="one_step_lower"``: ``t_p`` one step fewer (a face kept in view earns 1, not 1.63).
    - ``aud``: 0 if nobody speaks, -0.5 if nobody speaking is in the FOV, else 2 per speaker in the FOV.
    - ``mov``: ``-16 |displacement of c|`` (``movement_penalty="action"``: ``-16 |a|``, the paper's literal
      reading).

    **Episode end**: never terminates; ``gym.make`` truncates after 1000 steps.

    Hand-built scenes: :meth:`place_people`; the pure reward: :func:`gaze_reward_components`.

    **Constructor**: each constant above is a keyword argument, a field of the env's ``config_class``
    (:class:`GazeControlConfig`, or :class:`GazeControlNonLinearConfig` for the non-linear family; documented
    there, with the defaults of ENVIRONMENTS.md 3), which checks it; ``config=`` gives them all at once, and
    keywords given with it replace its fields. The env reads its constants from ``self.config``.
    ``render_mode``: ``None`` or ``"rgb_array"``.
"""


class GazeControlEnv(ConvexWeightTasks, _GazeControlBase):
    __doc__ = (
        """Gaze control with linear tasks: ``R = w_vis R_vis + w_aud R_aud + w_mov R_mov``.

    **Task**: the weights ``w``, a float array of shape (3,) in the order (vis, aud, mov); ``sample_tasks``
    draws them uniformly from the simplex (Dirichlet(1, 1, 1)). The task persists across ``reset``.
"""
        + _DOCSTRING_COMMON
    )

    task_components = COMPONENT_NAMES

    def combine(self, components: dict[str, float]) -> float:
        weights = self._task
        return float(weights[0] * components["vis"] + weights[1] * components["aud"] + weights[2] * components["mov"])


class GazeControlNonLinearEnv(_GazeControlBase):
    __doc__ = (
        """Gaze control with non-linear tasks: ``R = f(R_vis, R_aud, R_mov)`` with ``f`` a random small MLP.

    **Task**: a dict with ``"weights"`` (list of arrays of shapes (3, h_1), (h_1, h_2), ..., (h_L, 1)),
    ``"biases"`` (list of arrays of shapes (h_1,), ..., (1,)) and ``"sigmoid"`` (bool array of shape (L,),
    the activation of each hidden layer: sigmoid if true, else the identity). ``sample_tasks`` draws ``L``
    uniformly in ``hidden_layers_range`` (1-3), each width uniformly in ``hidden_units_range`` (4-6), each
    activation a sigmoid with probability ``sigmoid_probability`` (0.75), and all weights and biases from
    N(0, 1). The output layer is linear. The task persists across ``reset``.

    :param hidden_layers_range: interval of the number of hidden layers.
    :param hidden_units_range: interval of the width of each hidden layer.
    :param sigmoid_probability: probability that a hidden layer's activation is a sigmoid.
    :param task_encoding: the oracle's view of a task (``encode_task``): ``"weights"`` (default), the MLP's
        parameters zero-padded to the largest MLP, or ``"values"``, the reward at the 27 component values of
        :func:`encoding_grid` (on a symmetric log scale). From the weights, what a task pays for a face, a
        speaker or movement is a non-linear function an oracle must learn; the values give it at those
        points.
"""
        + _DOCSTRING_COMMON
    )

    config_class = GazeControlNonLinearConfig

    @config_keywords(GazeControlNonLinearConfig)
    def __init__(
        self, *, render_mode: str | None = None, config: GazeControlNonLinearConfig | None = None, **overrides: Any
    ):
        config = build_config(GazeControlNonLinearConfig, config, overrides, type(self).__name__)
        # sample_tasks needs these while the scene's constructor draws the first task.
        self.hidden_layers_range = config.hidden_layers_range
        self.hidden_units_range = config.hidden_units_range
        self.sigmoid_probability = config.sigmoid_probability
        self.task_encoding = config.task_encoding
        super().__init__(render_mode=render_mode, config=config)
        self.encoding_grid = encoding_grid(config)

    def sample_tasks(self, n: int, seed: int) -> list[dict[str, Any]]:
        """Draw ``n`` random MLPs; a pure function of ``seed``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        rng = np.random.default_rng(seed)
        tasks = []
        for _ in range(n):
            n_hidden = int(rng.integers(self.hidden_layers_range[0], self.hidden_layers_range[1] + 1))
            widths = rng.integers(self.hidden_units_range[0], self.hidden_units_range[1] + 1, size=n_hidden)
            sizes = [len(COMPONENT_NAMES), *map(int, widths), 1]
            weights = [rng.standard_normal((a, b)) for a, b in itertools.pairwise(sizes)]
            biases = [rng.standard_normal(b) for b in sizes[1:]]
            sigmoid = rng.random(n_hidden) < self.sigmoid_probability
            tasks.append({"weights": weights, "biases": biases, "sigmoid": sigmoid})
        return tasks

    def set_task(self, task: dict[str, Any]) -> None:
        """Set the reward MLP for the following episodes (validated layer by layer)."""
        expected = "a dict with 'weights', 'biases' (lists of arrays) and 'sigmoid' (bool array, one per hidden layer)"
        if not isinstance(task, dict) or set(task) != {"weights", "biases", "sigmoid"}:
            raise ValueError(f"A non-linear gaze task is {expected}, got {task!r}.")
        weights = [np.array(w, dtype=np.float64) for w in task["weights"]]
        biases = [np.array(b, dtype=np.float64) for b in task["biases"]]
        sigmoid = np.array(task["sigmoid"], dtype=bool).reshape(-1)
        if len(weights) < 1 or len(biases) != len(weights) or len(sigmoid) != len(weights) - 1:
            raise ValueError(
                f"A non-linear gaze task is {expected}; got {len(weights)} weights, {len(biases)} biases and "
                f"{len(sigmoid)} activations (need L + 1, L + 1 and L)."
            )
        width = len(COMPONENT_NAMES)
        for index, (w, b) in enumerate(zip(weights, biases, strict=True)):
            out = 1 if index == len(weights) - 1 else (w.shape[1] if w.ndim == 2 else -1)
            if w.ndim != 2 or w.shape[0] != width or w.shape[1] != out or b.shape != (out,):
                raise ValueError(
                    f"Layer {index} of a non-linear gaze task must have weights ({width}, h) and biases (h,), the last "
                    f"layer h = 1; got {w.shape} and {b.shape}."
                )
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"Layer {index} of a non-linear gaze task has non-finite values.")
            width = out
        self._task = {"weights": weights, "biases": biases, "sigmoid": sigmoid}

    def get_task(self) -> dict[str, Any]:
        """Return a deep copy of the MLP."""
        return {
            "weights": [w.copy() for w in self._task["weights"]],
            "biases": [b.copy() for b in self._task["biases"]],
            "sigmoid": self._task["sigmoid"].copy(),
        }

    @property
    def task_encoding_size(self) -> int:
        """Length of :meth:`encode_task`: with ``"weights"`` 121 for the default ranges, with ``"values"`` 27."""
        if self.task_encoding == "values":
            return len(self.encoding_grid)
        layers, width, inputs = self.hidden_layers_range[1], self.hidden_units_range[1], len(COMPONENT_NAMES)
        hidden = (inputs + 1) * width + (layers - 1) * (width + 1) * width
        return hidden + (width + 1) + 2 * layers

    def encode_task(self, task: dict[str, Any]) -> np.ndarray:
        """The task as a fixed-length vector for an oracle policy, as ``task_encoding`` says.

        ``"values"``: the task's reward ``r`` at each (vis, aud, mov) of ``self.encoding_grid``, as
        ``sign(r) log(1 + |r|)`` (the rewards span about -70 to 70 at the grid; the log keeps their order and
        sign on the scale of the scene's observation). ``"weights"``: the MLP zero-padded to the largest one,
        as follows.

        The hidden layers fill the first of ``hidden_layers_range[1]`` slots, each a (weights, biases)
        block padded to ``hidden_units_range[1]`` units (an unused slot is all zeros); then the output
        layer, padded the same way; then per slot a "used" flag and a "sigmoid" flag.
        """
        if self.task_encoding == "values":
            rewards = np.array([mlp_reward(task, point) for point in self.encoding_grid])
            return (np.sign(rewards) * np.log1p(np.abs(rewards))).astype(np.float32)
        n_slots, width = self.hidden_layers_range[1], self.hidden_units_range[1]
        weights, biases = task["weights"], task["biases"]
        n_hidden = len(weights) - 1
        blocks = []
        for slot in range(n_slots):
            inputs = len(COMPONENT_NAMES) if slot == 0 else width
            block = np.zeros((inputs + 1, width))
            if slot < n_hidden:
                w, b = np.asarray(weights[slot]), np.asarray(biases[slot])
                block[: w.shape[0], : w.shape[1]] = w
                block[inputs, : b.shape[0]] = b
            blocks.append(block.reshape(-1))
        output = np.zeros(width + 1)
        w_out = np.asarray(weights[-1]).reshape(-1)
        output[: w_out.shape[0]] = w_out
        output[width] = np.asarray(biases[-1]).reshape(-1)[0]
        flags = np.zeros((n_slots, 2))
        flags[:n_hidden, 0] = 1
        flags[:n_hidden, 1] = np.asarray(task["sigmoid"], dtype=float)
        return np.concatenate([*blocks, output, flags.reshape(-1)]).astype(np.float32)

    def combine(self, components: dict[str, float]) -> float:
        return mlp_reward(self._task, (components["vis"], components["aud"], components["mov"]))


def encoding_grid(config: GazeControlNonLinearConfig) -> tuple[tuple[float, float, float], ...]:
    """The 27 (vis, aud, mov) points of the ``"values"`` task encoding, from the env's reward constants.

    vis: no face in view, one kept in view (``face_reward - exp(-1)``: seen the step before; ``face_reward - 1``
    with ``visual_reading="one_step_lower"``), two; aud: an
    unseen speaker, nobody speaking, one speaker in view; mov: none, ``SOME_MOVEMENT`` of a full pan, a full
    pan (``movement_weight`` times ``pan_step`` with the displacement penalty, times 1 with the action one).
    With the default constants: vis 0, 1.63, 3.26; aud -0.5, 0, 2; mov 0, -1.02, -2.56.
    """
    face = config.face_reward - math.exp(-(1.0 - VISUAL_OFFSETS[config.visual_reading]))
    full_pan = config.movement_weight * (config.pan_step if config.movement_penalty == "displacement" else 1.0)
    return tuple(
        itertools.product(
            (0.0, face, 2 * face),
            (config.unseen_speaker_penalty, 0.0, config.speaker_reward),
            (0.0, -SOME_MOVEMENT * full_pan, -full_pan),
        )
    )


def mlp_reward(task: dict[str, Any], components: tuple[float, float, float]) -> float:
    """A non-linear task's reward ``f(vis, aud, mov)``: its MLP applied to the three components."""
    hidden = np.array(components, dtype=np.float64)
    layers = list(zip(task["weights"], task["biases"], strict=True))
    for (w, b), use_sigmoid in zip(layers[:-1], task["sigmoid"], strict=True):
        hidden = hidden @ np.asarray(w) + np.asarray(b)
        if use_sigmoid:
            hidden = 1.0 / (1.0 + np.exp(-hidden))
    w, b = layers[-1]
    return float((hidden @ np.asarray(w) + np.asarray(b))[0])
