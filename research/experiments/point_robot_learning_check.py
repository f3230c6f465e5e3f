"""Learning check on the point robot: does PEARL close the gap between a task-blind SAC and the oracle?

Returns on the 20 meta-test tasks, in the paper's protocol (PEARL: 200 exploration steps with z from the
prior, then one episode with the adapted z; the others: one episode), the same start states for all:

- oracle: moves straight to the true goal (the best possible return);
- task-blind SAC: one SB3 SAC trained over all training tasks (a random one per episode) without z;
- RBF-PEARL and vanilla PEARL, meta-trained with the small CPU configuration below, each adapted with
  the PEARL posterior mean (``posterior="product"``, the check) and with the paper's mean of the
  per-transition means (``posterior="mean"``, reported alongside).

The score of a method is ``(return - blind) / (oracle - blind)``, the fraction of the gap it closes.
Runs go two at a time in separate processes (one torch thread each). Writes ``summary.json``, one
``evaluations.npz`` per PEARL variant and ``learning_curves.png`` into ``--out``.

    python -m research.experiments.point_robot_learning_check [--out research/results/point_robot_learning_check]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

ENV_ID = "SocialRL/PointRobot-v0"
EVAL_SEED = 1000
PEARL_CONFIG = dict(
    latent_dim=5,
    n_train_tasks=40,
    n_test_tasks=20,
    n_initial_steps=200,
    n_tasks_per_iteration=5,
    n_prior_steps=100,
    n_posterior_steps=0,
    n_extra_posterior_steps=100,
    gradient_steps=500,
    meta_batch_size=8,
    batch_size=64,
    context_batch_size=32,
    kl_lambda=0.01,
    reward_scale=5.0,
    use_next_obs_in_context=True,
    learning_rate=3e-4,
)
PEARL_NETS = {"net_arch": [64, 64, 64], "encoder_net_arch": [64, 64, 64]}
POSTERIORS = ("product", "mean")
# With kl_lambda=0.01 the task representations spread to about +-3.7, beyond the default RBF centres in
# [-3, 3]; centres over [-4, 4] cover them (measured on seeds 0 and 1: 69 % -> 74 % and 64 % -> 73 % of the
# gap closed).
VARIANTS = {
    "rbf_pearl": ("RBFContextPolicy", {"rbf_range": (-4.0, 4.0)}),
    "vanilla_pearl": ("ContextPolicy", {}),
}


def episode_returns(act, tasks: list) -> np.ndarray:
    """One episode per task from the evaluation start states with ``act(obs, task) -> action``."""
    import envs  # noqa: F401

    env = gym.make(ENV_ID)
    returns = []
    for index, task in enumerate(tasks):
        env.unwrapped.set_task(task)
        obs, _ = env.reset(seed=EVAL_SEED + index)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs, task))
            total += reward
            done = terminated or truncated
        returns.append(total)
    return np.array(returns)


def oracle_returns(tasks: list[np.ndarray]) -> np.ndarray:
    """Returns of the policy that moves straight to each task's goal (one episode per task)."""
    max_step = gym.make(ENV_ID).unwrapped.max_step
    return episode_returns(lambda obs, goal: np.clip((goal - obs) / max_step, -1, 1), tasks)


class RandomTrainTask(gym.Wrapper):
    """Draws one of the training tasks at every reset, so a plain SAC trains over the task distribution."""

    def __init__(self, env: gym.Env, tasks: list, seed: int):
        super().__init__(env)
        self.tasks = tasks
        self.task_rng = np.random.default_rng(seed)

    def reset(self, **kwargs):
        self.env.unwrapped.set_task(self.tasks[self.task_rng.integers(len(self.tasks))])
        return self.env.reset(**kwargs)


def run_blind_sac(train_tasks: list, test_tasks: list, total_timesteps: int, seed: int) -> dict:
    import torch as th
    from stable_baselines3 import SAC

    import envs  # noqa: F401

    th.set_num_threads(1)
    start = time.time()
    env = RandomTrainTask(gym.make(ENV_ID), train_tasks, seed)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [128, 128]}, seed=seed, verbose=0)
    model.learn(total_timesteps)
    returns = episode_returns(lambda obs, _task: model.predict(obs, deterministic=True)[0], test_tasks)
    return {"returns": returns.tolist(), "seconds": time.time() - start}


