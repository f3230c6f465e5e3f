"""Non-linear gaze: is a meta-test task outside the training tasks' range, and what do adapted policies do on it?

``research/experiments/gaze_nonlinear_signal.py`` found that every meta-learner loses about 2500 to the static head
on one meta-test task (task 12 of task_seed 0). This script asks why, in two parts.

**Slopes.** Each task's reward is a random MLP ``f(vis, aud, mov)`` of the three gaze components. Its
response to the three things a policy controls is measured by finite differences at the static head's
usual frame (``vis = 2`` for a face in view, ``aud = -0.5`` for an unseen speaker, ``mov = 0``):

- ``speaker_gain``: ``f(2, 2, 0) - f(2, -0.5, 0)``, what bringing one speaker into view is worth per step;
- ``face_gain``: ``f(2, -0.5, 0) - f(0, -0.5, 0)``, what keeping a face in view is worth;
- ``movement_cost``: ``f(2, -0.5, 0) - f(2, -0.5, -1)``, what one unit of the movement penalty costs
  (positive: moving is penalised).

For the 100 meta-training and 20 meta-test tasks of ``--task-seed``, it reports every test task's slopes
and the test tasks with a slope outside the training tasks' range (so no training task taught it).

**Behaviour** (``--runs``, finished run folders with ``model.zip`` of PEARL variants or of the task-blind
and oracle SACs): on the tasks of ``--tasks``, each PEARL model adapts z from the run's ``n_explore_steps``
exploration steps, the oracle SAC is told the task through its observation, the task-blind SAC is not,
and each runs one deterministic episode with the run's meta-test seeds; the static head runs an episode
from the same start state. ``model.zip`` holds the model at the end of training, which can be a few thousand steps past
the run's last evaluation, so the returns are close to that evaluation's, not equal. Per episode it records the
fractions of steps with a face in view (``vis > 0``) and with a speaker in view (``aud > 0``), the mean
of each component and the return. Per policy over those tasks: on how many a face is in view on at least
``FACE_SHARE`` of the steps, and the correlation between that fraction and the task's ``face_gain`` (a
policy that infers the task looks at faces more where faces pay more).

    python -m research.experiments.gaze_nonlinear_outlier --tasks 12 0 \
        --runs runs/reproduction/rbf_pearl/SocialRL-GazeControlNonLinear-v0_1 \
        --out research/results/diagnostics/gaze_nonlinear_outlier.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401  (registers the SocialRL envs)
from envs.gaze_control import COMPONENT_NAMES
from sb3_pearl import PEARL
from sb3_pearl.common.tasks import derive_task_seeds
from sb3_pearl_zoo.experiment import EVAL_SEED
from sb3_pearl_zoo.multitask_sac import MULTITASK_ALGORITHMS as MULTITASK_SACS
from sb3_pearl_zoo.multitask_sac import observed_env
from sb3_pearl_zoo.plots.runs import DEFAULT_EXPLORE_STEPS, load_config, load_run_model, require_file

ENV_ID = "SocialRL/GazeControlNonLinear-v0"
N_TRAIN_TASKS, N_TEST_TASKS = 100, 20
# The static head's usual frame: one face in view for a while (2 - exp(-t) is about 2), no speaker in view.
FACE_IN_VIEW, UNSEEN_SPEAKER, ONE_SPEAKER_IN_VIEW = 2.0, -0.5, 2.0
SLOPES = ("speaker_gain", "face_gain", "movement_cost")
FACE_SHARE = 0.05


def task_slopes(env: gym.Env, task: Any) -> dict[str, float]:
    """The three finite-difference slopes of one task's reward MLP (see the module docstring)."""
    env.unwrapped.set_task(task)

    def reward(vis: float, aud: float, mov: float) -> float:
        return env.unwrapped.combine({"vis": vis, "aud": aud, "mov": mov})

    usual = reward(FACE_IN_VIEW, UNSEEN_SPEAKER, 0.0)
    return {
        "speaker_gain": reward(FACE_IN_VIEW, ONE_SPEAKER_IN_VIEW, 0.0) - usual,
        "face_gain": usual - reward(0.0, UNSEEN_SPEAKER, 0.0),
        "movement_cost": usual - reward(FACE_IN_VIEW, UNSEEN_SPEAKER, -1.0),
    }


