"""PEARL's MuJoCo task families on gymnasium's v5 envs: half-cheetah velocity and direction, ant direction and goal.

The four families of the PEARL paper (Rakelly et al., 2019, section 6.1), with the task, reward and horizon of
its reference code (github.com/katerakelly/oyster at commit 44e20fd: ``rlkit/envs/half_cheetah_vel.py``,
``half_cheetah_dir.py``, ``ant_dir.py``, ``ant_goal.py`` and ``configs/*.json``). Each subclasses gymnasium's
``HalfCheetah-v5`` or ``Ant-v5`` env, whose physics (model file, ``frame_skip`` 5, reset noise 0.1) is the one
the original used through gym 0.12 and mujoco-py 1.50, and replaces its forward reward by the task's term; the
other reward terms are gymnasium's, weighted as in the original. ``envs/__init__.py`` registers them as
``PEARLMujoco/*-v0`` with the original's horizon, 200 steps (``max_path_length`` of ``configs/default.py``).

What the four share:

- **Observation**: gymnasium's v5 observation, as float32 (each class says how it differs from the original's).
- **Action**: ``Box(-1, 1)`` float32, the motor torques (6 for the cheetah, 8 for the ant).
- **Reward**: the sum of ``info["reward_components"]`` (signed terms); ``info["reward_forward"]`` holds the
  task's term in place of gymnasium's forward reward.
- **Task protocol**: ``sample_tasks(n, seed)`` is a pure function of ``seed`` (numpy's ``default_rng``), unlike
  the original, which drew the tasks from numpy's global generator when the env was built. ``set_task``
  persists across ``reset``; until it is called the task is ``sample_tasks(1, seed=0)[0]``.
  ``encode_task`` gives the oracle's fixed-length vector. Pickling rebuilds the env from its constructor
  arguments and keeps its task (not the simulator state).

Importing this module needs MuJoCo; without it, it raises an :class:`ImportError` that names the extra to install.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from gymnasium import error, spaces, utils

try:
    import mujoco  # noqa: F401  (gymnasium's MuJoCo envs need it; checked here for a clear message)
    from gymnasium.envs.mujoco.ant_v5 import AntEnv
    from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
except (ImportError, error.DependencyNotInstalled) as missing:
    raise ImportError(
        'The PEARLMujoco/* environments need MuJoCo (mujoco>=3): install it with pip install -e ".[mujoco]".'
    ) from missing

from envs import config as checks

# The original's constants (oyster, commit 44e20fd), shared by several families.
HORIZON = 200  # configs/default.py: max_path_length
CHEETAH_CTRL_COST_WEIGHT = 0.05  # half_cheetah_{vel,dir}.py: ctrl_cost = 0.5 * 1e-1 * sum(a^2)
CONTACT_COST_WEIGHT = 5e-4  # ant_dir.py, ant_goal.py: contact_cost = 0.5 * 1e-3 * sum(clip(cfrc_ext, -1, 1)^2)


def _real(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number (not a bool, not an array), else a ValueError."""
    if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}.")
    return float(value)


def _balanced(values: tuple[Any, ...], n: int, rng: np.random.Generator) -> list[Any]:
    """``n`` entries of ``values``, each as often as possible (the first ones once more when ``n`` does not
    divide), in an order shuffled by ``rng``: so two tasks are always one of each direction."""
    indices = np.resize(np.arange(len(values)), n)
    rng.shuffle(indices)
    return [values[i] for i in indices]


