"""Non-linear gaze: how far the policies' returns differ per task, and where the learners lose.

A non-linear gaze reward is a random MLP of the three gaze components (``../shared/ENVIRONMENTS.md``:
sigmoid layers, weights and biases ~ N(0, 1)), so the 20 meta-test tasks differ in scale and sign by
thousands per episode, and a 20-task mean can hinge on one task. This script measures, on the grid's
20 meta-test tasks (task_seed 0):

- per task, the per-step reward's mean and standard deviation under the random policy;
- per task, the return of the static head, the random policy and the speaker tracker
  (``research/scripts/reference_policies.py``, one episode each from ``reset(seed=i)``), and the best of the three;
- optionally, the final per-task return of finished runs (``--runs RUN_DIR ...``) and on how many tasks
  each beats the static head.

    python -m research.experiments.gaze_nonlinear_signal \
        --runs research/results/reproduction/rbf_pearl/SocialRL-GazeControlNonLinear-v0_1 \
        --out research/results/diagnostics/gaze_nonlinear_signal.json

Run it from the repository root as a module (``python -m``): it imports the reference policies from
``research.scripts`` and the per-task returns from ``research.experiments``.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the SocialRL envs)
from research.experiments.per_task_returns import final_task_returns
from research.scripts.reference_policies import gaze_tracker, random_policy, still_policy
from sb3_pearl.common.tasks import derive_task_seeds

ENV_ID = "SocialRL/GazeControlNonLinear-v0"
N_TEST_TASKS = 20
POLICIES = {"static head": still_policy, "random": random_policy, "speaker tracker": gaze_tracker}


def episode(env: gym.Env, task, index: int, policy) -> tuple[float, np.ndarray]:
    """One episode of ``policy`` on ``task`` from ``reset(seed=index)``: its return and its per-step rewards."""
    rng = np.random.default_rng(0)
    env.unwrapped.set_task(task)
    observation, _ = env.reset(seed=index)
    rewards, done = [], False
    while not done:
        observation, reward, terminated, truncated, _ = env.step(policy(env, observation, rng))
        rewards.append(float(reward))
        done = terminated or truncated
    return float(np.sum(rewards)), np.array(rewards)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="*", type=pathlib.Path, default=[], help="finished run folders of this env")
    parser.add_argument("--out", type=pathlib.Path, help="JSON file to write")
    args = parser.parse_args()

    env = gym.make(ENV_ID)
    tasks = env.unwrapped.sample_tasks(N_TEST_TASKS, seed=derive_task_seeds(0)[1])
    returns = {name: [] for name in POLICIES}
    step_mean, step_std = [], []
    for index, task in enumerate(tasks):
        for name, policy in POLICIES.items():
            episode_return, rewards = episode(env, task, index, policy)
            returns[name].append(episode_return)
            if name == "random":
                step_mean.append(float(rewards.mean()))
                step_std.append(float(rewards.std()))
    table = {name: np.array(values) for name, values in returns.items()}
    best = np.max(np.stack(list(table.values())), axis=0)
    summary = {
        "env_id": ENV_ID,
        "random_policy_step_reward_mean_per_task": step_mean,
        "random_policy_step_reward_std_per_task": step_std,
        "reference_returns_per_task": {name: values.tolist() for name, values in table.items()},
        "reference_means": {name: float(values.mean()) for name, values in table.items()},
        "best_reference_per_task_mean": float(best.mean()),
        "std_over_tasks_of_the_static_return": float(table["static head"].std()),
        "mean_reference_range_per_task": float(np.mean(best - np.min(np.stack(list(table.values())), axis=0))),
        "runs": {},
    }
    mean_offset, mean_spread = np.mean(np.abs(step_mean)), np.mean(step_std)
    print(f"per-step reward under the random policy: |mean| {mean_offset:.2f}, std {mean_spread:.2f}")
    print(f"static-head return: std over tasks {summary['std_over_tasks_of_the_static_return']:.0f}")
    print(f"references' range per task (best - worst), mean {summary['mean_reference_range_per_task']:.0f}")
    for name, value in summary["reference_means"].items():
        print(f"{name:16s} {value:8.1f}")
    print(f"{'best of the three':16s} {summary['best_reference_per_task_mean']:8.1f}")
    for run_dir in args.runs:
        run_returns = final_task_returns(run_dir)
        beats = int(np.sum(run_returns > table["static head"]))
        summary["runs"][str(run_dir)] = {
            "mean": float(run_returns.mean()),
            "per_task": run_returns.tolist(),
            "tasks_above_the_static_head": beats,
        }
        print(f"{run_dir}: {run_returns.mean():.1f}, above the static head on {beats} of {N_TEST_TASKS} tasks")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