class ComponentRecorder(gym.Wrapper):
    """Keeps the ``reward_components`` of every step since the last :meth:`clear`."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.components: list[dict[str, float]] = []

    def clear(self) -> None:
        self.components = []

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.components.append(dict(info["reward_components"]))
        return observation, reward, terminated, truncated, info


def episode_summary(components: list[dict[str, float]], episode_return: float) -> dict[str, float]:
    """Return, fraction of steps with a speaker in view and each component's mean over one episode."""
    summary = {"return": float(episode_return)}
    summary["face_in_view_fraction"] = float(np.mean([frame["vis"] > 0 for frame in components]))
    summary["speaker_in_view_fraction"] = float(np.mean([frame["aud"] > 0 for frame in components]))
    for name in COMPONENT_NAMES:
        summary[f"mean_{name}"] = float(np.mean([frame[name] for frame in components]))
    return summary


class StaticHead:
    """The static head as an SB3-style predictor (always the zero action), for ``evaluate_policy``."""

    def __init__(self, action_space: gym.spaces.Box):
        self.action = np.zeros((1, *action_space.shape), dtype=action_space.dtype)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.action, None


def load_policy(run_dir: pathlib.Path) -> tuple[Any, dict[str, Any]]:
    """A finished run's model and config: a PEARL variant's, or a task-blind or oracle SAC's."""
    config = load_config(run_dir)
    if config.get("env_kwargs"):
        raise SystemExit(
            f"{run_dir} ran with env_kwargs {config['env_kwargs']}; this script replays every run in the default "
            f"{ENV_ID}, so it takes runs without env_kwargs only."
        )
    if config.get("algo") in MULTITASK_SACS:
        return SAC.load(require_file(run_dir / "model.zip", "the run has not finished"), device="cpu"), config
    model, _, config = load_run_model(run_dir)
    return model, config


def behaviour(run_dirs: list[pathlib.Path], tasks: list[Any], indices: list[int]) -> dict[str, Any]:
    """Per task index: the static head's episode and each run's episode (PEARL variants adapted, see the
    module docstring; the oracle SAC told the task through its observation, the task-blind SAC as it is)."""
    results: dict[str, Any] = {}
    models = {str(run_dir): load_policy(run_dir) for run_dir in run_dirs}
    recorder = ComponentRecorder(gym.make(ENV_ID))
    vec_env = DummyVecEnv([lambda: Monitor(recorder)])
    oracle_env = DummyVecEnv([lambda: Monitor(observed_env(recorder, observe_task=True))])
    static = StaticHead(recorder.action_space)
    for index in indices:
        seed = EVAL_SEED + index
        vec_env.env_method("set_task", tasks[index])
        entry: dict[str, Any] = {}
        for name, (model, config) in [("static head", (static, {})), *models.items()]:
            env = oracle_env if config.get("algo") == "oracle_sac" else vec_env
            if isinstance(model, PEARL):
                settings = config.get("eval") or {}
                n_explore_steps = int(settings.get("n_explore_steps", DEFAULT_EXPLORE_STEPS))
                model.adapt(env, n_steps=n_explore_steps, seed=seed, posterior=settings.get("posterior", "mean"))
            recorder.clear()
            env.seed(seed)
            returns, _ = evaluate_policy(model, env, n_eval_episodes=1, deterministic=True, return_episode_rewards=True)
            entry[name] = episode_summary(recorder.components, returns[0])
        results[str(index)] = entry
    return results