def run_pearl(name: str, total_timesteps: int, seed: int, out: str) -> dict:
    import torch as th

    import envs  # noqa: F401
    from sb3_pearl import PEARL, MetaEvalCallback, evaluate_meta

    th.set_num_threads(1)
    start = time.time()
    policy, policy_kwargs = VARIANTS[name]
    model = PEARL(policy, gym.make(ENV_ID), policy_kwargs={**PEARL_NETS, **policy_kwargs}, seed=seed, **PEARL_CONFIG)
    callback = MetaEvalCallback(
        gym.make(ENV_ID), eval_freq=10, log_path=os.path.join(out, name), posterior="product", seed=EVAL_SEED
    )
    model.learn(total_timesteps, callback=callback)
    seconds = time.time() - start
    model.save(os.path.join(out, name, "model.zip"))
    results = {}
    for posterior in POSTERIORS:
        returns, _ = evaluate_meta(
            model, gym.make(ENV_ID), model.test_tasks, n_explore_steps=200, posterior=posterior, seed=EVAL_SEED
        )
        results[posterior] = {"returns": returns[:, 0].tolist(), "seconds": seconds}
    return results


def plot(summary: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for name in VARIANTS:
        path = os.path.join(out, name, "evaluations.npz")
        if not os.path.exists(path):  # a run shorter than one evaluation period
            continue
        data = np.load(path)
        axis.plot(data["timesteps"], data["results"].mean(axis=1), marker="o", label=name)
    for name, style in (("oracle", "--"), ("blind_sac", ":")):
        axis.axhline(summary[name]["mean"], linestyle=style, color="grey", label=name)
    axis.set_xlabel("meta-training environment steps")
    axis.set_ylabel("meta-test return (20 tasks)")
    axis.set_title("Point robot: PEARL after 200 exploration steps")
    axis.legend()
    figure.tight_layout()
    figure.savefig(os.path.join(out, "learning_curves.png"), dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="research/results/point_robot_learning_check")
    parser.add_argument("--pearl-timesteps", type=int, default=90_000)
    parser.add_argument("--sac-timesteps", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)

    import envs  # noqa: F401
    from sb3_pearl.common.tasks import derive_task_seeds

    env = gym.make(ENV_ID).unwrapped
    train_seed, test_seed = derive_task_seeds(0)
    train_tasks = env.sample_tasks(PEARL_CONFIG["n_train_tasks"], train_seed)
    test_tasks = env.sample_tasks(PEARL_CONFIG["n_test_tasks"], test_seed)

    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(run_pearl, name, args.pearl_timesteps, args.seed, args.out) for name in VARIANTS}
        futures["blind_sac"] = pool.submit(run_blind_sac, train_tasks, test_tasks, args.sac_timesteps, args.seed)
        results = {}
        for name, future in futures.items():
            result = future.result()
            if name in VARIANTS:  # one entry per posterior estimate; the check uses "product"
                results[name] = result["product"]
                results[f"{name} (paper's mean z)"] = result["mean"]
            else:
                results[name] = result
    results["oracle"] = {"returns": oracle_returns(test_tasks).tolist(), "seconds": 0.0}

    oracle, blind = np.mean(results["oracle"]["returns"]), np.mean(results["blind_sac"]["returns"])
    summary = {
        "config": {**PEARL_CONFIG, **PEARL_NETS, **vars(args)},
        "variants": {name: {"policy": policy, "policy_kwargs": kwargs} for name, (policy, kwargs) in VARIANTS.items()},
    }
    for name, result in results.items():
        mean = float(np.mean(result["returns"]))
        summary[name] = {
            "mean": mean,
            "std": float(np.std(result["returns"])),
            "gap_closed": float((mean - blind) / (oracle - blind)),
            "seconds": result["seconds"],
        }
        print(
            f"{name:32s} return {mean:8.2f} +/- {summary[name]['std']:5.2f}   gap closed "
            f"{summary[name]['gap_closed']:5.2f}   ({result['seconds']:.0f} s)"
        )
    with open(os.path.join(args.out, "summary.json"), "w") as file:
        json.dump(summary, file, indent=2)
    plot(summary, args.out)


if __name__ == "__main__":
    main()