class _TaskFamily:
    """The task protocol, float32 observations and task-keeping pickling of the four families.

    A family defines ``task_encoding_size``, ``_check_task`` (validate and normalise a task), ``_draw_tasks``
    (``n`` tasks from a generator), ``_encode`` and ``_task_term`` (its reward term, from the parent's ``info``).
    It calls ``_setup_task_family`` at the end of its constructor.
    """

    task_encoding_size: int

    def _setup_task_family(self, **constructor_kwargs: Any) -> None:
        """Float32 observation space, the constructor arguments for pickling, and the default task."""
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=self.observation_space.shape, dtype=np.float32)
        # The parent's EzPickle records its own arguments; pickling must rebuild this class with this one's.
        utils.EzPickle.__init__(self, **constructor_kwargs)
        self._task = self._check_task(self.sample_tasks(1, seed=0)[0])

    # -- task protocol ---------------------------------------------------------------------------------------
    def sample_tasks(self, n: int, seed: int) -> list:
        """Draw ``n`` tasks of the family; a pure function of ``seed``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        return self._draw_tasks(int(n), np.random.default_rng(seed))

    def set_task(self, task: Any) -> None:
        """Set the task for the following episodes (it persists across ``reset``)."""
        self._task = self._check_task(task)

    def get_task(self) -> Any:
        """Return a copy of the current task."""
        return self._task.copy() if isinstance(self._task, np.ndarray) else self._task

    def encode_task(self, task: Any) -> np.ndarray:
        """The task as a float32 vector of length ``task_encoding_size``, for an oracle policy."""
        return np.asarray(self._encode(self._check_task(task)), dtype=np.float32).reshape(self.task_encoding_size)

    def _check_task(self, task: Any) -> Any:
        raise NotImplementedError

    def _draw_tasks(self, n: int, rng: np.random.Generator) -> list:
        raise NotImplementedError

    def _encode(self, task: Any) -> np.ndarray:
        raise NotImplementedError

    def _task_term(self, info: dict[str, Any]) -> float:
        raise NotImplementedError

    # -- dynamics --------------------------------------------------------------------------------------------
    def _get_obs(self) -> np.ndarray:
        return super()._get_obs().astype(np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Gymnasium's step with the task's term in place of the forward reward."""
        observation, _, terminated, truncated, info = super().step(action)
        components = {"task": self._task_term(info)}
        components.update({name: float(info[key]) for name, key in self._cost_terms if key in info})
        info["reward_forward"] = components["task"]
        info["reward_components"] = components
        return observation, float(sum(components.values())), terminated, truncated, info

    # The parent's signed reward terms kept in the reward: (component name, key of the parent's info).
    _cost_terms: tuple[tuple[str, str], ...] = ()

    # -- pickling: EzPickle rebuilds the env; the task comes along ---------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        return {**super().__getstate__(), "task": self._task}

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__({key: value for key, value in state.items() if key != "task"})
        self.set_task(state["task"])


def _reject_forward_weight(kwargs: dict[str, Any]) -> None:
    """The families compute their own task term, so gymnasium's forward-reward weight would mean nothing."""
    if "forward_reward_weight" in kwargs:
        raise TypeError("forward_reward_weight is not used: the task's term replaces gymnasium's forward reward.")


class HalfCheetahVelEnv(_TaskFamily, HalfCheetahEnv):
    """Half-cheetah that must run at a target forward velocity it cannot see (PEARL's Half-Cheetah-Vel).

    **Task**: the goal velocity, a float; ``sample_tasks`` draws it uniformly in ``goal_velocity_range``.

    **Reward**: ``-|v_x - goal| - 0.05 * sum(action^2)``, with ``v_x`` the forward velocity of the root
    (``info["x_velocity"]``, the change of ``qpos[0]`` over ``dt`` = 0.05 s). Components ``task`` and ``ctrl``.

    **Observation** ``Box(-inf, inf, (17,))``: gymnasium's v5 one, ``qpos[1:]`` and ``qvel``. The original's
    has 20 entries: the same followed by the torso's position (x, y, z), so it does see the x position (pass
    ``exclude_current_positions_from_observation=False`` for gymnasium's 18-entry one with ``qpos[0]``).

    **Episode end**: never terminates; the registration truncates after 200 steps.

    The original's numbers (oyster, ``rlkit/envs/half_cheetah_vel.py`` and ``configs/cheetah-vel.json``): goal
    velocity uniform in [0, 3) (its docstring says [0, 2], copied from MAML; the code draws ``uniform(0.0, 3.0)``,
    with numpy's global seed set to 1337 so the tasks are always the same), forward term
    ``-1.0 * abs(forward_vel - goal_vel)``, control cost ``0.5 * 1e-1 * sum(a^2)``, no termination, horizon 200,
    ``n_train_tasks`` 100 and ``n_eval_tasks`` 30 (of ``n_tasks`` 130).

    :param goal_velocity_range: ``(low, high)`` of the goal velocities drawn by ``sample_tasks``.
    :param ctrl_cost_weight: weight of the control cost (the original's 0.05; gymnasium's default is 0.1).
    :param kwargs: the other arguments of gymnasium's ``HalfCheetahEnv`` (``render_mode``, ``reset_noise_scale``...).
    """

    task_encoding_size = 1
    _cost_terms = (("ctrl", "reward_ctrl"),)

    def __init__(
        self,
        goal_velocity_range: tuple[float, float] = (0.0, 3.0),
        ctrl_cost_weight: float = CHEETAH_CTRL_COST_WEIGHT,
        **kwargs: Any,
    ):
        _reject_forward_weight(kwargs)
        self.goal_velocity_range = checks.interval("goal_velocity_range", goal_velocity_range)
        super().__init__(ctrl_cost_weight=ctrl_cost_weight, **kwargs)
        self._setup_task_family(goal_velocity_range=goal_velocity_range, ctrl_cost_weight=ctrl_cost_weight, **kwargs)

    def _check_task(self, task: Any) -> float:
        return _real("A half-cheetah-velocity task (the goal velocity)", task)

    def _draw_tasks(self, n: int, rng: np.random.Generator) -> list[float]:
        return [float(v) for v in rng.uniform(*self.goal_velocity_range, size=n)]

    def _encode(self, task: float) -> np.ndarray:
        return np.array([task])

    def _task_term(self, info: dict[str, Any]) -> float:
        return -abs(float(info["x_velocity"]) - self._task)