def behaviour_summary(episodes: dict[str, Any], face_gain: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per policy over the replayed tasks: tasks with a face in view on >= FACE_SHARE of the steps, and the
    correlation of the face-in-view fraction with the task's face_gain (None if the fraction is constant)."""
    indices = [int(index) for index in episodes]
    policies = list(next(iter(episodes.values())))
    summary = {}
    for name in policies:
        share = np.array([episodes[str(index)][name]["face_in_view_fraction"] for index in indices])
        varies = share.std() > 0 and len(share) > 1
        correlation = float(np.corrcoef(face_gain[indices], share)[0, 1]) if varies else None
        summary[name] = {
            "tasks": len(indices),
            "tasks_with_a_face_in_view": int(np.sum(share >= FACE_SHARE)),
            "face_in_view_fraction_mean": float(share.mean()),
            "corr_face_gain_face_in_view": correlation,
            "return_mean": float(np.mean([episodes[str(index)][name]["return"] for index in indices])),
        }
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task-seed", type=int, default=0, help="the runs' task_seed (default 0)")
    parser.add_argument("--tasks", nargs="*", type=int, default=[], help="test task indices for the behaviour part")
    parser.add_argument(
        "--runs", nargs="*", type=pathlib.Path, default=[], help="finished PEARL or task-blind/oracle SAC runs"
    )
    parser.add_argument("--out", type=pathlib.Path, help="JSON file to write")
    args = parser.parse_args()
    if any(not 0 <= index < N_TEST_TASKS for index in args.tasks):
        parser.error(f"--tasks are meta-test task indices in [0, {N_TEST_TASKS - 1}], got {args.tasks}")

    env = gym.make(ENV_ID)
    train_seed, test_seed = derive_task_seeds(args.task_seed)
    train_tasks = env.unwrapped.sample_tasks(N_TRAIN_TASKS, seed=train_seed)
    test_tasks = env.unwrapped.sample_tasks(N_TEST_TASKS, seed=test_seed)
    train = {name: np.array([task_slopes(env, task)[name] for task in train_tasks]) for name in SLOPES}
    test = {name: np.array([task_slopes(env, task)[name] for task in test_tasks]) for name in SLOPES}
    training_range = {name: [float(values.min()), float(values.max())] for name, values in train.items()}
    outside = {
        name: [int(i) for i in np.flatnonzero((test[name] < train[name].min()) | (test[name] > train[name].max()))]
        for name in SLOPES
    }
    summary: dict[str, Any] = {
        "env_id": ENV_ID,
        "task_seed": args.task_seed,
        "training_range": training_range,
        "training_median_abs": {name: float(np.median(np.abs(values))) for name, values in train.items()},
        "test_slopes": {name: values.tolist() for name, values in test.items()},
        "test_tasks_outside_the_training_range": outside,
    }
    for name in SLOPES:
        low, high = training_range[name]
        median = summary["training_median_abs"][name]
        print(f"{name:14s} training range [{low:7.2f}, {high:7.2f}], median |.| {median:.2f}")
        for index in outside[name]:
            print(f"    test task {index} lies outside: {test[name][index]:.2f}")

    if args.tasks:
        summary["behaviour"] = behaviour(args.runs, test_tasks, args.tasks)
        print("| task | policy | return | face in view | speaker in view | mean vis | mean aud | mean mov |")
        print("|---|---|---|---|---|---|---|---|")
        for index, entry in summary["behaviour"].items():
            for name, row in entry.items():
                print(
                    f"| {index} | {name} | {row['return']:.1f} | {row['face_in_view_fraction']:.2f} "
                    f"| {row['speaker_in_view_fraction']:.2f} | {row['mean_vis']:.2f} | {row['mean_aud']:.2f} "
                    f"| {row['mean_mov']:.3f} |"
                )
        summary["behaviour_summary"] = behaviour_summary(summary["behaviour"], test["face_gain"])
        print(f"| policy | tasks with a face in view (>= {FACE_SHARE:.0%} of steps) | corr(face_gain, face in view) |")
        print("|---|---|---|")
        for name, row in summary["behaviour_summary"].items():
            correlation = row["corr_face_gain_face_in_view"]
            correlation = "constant" if correlation is None else f"{correlation:.2f}"
            print(f"| {name} | {row['tasks_with_a_face_in_view']} of {row['tasks']} | {correlation} |")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
