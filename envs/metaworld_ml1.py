"""Meta-World ML1 as one gymnasium env with the task protocol: one manipulation skill, goals as tasks.

Meta-World's ML1 benchmark (``metaworld.ML1(env_name, seed=benchmark_seed)``) holds, for one skill such as
``reach-v3``, 50 training and 50 test tasks: each a random vector (``rand_vec``) of the object's start and the
goal positions, which the observation does not show. :class:`MetaWorldML1Env` wraps the skill's Sawyer env and
turns that benchmark into the task protocol:

- a task is the small value ``(split, index)``, ``("train", i)`` or ``("test", i)``: the ``i``-th task of the
  benchmark's ``train_tasks`` or ``test_tasks``; the env rebuilds Meta-World's ``Task`` from it (so a task
  means the same goal in every env of the same ``env_name`` and ``benchmark_seed``);
- ``sample_tasks(n, seed)`` draws training tasks and ``sample_test_tasks(n, seed)`` test tasks, both pure
  functions of ``seed``.

Every algorithm of sb3-pearl draws its meta-test set with ``sample_test_tasks`` where an env has it
(``sb3_pearl.common.tasks.draw_tasks``), so PEARL meta-trains on ML1's training goals and meta-tests on its
held-out ones (see docs/benchmarks.md).

Importing this module needs Meta-World; without it, it raises an :class:`ImportError` that names the extra.
"""

from __future__ import annotations

import functools
import pickle
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import error, spaces, utils

try:
    import metaworld
except (ImportError, error.DependencyNotInstalled) as missing:
    raise ImportError(
        "The MetaWorldML1/* environments need Meta-World (metaworld>=3) and MuJoCo: install them with "
        'pip install -e ".[metaworld]".'
    ) from missing

from envs import config as checks

SPLITS = ("train", "test")
HORIZON = 500  # metaworld.sawyer_xyz_env.SawyerXYZEnv.max_path_length


@functools.lru_cache(maxsize=8)
def ml1_benchmark(env_name: str, benchmark_seed: int) -> metaworld.ML1:
    """``metaworld.ML1(env_name, seed=benchmark_seed)``, built once per process (it takes a second or two:
    it resets the env 100 times to draw the goals)."""
    return metaworld.ML1(env_name, seed=benchmark_seed)