class HalfCheetahDirEnv(_TaskFamily, HalfCheetahEnv):
    """Half-cheetah that must run forward or backward, not told which (PEARL's Half-Cheetah-Fwd-Back).

    **Task**: the direction, the int ``1`` (forward, +x) or ``-1`` (backward). ``sample_tasks`` draws both
    directions equally often in a seeded order, so any two tasks are one of each, as in the original's config
    (its two tasks are forward and backward).

    **Reward**: ``direction * v_x - 0.05 * sum(action^2)``, with ``v_x = info["x_velocity"]`` as in
    :class:`HalfCheetahVelEnv`. Components ``task`` and ``ctrl``.

    **Observation** ``Box(-inf, inf, (17,))``: gymnasium's v5 one; the original's has 20 entries (see
    :class:`HalfCheetahVelEnv`).

    **Episode end**: never terminates; the registration truncates after 200 steps.

    The original's numbers (oyster, ``rlkit/envs/half_cheetah_dir.py`` and ``configs/cheetah-dir.json``): tasks
    ``{-1, 1}`` (its ``sample_tasks`` draws them Bernoulli(0.5), but the experiments use the fixed list
    ``[-1, 1]``), forward term ``direction * forward_vel``, control cost ``0.5 * 1e-1 * sum(a^2)``, no
    termination, horizon 200, ``n_train_tasks`` 2 and ``n_eval_tasks`` 2 (of ``n_tasks`` 2: the meta-test tasks
    are the training tasks).

    :param ctrl_cost_weight: weight of the control cost (the original's 0.05; gymnasium's default is 0.1).
    :param kwargs: the other arguments of gymnasium's ``HalfCheetahEnv``.
    """

    task_encoding_size = 1
    _cost_terms = (("ctrl", "reward_ctrl"),)

    def __init__(self, ctrl_cost_weight: float = CHEETAH_CTRL_COST_WEIGHT, **kwargs: Any):
        _reject_forward_weight(kwargs)
        super().__init__(ctrl_cost_weight=ctrl_cost_weight, **kwargs)
        self._setup_task_family(ctrl_cost_weight=ctrl_cost_weight, **kwargs)

    def _check_task(self, task: Any) -> int:
        if isinstance(task, numbers.Real) and not isinstance(task, (bool, np.bool_)) and task in (-1, 1):
            return int(task)
        raise ValueError(f"A half-cheetah-direction task is 1 (forward) or -1 (backward), got {task!r}.")

    def _draw_tasks(self, n: int, rng: np.random.Generator) -> list[int]:
        return _balanced((1, -1), n, rng)

    def _encode(self, task: int) -> np.ndarray:
        return np.array([task])

    def _task_term(self, info: dict[str, Any]) -> float:
        return self._task * float(info["x_velocity"])


