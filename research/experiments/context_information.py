"""How much of a held-out task do the meta-test's exploration steps reveal, to an estimator that knows every
training task's reward exactly?

``z_probe.py`` reads the task back from PEARL's z; when that fails, either the encoder does not extract what
the exploration shows, or the exploration shows too little. This probe separates the two without any
learned estimator. For each test task of a PEARL run folder the final model explores as in the meta-test
(the run's exploration length, z from the prior, the meta-test's seeds), and the same action sequence is
replayed from the same start under every training task. The training task whose rewards match the observed
ones best (least squares over the exploration steps) is the **matched** task: the best guess a perfect
encoder limited to the training tasks could make from this context. Two other guesses bound it:

- ``nearest``: the training task nearest to the test task's description (z_probe's targets, standardised
  on the training tasks): what a lookup among the training tasks reaches with full information;
- ``random``: a training task drawn at random: no information.

Scores per run: R^2 of each guess's description against the true one (as z_probe scores z, so the two are
comparable), and, with ``--oracle RUN_DIR`` (an oracle SAC on the same test tasks), the oracle's return on
each test task when told the true task, the matched, the nearest and the random training task, next to
PEARL's own adapted z (``--posterior``'s estimate) on the same start states. If ``matched`` is close to
``nearest``, the exploration carries what a lookup needs and a gap in z is the encoder's; if it is close
to ``random``, the context itself says too little.

The replay needs dynamics that do not depend on the task (the families whose tasks are reward functions:
the racer, gaze, half-cheetah velocity); the script checks that every replay reproduces the explored
observations and the true task's rewards, and stops otherwise.

    python -m research.experiments.context_information RUN_DIR [RUN_DIR ...] --out FILE \
        [--oracle ORACLE_RUN_DIR] [--target racer_reward_curves] [--trusted]
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from research.experiments.run_arguments import add_run_folder_arguments, load_final_model, run_header
from research.experiments.task_inference import episode_return
from research.experiments.z_probe import TARGETS, describe, r_squared
from sb3_pearl import PEARL
from sb3_pearl.common.task_wrappers import TaskEncodingWrapper
from sb3_pearl.common.tasks import held_out_task_set
from sb3_pearl_zoo.experiment import EVAL_SEED, read_config
from sb3_pearl_zoo.multitask_sac import split_multitask

GUESSES = ("matched", "nearest", "random")
RANDOM_GUESS_SEED = 12345


class ExplorationRecorder(VecEnvWrapper):
    """Records the actions every sub-env receives and the rewards it returns, from the last ``reset`` on."""

    def __init__(self, venv: VecEnv):
        super().__init__(venv)
        self.actions: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []

    def reset(self):
        self.actions, self.rewards = [], []
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.actions.append(np.array(actions, copy=True))
        self.venv.step_async(actions)

    def step_wait(self):
        observations, rewards, dones, infos = self.venv.step_wait()
        self.rewards.append(np.array(rewards, copy=True))
        return observations, rewards, dones, infos


def explore(
    model: PEARL, make_env: Callable[[], gym.Env], tasks: list, n_steps: int, posterior: str
) -> dict[str, np.ndarray]:
    """The meta-test's exploration of every task (task ``i`` from seed ``EVAL_SEED + i``), as arrays
    ``actions [tasks, steps, action_dim]`` and ``rewards [tasks, steps]``, and each task's adapted z
    (``posterior``'s estimate)."""
    recorder = ExplorationRecorder(DummyVecEnv([make_env for _ in tasks]))
    for index, task in enumerate(tasks):
        recorder.env_method("set_task", task, indices=[index])
    z = model.infer_z(recorder, n_steps, posterior, seed=EVAL_SEED)  # sub-env i explores from EVAL_SEED + i
    recorder.close()
    return {
        "actions": np.stack(recorder.actions, axis=1),
        "rewards": np.stack(recorder.rewards, axis=1).astype(np.float64),
        "z": z.detach().cpu().numpy(),
    }


def replay(env: gym.Env, task: Any, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(observations, rewards)`` of ``actions`` under ``task`` from the start state of ``seed``; an episode
    that ends is followed by an unseeded reset, as a DummyVecEnv does."""
    env.unwrapped.set_task(task)
    observation, _ = env.reset(seed=seed)
    observations, rewards = [], []
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(np.asarray(observation, dtype=np.float64))
        rewards.append(float(reward))
        if terminated or truncated:
            observation, _ = env.reset()
    return np.stack(observations), np.asarray(rewards)


def candidate_rewards(
    env: gym.Env, candidates: list, true_task: Any, seed: int, actions: np.ndarray, observed_rewards: np.ndarray
) -> np.ndarray:
    """Every candidate's rewards along the explored actions, ``[candidates, steps]``, after checking that the
    replay reproduces the exploration: the true task's rewards, and the same observations under every task."""
    observations, rewards = replay(env, true_task, seed, actions)
    if not np.allclose(rewards, observed_rewards, rtol=1e-5, atol=1e-6):
        raise SystemExit(
            "Replaying the exploration's actions under its own task does not reproduce its rewards: the env "
            "is not deterministic given the reset seed, or resets differently from a DummyVecEnv."
        )
    found = np.empty((len(candidates), len(actions)))
    for index, candidate in enumerate(candidates):
        candidate_observations, found[index] = replay(env, candidate, seed, actions)
        if not np.allclose(candidate_observations, observations, rtol=1e-5, atol=1e-6):
            raise SystemExit(
                f"The dynamics depend on the task (training task {index} gives other observations for the same "
                "actions): reward matching needs a family whose tasks differ only in their reward."
            )
    return found


def best_matches(observed: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Index of the candidate with the least squared reward error, per explored task: ``observed [tasks,
    steps]``, ``candidates [tasks, candidates, steps]``."""
    return ((candidates - observed[:, None, :]) ** 2).sum(axis=-1).argmin(axis=1)


def nearest_in_description(train_y: np.ndarray, test_y: np.ndarray) -> np.ndarray:
    """Index of the training task nearest to each test task, in descriptions standardised on the training
    tasks (constant dimensions left out)."""
    varying = train_y.std(axis=0) > 1e-8
    mean, std = train_y[:, varying].mean(axis=0), train_y[:, varying].std(axis=0)
    train, test = (train_y[:, varying] - mean) / std, (test_y[:, varying] - mean) / std
    return np.linalg.norm(test[:, None] - train[None], axis=-1).argmin(axis=1)


def description_r_squared(train_y: np.ndarray, test_y: np.ndarray, guessed_y: np.ndarray) -> float:
    """Mean R^2 over the varying dimensions of a guess's description against the true one, standardised on
    the training tasks (z_probe's score: the training tasks' mean scores 0)."""
    varying = train_y.std(axis=0) > 1e-8
    mean, std = train_y[:, varying].mean(axis=0), train_y[:, varying].std(axis=0)
    return float(r_squared((test_y[:, varying] - mean) / std, (guessed_y[:, varying] - mean) / std).mean())


class ClaimedTaskEncoding(TaskEncodingWrapper):
    """The oracle's observation with the encoding of ``claimed`` (another task) in place of the env's own."""

    claimed: Any = None

    def encoding(self) -> np.ndarray:
        if self.claimed is None:
            return super().encoding()
        return np.asarray(self.env.unwrapped.encode_task(self.claimed), dtype=np.float32)


def check_same_test_tasks(env: gym.Env, oracle_dir: pathlib.Path, test_tasks: list) -> None:
    """Stop unless the oracle run was evaluated on the PEARL run's test tasks (same env and task draw)."""
    config = read_config(oracle_dir)
    if not config.algo.startswith("oracle"):
        raise SystemExit(f"--oracle needs an oracle SAC run folder, got a {config.algo} run ({oracle_dir}).")
    _, task_set = split_multitask(config.hyperparams)  # the oracle's task-set keys, its defaults filled in
    oracle_env = config.make_env()
    tasks = held_out_task_set(oracle_env, task_set["n_test_tasks"], task_set["task_seed"])
    oracle_env.close()
    encode = env.unwrapped.encode_task
    if len(tasks) != len(test_tasks) or not all(
        np.array_equal(encode(mine), encode(theirs)) for mine, theirs in zip(test_tasks, tasks, strict=True)
    ):
        raise SystemExit(
            f"The oracle in {oracle_dir} was evaluated on other test tasks than the PEARL run (different env "
            "kwargs, n_test_tasks or task_seed)."
        )


def oracle_returns(oracle_dir: pathlib.Path, make_env, test_tasks: list, claims: dict[str, list]) -> dict:
    """The oracle's return on each test task (one deterministic episode from the start state of
    ``EVAL_SEED + i``, its evaluation protocol) told each list of claimed tasks, and told the truth."""
    oracle = SAC.load(oracle_dir / "model.zip", device="cpu")
    wrapper = ClaimedTaskEncoding(make_env())
    vec_env = DummyVecEnv([lambda: Monitor(wrapper)])
    results = {}
    for name, claimed in {"true": [None] * len(test_tasks), **claims}.items():
        returns = []
        for index, task in enumerate(test_tasks):
            vec_env.env_method("set_task", task)
            wrapper.claimed = claimed[index]
            vec_env.seed(EVAL_SEED + index)
            episode, _ = evaluate_policy(
                oracle, vec_env, n_eval_episodes=1, deterministic=True, return_episode_rewards=True
            )
            returns.append(float(episode[0]))
        results[name] = returns
    vec_env.close()
    return results


def evaluate_run(
    run_dir: pathlib.Path,
    target: str,
    trusted: bool,
    oracle_dir: pathlib.Path | None = None,
    posterior: str = "product",
) -> dict[str, Any]:
    """The three guesses of every test task, their description R^2 and (with an oracle) their returns."""
    config, env, model = load_final_model(run_dir, trusted)
    train_tasks, test_tasks = list(model.train_tasks), list(model.test_tasks)
    explored = explore(model, config.make_env, test_tasks, config.n_explore_steps, posterior)
    actions, rewards = explored["actions"], explored["rewards"]
    candidates = np.stack(
        [
            candidate_rewards(env, train_tasks, task, EVAL_SEED + index, actions[index], rewards[index])
            for index, task in enumerate(test_tasks)
        ]
    )
    train_y, test_y = describe(env, train_tasks, target), describe(env, test_tasks, target)
    guesses = {
        "matched": best_matches(explored["rewards"], candidates),
        "nearest": nearest_in_description(train_y, test_y),
        "random": np.random.default_rng(RANDOM_GUESS_SEED).integers(len(train_tasks), size=len(test_tasks)),
    }
    errors = ((candidates - explored["rewards"][:, None, :]) ** 2).sum(axis=-1)
    result: dict[str, Any] = {
        **run_header(config, posterior),
        "target": target,
        "n_train_tasks": len(train_tasks),
        "n_test_tasks": len(test_tasks),
        "n_explore_steps": config.n_explore_steps,
        "guesses": {name: indices.tolist() for name, indices in guesses.items()},
        "r_squared": {
            name: description_r_squared(train_y, test_y, train_y[indices]) for name, indices in guesses.items()
        },
        # How sharply the context singles out its match: the best candidate's squared reward error against
        # the median candidate's, per test task (0: one candidate fits exactly; 1: all fit alike).
        "match_error_ratio": (errors.min(axis=1) / np.maximum(np.median(errors, axis=1), 1e-12)).tolist(),
    }
    if oracle_dir is not None:
        check_same_test_tasks(env, oracle_dir, test_tasks)
        claims = {name: [train_tasks[i] for i in indices] for name, indices in guesses.items()}
        returns = oracle_returns(oracle_dir, config.make_env, test_tasks, claims)
        vec_env = DummyVecEnv([lambda: Monitor(config.make_env())])
        own = []
        for index, task in enumerate(test_tasks):
            vec_env.env_method("set_task", task)
            own.append(episode_return(model, vec_env, explored["z"][index], EVAL_SEED + index))
        vec_env.close()
        returns["pearl_own_z"] = own
        result["oracle"] = str(oracle_dir)
        result["returns_per_task"] = returns
        result["returns"] = {name: float(np.mean(values)) for name, values in returns.items()}
    env.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_folder_arguments(parser)
    parser.add_argument("--oracle", type=pathlib.Path, help="an oracle SAC run folder on the same test tasks")
    parser.add_argument("--target", choices=TARGETS, default="encoding", help="the task description to score")
    args = parser.parse_args()
    results = {
        str(run_dir): evaluate_run(run_dir, args.target, args.trusted, args.oracle, args.posterior)
        for run_dir in args.run_dirs
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print("| run | R^2 matched / nearest / random | oracle told: true / matched / nearest / random | PEARL own z |")
    print("|---|---|---|---|")
    for run_dir, result in results.items():
        r2 = " / ".join(f"{result['r_squared'][name]:.2f}" for name in GUESSES)
        if "returns" in result:
            told = " / ".join(f"{result['returns'][name]:.1f}" for name in ("true", *GUESSES))
            own = f"{result['returns']['pearl_own_z']:.1f}"
        else:
            told, own = "(no --oracle)", ""
        print(f"| {run_dir} | {r2} | {told} | {own} |")


if __name__ == "__main__":
    main()
