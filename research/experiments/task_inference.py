"""Does a finished PEARL run use z, and does its task inference carry over to held-out tasks?

For the first ``--n-tasks`` training tasks and the meta-test tasks of each run folder, the final model
adapts z from ``n_explore_steps`` exploration steps (the run's own protocol and seeds), then one episode
is run three times from the same start state, with

- ``own``: the task's own adapted z (the meta-test return),
- ``other``: the adapted z of the next task in the same list (a z the encoder produces, wrong task),
- ``prior_mean``: z = 0, the prior's mean (no adaptation);

and once with the zero action throughout (``still``: the static head on gaze, standing still on social
navigation, driving straight ahead on the racer), a policy-free yardstick of how hard each task set is, so
that a gap between training and test tasks can be told from a difference in the two sets' make-up.

``own`` above ``other`` on the training tasks means the policy acts on z and the encoder tells the
training tasks apart; the same gap on the test tasks means that inference generalises. The script also
reports how far each test task's z lies from the nearest training task's z, relative to the typical
distance between training tasks' z. Writes JSON and prints a Markdown table.

    python -m research.experiments.task_inference RUN_DIR [RUN_DIR ...] --out research/results/task_inference.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from research.experiments.run_arguments import add_run_folder_arguments, load_final_model, run_header
from sb3_pearl import PEARL
from sb3_pearl_zoo.experiment import EVAL_SEED

Z_CHOICES = ("own", "other", "prior_mean")


def episode_return(model: PEARL, vec_env: DummyVecEnv, z: np.ndarray, seed: int) -> float:
    """Return of one deterministic episode from the start state of ``seed``, acting with ``z``."""
    model.policy.set_z(z)
    vec_env.seed(seed)
    returns, _ = evaluate_policy(model, vec_env, n_eval_episodes=1, deterministic=True, return_episode_rewards=True)
    return float(returns[0])


def still_return(vec_env: DummyVecEnv, seed: int) -> float:
    """Return of one episode of the zero action from the start state of ``seed``."""
    vec_env.seed(seed)
    vec_env.reset()
    action = np.zeros((1, *vec_env.action_space.shape), dtype=vec_env.action_space.dtype)
    while True:
        _, _, dones, infos = vec_env.step(action)
        if dones[0]:
            return float(infos[0]["episode"]["r"])


def task_set_returns(model: PEARL, vec_env: DummyVecEnv, tasks: list, n_explore_steps: int, posterior: str) -> dict:
    """Adapted z of each task and its episode return with its own z, the next task's z and z = 0, and the
    zero action's return from the same start state."""
    zs = []
    for index, task in enumerate(tasks):
        vec_env.env_method("set_task", task)
        zs.append(model.adapt(vec_env, n_steps=n_explore_steps, posterior=posterior, seed=EVAL_SEED + index))
    returns: dict[str, list[float]] = {choice: [] for choice in (*Z_CHOICES, "still")}
    for index, task in enumerate(tasks):
        vec_env.env_method("set_task", task)
        seed = EVAL_SEED + index
        returns["own"].append(episode_return(model, vec_env, zs[index], seed))
        returns["other"].append(episode_return(model, vec_env, zs[(index + 1) % len(tasks)], seed))
        returns["prior_mean"].append(episode_return(model, vec_env, np.zeros_like(zs[index]), seed))
        returns["still"].append(still_return(vec_env, seed))
    return {"z": np.stack(zs), "returns": {choice: np.asarray(values) for choice, values in returns.items()}}


def nearest_distance_ratio(train_z: np.ndarray, test_z: np.ndarray) -> float:
    """Median distance of a test z to its nearest training z over the median nearest-neighbour distance
    among training z (about 1 when test tasks land among the training tasks)."""
    train_pairs = np.linalg.norm(train_z[:, None] - train_z[None], axis=-1)
    np.fill_diagonal(train_pairs, np.inf)
    test_pairs = np.linalg.norm(test_z[:, None] - train_z[None], axis=-1)
    return float(np.median(test_pairs.min(axis=1)) / np.median(train_pairs.min(axis=1)))


def evaluate_run(run_dir: pathlib.Path, n_tasks: int, posterior: str, trusted: bool = False) -> dict[str, Any]:
    """The returns with the three z choices and with the zero action on training and test tasks, and the z
    distance ratio, for one run folder."""
    config, _, model = load_final_model(run_dir, trusted)
    vec_env = DummyVecEnv([lambda: Monitor(config.make_env())])
    train = task_set_returns(model, vec_env, list(model.train_tasks[:n_tasks]), config.n_explore_steps, posterior)
    test = task_set_returns(model, vec_env, list(model.test_tasks[:n_tasks]), config.n_explore_steps, posterior)
    result: dict[str, Any] = run_header(config, posterior)
    for name, task_set in (("train", train), ("test", test)):
        for choice in (*Z_CHOICES, "still"):
            values = task_set["returns"][choice]
            result[f"{name}_{choice}"] = float(values.mean())
            result[f"{name}_{choice}_per_task"] = values.tolist()
    result["test_to_train_z_distance_ratio"] = nearest_distance_ratio(train["z"], test["z"])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_folder_arguments(parser)
    parser.add_argument("--n-tasks", type=int, default=20, help="tasks per set (default 20)")
    args = parser.parse_args()
    results = {
        str(run_dir): evaluate_run(run_dir, args.n_tasks, args.posterior, args.trusted) for run_dir in args.run_dirs
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print("| run | train: own z | other task's z | z = 0 | test: own z | other task's z | z = 0 | z distance ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for run_dir, r in results.items():
        print(
            f"| {run_dir} | {r['train_own']:.2f} | {r['train_other']:.2f} | {r['train_prior_mean']:.2f} "
            f"| {r['test_own']:.2f} | {r['test_other']:.2f} | {r['test_prior_mean']:.2f} "
            f"| {r['test_to_train_z_distance_ratio']:.2f} |"
        )


if __name__ == "__main__":
    main()