class AntDirEnv(_TaskFamily, AntEnv):
    """Ant that must walk in a direction of the plane it cannot see (PEARL's Ant-Fwd-Back by default).

    **Task**: the direction, an angle in radians (float) from the +x axis. ``sample_tasks`` draws forward (0)
    and backward (pi) equally often in a seeded order when ``forward_backward`` (the paper's Ant-Fwd-Back),
    else angles uniform in [0, 2 pi).

    **Reward**: ``(cos a, sin a) . (v_x, v_y) + 1 - 0.5 * sum(action^2) - 5e-4 * sum(clip(cfrc_ext, -1, 1)^2)``,
    with ``(v_x, v_y)`` the torso's planar velocity (``info["x_velocity"]``, ``info["y_velocity"]``: the change
    of its position over ``dt`` = 0.05 s). Components ``task``, ``ctrl``, ``contact`` and ``survive``
    (gymnasium's healthy reward: 1 while healthy, 0 at the step that ends the episode, where the original gave 1).

    **Observation** ``Box(-inf, inf, (27,))``: gymnasium's v5 one without contact forces
    (``include_cfrc_ext_in_observation=False``), ``qpos[2:]`` and ``qvel``: the original's observation.

    **Episode end**: terminates when the torso height leaves [0.2, 1.0] (or the state is not finite), as the
    original's; the registration truncates after 200 steps.

    The original's numbers (oyster, ``rlkit/envs/ant_dir.py``, ``rlkit/envs/ant.py`` and ``configs/ant-dir.json``):
    forward term ``dot(torso_velocity[:2] / dt, (cos goal, sin goal))``, control cost ``0.5 * sum(a^2)``,
    contact cost ``0.5 * 1e-3 * sum(clip(cfrc_ext, -1, 1)^2)``, survive reward 1.0, done when the torso height
    leaves [0.2, 1.0], horizon 200, ``n_train_tasks`` 2 and ``n_eval_tasks`` 2 (of ``n_tasks`` 2: the meta-test
    tasks are the training tasks). Directions {0, pi} with ``forward_backward=True``; the config leaves it at
    False, which draws two angles uniform in [0, 2 pi) from numpy's unseeded global generator, although the
    paper calls the task Ant-Fwd-Back. The original's contact forces came from MuJoCo 1.50, these from MuJoCo 3.

    :param forward_backward: draw the directions forward and backward (True) or uniform on the circle.
    :param include_cfrc_ext_in_observation: append gymnasium's 78 clipped contact forces to the observation.
    :param kwargs: the other arguments of gymnasium's ``AntEnv`` (reward weights, ``render_mode``...).
    """

    task_encoding_size = 2
    _cost_terms = (("ctrl", "reward_ctrl"), ("contact", "reward_contact"), ("survive", "reward_survive"))

    def __init__(self, forward_backward: bool = True, include_cfrc_ext_in_observation: bool = False, **kwargs: Any):
        _reject_forward_weight(kwargs)
        self.forward_backward = checks.boolean("forward_backward", forward_backward)
        kwargs.setdefault("contact_cost_weight", CONTACT_COST_WEIGHT)
        super().__init__(include_cfrc_ext_in_observation=include_cfrc_ext_in_observation, **kwargs)
        self._setup_task_family(
            forward_backward=forward_backward, include_cfrc_ext_in_observation=include_cfrc_ext_in_observation, **kwargs
        )

    def _check_task(self, task: Any) -> float:
        return _real("An ant-direction task (the direction's angle in radians)", task)

    def _draw_tasks(self, n: int, rng: np.random.Generator) -> list[float]:
        if self.forward_backward:
            return _balanced((0.0, float(np.pi)), n, rng)
        return [float(a) for a in rng.uniform(0.0, 2.0 * np.pi, size=n)]

    def _encode(self, task: float) -> np.ndarray:
        return np.array([np.cos(task), np.sin(task)])

    def _task_term(self, info: dict[str, Any]) -> float:
        return float(np.cos(self._task) * info["x_velocity"] + np.sin(self._task) * info["y_velocity"])