class MetaWorldML1Env(gym.Env, utils.EzPickle):
    """One Meta-World skill whose goal (with the object's start) is the task, which the policy cannot see.

    **Observation** ``Box((39,))`` float32: Meta-World's, with its bounds: hand position, gripper opening, object
    positions and orientations (padded to 14), the same for the previous step, and the goal position, which ML1
    hides (zeros).

    **Action** ``Box(-1, 1, (4,))`` float32: the hand's displacement (x, y, z) and the gripper's effort.

    **Reward**: Meta-World's (``reward_function_version`` "v2", between 0 and 10). ``info`` is Meta-World's,
    ``info["success"]`` as a float 0 or 1 (whether the object is at the goal).

    **Episode end**: never terminates; Meta-World and the registration truncate after 500 steps
    (``max_path_length`` of the v2 and v3 envs; Meta-World raises if stepped further without a reset). The v1
    envs of the Meta-World paper (Yu et al., 2019) stopped at 150 steps (Farama-Foundation/Metaworld issue 58);
    the PEARL paper did not use Meta-World.

    **Task**: ``(split, index)``, see the module docstring. ``set_task`` acts at the next ``reset``. Resets are
    deterministic given the task (its vector fixes the object's start and the goal): the reset seed seeds only
    ``np_random``. Until ``set_task`` is called the task is ``("train", 0)``. ``encode_task`` gives the task's
    vector (``task_encoding_size`` entries: the object's start and the goal positions, 6 for the three
    registered skills). Pickling rebuilds the env from its constructor arguments and keeps its task.

    :param env_name: the Meta-World skill, e.g. ``"reach-v3"``, ``"push-v3"``, ``"pick-place-v3"``.
    :param benchmark_seed: seed of ``metaworld.ML1``: which 50 training and 50 test goals the benchmark holds.
    :param reward_function_version: Meta-World's reward version, ``"v2"`` (its default) or ``"v1"``.
    :param render_mode: ``None``, ``"rgb_array"``, ``"depth_array"`` or ``"human"`` (Meta-World's renderer).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 80}

    def __init__(
        self,
        env_name: str = "reach-v3",
        benchmark_seed: int = 0,
        reward_function_version: str = "v2",
        render_mode: str | None = None,
    ):
        checks.one_of("env_name", env_name, metaworld.ML1.ENV_NAMES)
        benchmark_seed = checks.integer("benchmark_seed", benchmark_seed, 0)
        checks.one_of("reward_function_version", reward_function_version, ("v1", "v2"))
        if render_mode is not None:
            checks.one_of("render_mode", render_mode, self.metadata["render_modes"])
        utils.EzPickle.__init__(
            self,
            env_name=env_name,
            benchmark_seed=benchmark_seed,
            reward_function_version=reward_function_version,
            render_mode=render_mode,
        )
        self.env_name = env_name
        self.benchmark_seed = benchmark_seed
        self.render_mode = render_mode
        benchmark = ml1_benchmark(env_name, benchmark_seed)
        self._tasks = {"train": tuple(benchmark.train_tasks), "test": tuple(benchmark.test_tasks)}
        self._task_vectors = {
            split: np.stack([pickle.loads(task.data)["rand_vec"] for task in tasks])
            for split, tasks in self._tasks.items()
        }
        self.task_encoding_size = int(self._task_vectors["train"].shape[1])
        self._env = benchmark.train_classes[env_name](
            render_mode=render_mode, reward_function_version=reward_function_version
        )
        space = self._env.observation_space
        self.observation_space = spaces.Box(
            low=space.low.astype(np.float32), high=space.high.astype(np.float32), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=self._env.action_space.shape, dtype=np.float32)
        self.set_task(("train", 0))

    # -- task protocol ---------------------------------------------------------------------------------------
    def sample_tasks(self, n: int, seed: int) -> list[tuple[str, int]]:
        """Draw ``n`` training tasks; a pure function of ``seed``. See :meth:`sample_test_tasks`."""
        return self._draw("train", n, seed)

    def sample_test_tasks(self, n: int, seed: int) -> list[tuple[str, int]]:
        """Draw ``n`` test tasks, the held-out goals of ML1; a pure function of ``seed``.

        Each of the 50 tasks of the split appears once before any repeats (a seeded permutation, repeated when
        ``n`` exceeds 50).
        """
        return self._draw("test", n, seed)

    def _draw(self, split: str, n: int, seed: int) -> list[tuple[str, int]]:
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}.")
        rng = np.random.default_rng(seed)
        count = len(self._tasks[split])
        permutations = [rng.permutation(count) for _ in range(-(-int(n) // count))]
        indices = np.concatenate(permutations)[:n] if permutations else []
        return [(split, int(index)) for index in indices]

    def set_task(self, task: tuple[str, int]) -> None:
        """Set the task for the following episodes (it persists across ``reset``)."""
        self._task = self._check_task(task)
        split, index = self._task
        self._env.set_task(self._tasks[split][index])

    def get_task(self) -> tuple[str, int]:
        """Return the current task ``(split, index)`` (a tuple: nothing to copy)."""
        return self._task

    def encode_task(self, task: tuple[str, int]) -> np.ndarray:
        """The task's vector (the object's start and the goal positions), float32, for an oracle policy."""
        split, index = self._check_task(task)
        return self._task_vectors[split][index].astype(np.float32)

    def _check_task(self, task: Any) -> tuple[str, int]:
        if isinstance(task, (tuple, list)) and len(task) == 2 and isinstance(task[0], str) and task[0] in SPLITS:
            split, index = task
            whole = isinstance(index, (int, np.integer)) and not isinstance(index, (bool, np.bool_))
            if whole and 0 <= index < len(self._tasks[split]):
                return split, int(index)
        raise ValueError(
            "A Meta-World ML1 task is (split, index) with split 'train' or 'test' and index in "
            f"[0, {len(self._tasks['train'])}), got {task!r}."
        )

    # -- dynamics --------------------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        observation, info = self._env.reset()
        return observation.astype(np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self._env.step(np.asarray(action, dtype=np.float32))
        info = {**info, "success": float(info["success"])}
        return observation.astype(np.float32), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()

    # -- pickling: EzPickle rebuilds the env; the task comes along ---------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        return {**super().__getstate__(), "task": self._task}

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__({key: value for key, value in state.items() if key != "task"})
        self.set_task(state["task"])