class AntGoalEnv(_TaskFamily, AntEnv):
    """Ant that must walk to a goal of the plane it cannot see (PEARL's Ant-Goal-2D).

    **Task**: the goal (x, y), a float array of shape (2,); ``sample_tasks`` draws it uniformly in the disc of
    radius ``goal_radius`` (angle uniform, radius ``goal_radius * sqrt(u)``).

    **Reward**: ``-|x - g_x| - |y - g_y| - 0.1 * sum(action^2) - 5e-4 * sum(clip(cfrc_ext, -1, 1)^2)``: minus the
    L1 distance of the torso's position (after the step; ``self.data.body("torso").xpos``) to the goal.
    Components ``task``, ``ctrl``, ``contact`` and ``survive`` (0).

    **Observation** ``Box(-inf, inf, (107,))``: gymnasium's v5 one with the x, y position
    (``exclude_current_positions_from_observation=False``): ``qpos``, ``qvel`` and the clipped contact forces of
    the 13 bodies. The original's has 113 entries: the same with the world body's 6 (zero) contact forces.

    **Episode end**: never terminates (``terminate_when_unhealthy=False``); the registration truncates after
    200 steps.

    The original's numbers (oyster, ``rlkit/envs/ant_goal.py`` and ``configs/ant-goal.json``): goals
    ``3 * sqrt(u) * (cos a, sin a)`` with ``a`` uniform in [0, 2 pi) (the disc of radius 3), goal term
    ``-sum(abs(torso_xy - goal))``, control cost ``0.1 * sum(a^2)``, contact cost
    ``0.5 * 1e-3 * sum(clip(cfrc_ext, -1, 1)^2)``, survive reward 0, never done, horizon 200,
    ``n_train_tasks`` 150 and ``n_eval_tasks`` 30 (of ``n_tasks`` 180). Its README notes that the ant-goal
    experiment "is currently not reproduced correctly" by that code.

    :param goal_radius: radius of the disc of goals drawn by ``sample_tasks``.
    :param ctrl_cost_weight: weight of the control cost (the original's 0.1; gymnasium's default is 0.5).
    :param healthy_reward: the survive reward (the original's 0; gymnasium's default is 1).
    :param terminate_when_unhealthy: end the episode when the torso height leaves gymnasium's healthy range.
    :param exclude_current_positions_from_observation: drop the x, y position from the observation.
    :param kwargs: the other arguments of gymnasium's ``AntEnv``.
    """

    task_encoding_size = 2
    _cost_terms = (("ctrl", "reward_ctrl"), ("contact", "reward_contact"), ("survive", "reward_survive"))

    def __init__(
        self,
        goal_radius: float = 3.0,
        ctrl_cost_weight: float = 0.1,
        healthy_reward: float = 0.0,
        terminate_when_unhealthy: bool = False,
        exclude_current_positions_from_observation: bool = False,
        **kwargs: Any,
    ):
        _reject_forward_weight(kwargs)
        self.goal_radius = checks.finite_number("goal_radius", goal_radius, 0, low_open=True)
        kwargs.setdefault("contact_cost_weight", CONTACT_COST_WEIGHT)
        constructor_kwargs = dict(
            ctrl_cost_weight=ctrl_cost_weight,
            healthy_reward=healthy_reward,
            terminate_when_unhealthy=terminate_when_unhealthy,
            exclude_current_positions_from_observation=exclude_current_positions_from_observation,
            **kwargs,
        )
        super().__init__(**constructor_kwargs)
        self._setup_task_family(goal_radius=goal_radius, **constructor_kwargs)

    def _check_task(self, task: Any) -> np.ndarray:
        try:
            goal = np.array(task, dtype=np.float64)
        except (TypeError, ValueError):
            goal = None
        if goal is None or goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"An ant-goal task is a finite goal (x, y) of shape (2,), got {task!r}.")
        return goal

    def _draw_tasks(self, n: int, rng: np.random.Generator) -> list[np.ndarray]:
        angles = rng.uniform(0.0, 2.0 * np.pi, size=n)
        radii = self.goal_radius * np.sqrt(rng.uniform(0.0, 1.0, size=n))
        return list(np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=-1))

    def _encode(self, task: np.ndarray) -> np.ndarray:
        return task

    def _task_term(self, info: dict[str, Any]) -> float:
        torso = self.data.body(self._main_body).xpos[:2]
        return -float(np.sum(np.abs(torso - self._task)))
