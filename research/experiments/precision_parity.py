"""Learning parity of bf16 and fp32 gradient steps: meta-test return curves over seeds, same env-step axis.

Runs RBF-PEARL with ``precision="fp32"`` and ``precision="bf16"`` for several seeds on one env (two runs at
a time, one torch thread each), evaluates every ``--eval-freq`` iterations on the meta-test tasks in the
paper's protocol, and writes per-run ``evaluations.npz``, ``summary.json`` (final returns, their mean and
std over seeds, wall time) and ``parity.png`` (mean +/- std over seeds per precision) into ``--out``.
The point-robot configuration is the learning check's (``point_robot_learning_check.py``), imported from
``research.experiments``, so the script runs from the repository root as a module:

    python -m research.experiments.precision_parity --env SocialRL/PointRobot-v0 [--seeds 0 1 2] [--timesteps 60000]

Runs made elsewhere (``train.py --precision fp32|bf16 --seed N``, e.g. at the cpu scale) are summarised
without training: copy each run folder (without its model) to ``OUT/<precision>_seed<N>/`` and call

    python -m research.experiments.precision_parity --summarise --env SocialRL/GazeControl-v0 --out OUT [--seeds 0 1 2]

(the wall time then comes from the last ``time/time_elapsed`` of each run's ``progress.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from research.experiments.point_robot_learning_check import EVAL_SEED, PEARL_CONFIG, PEARL_NETS

CONFIGS = {"SocialRL/PointRobot-v0": (PEARL_CONFIG, PEARL_NETS)}
PRECISIONS = ("fp32", "bf16")


def run(env_id: str, precision: str, seed: int, timesteps: int, eval_freq: int, out: str) -> dict:
    import gymnasium as gym
    import torch as th

    import envs  # noqa: F401
    from sb3_pearl import PEARL, MetaEvalCallback

    th.set_num_threads(1)
    config, nets = CONFIGS[env_id]
    log_path = os.path.join(out, f"{precision}_seed{seed}")
    model = PEARL("RBFContextPolicy", gym.make(env_id), policy_kwargs=nets, precision=precision, seed=seed, **config)
    callback = MetaEvalCallback(
        gym.make(env_id), eval_freq=eval_freq, log_path=log_path, posterior="product", seed=EVAL_SEED, verbose=0
    )
    start = time.time()
    model.learn(timesteps, callback=callback)
    data = np.load(os.path.join(log_path, "evaluations.npz"))
    return {"final_return": float(data["results"][-1].mean()), "seconds": time.time() - start}


def plot(out: str, seeds: list[int], env_id: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for precision in PRECISIONS:
        curves = [np.load(os.path.join(out, f"{precision}_seed{seed}", "evaluations.npz")) for seed in seeds]
        steps = curves[0]["timesteps"]
        returns = np.stack([curve["results"].mean(axis=1) for curve in curves])
        mean, std = returns.mean(axis=0), returns.std(axis=0)
        axis.plot(steps, mean, label=f"{precision} ({len(seeds)} seeds)")
        axis.fill_between(steps, mean - std, mean + std, alpha=0.25)
    axis.set_xlabel("meta-training environment steps")
    axis.set_ylabel("meta-test return")
    axis.set_title(f"{env_id}: RBF-PEARL, bf16 vs fp32 gradient steps")
    axis.legend()
    figure.tight_layout()
    figure.savefig(os.path.join(out, "parity.png"), dpi=120)


def summarise_runs(out: str, seeds: list[int]) -> dict:
    """Final return and wall time of each ``OUT/<precision>_seed<N>/`` run folder made by train.py."""
    results = {}
    for precision in PRECISIONS:
        for seed in seeds:
            folder = os.path.join(out, f"{precision}_seed{seed}")
            with np.load(os.path.join(folder, "evaluations.npz")) as data:
                final_return = float(data["results"][-1].mean())
            with open(os.path.join(folder, "progress.csv")) as file:
                rows = [row for row in csv.DictReader(file) if row.get("time/time_elapsed")]
            results[f"{precision}_seed{seed}"] = {
                "final_return": final_return,
                "seconds": float(rows[-1]["time/time_elapsed"]),
            }
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="SocialRL/PointRobot-v0", help=f"env id (training: {', '.join(CONFIGS)})")
    parser.add_argument("--summarise", action="store_true", help="summarise train.py runs in --out, train nothing")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--timesteps", type=int, default=60_000)
    parser.add_argument("--eval-freq", type=int, default=10, help="iterations between evaluations")
    parser.add_argument("--out", default="research/results/precision_parity/point_robot")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    if args.summarise:
        results = summarise_runs(args.out, args.seeds)
    else:
        if args.env not in CONFIGS:
            parser.error(f"--env {args.env} has no training configuration here; allowed: {', '.join(CONFIGS)}.")
        jobs = [(precision, seed) for seed in args.seeds for precision in PRECISIONS]
        with ProcessPoolExecutor(max_workers=2) as pool:
            futures = {
                job: pool.submit(run, args.env, job[0], job[1], args.timesteps, args.eval_freq, args.out)
                for job in jobs
            }
            results = {f"{precision}_seed{seed}": future.result() for (precision, seed), future in futures.items()}
    summary: dict = {"env": args.env, "timesteps": None if args.summarise else args.timesteps, "runs": results}
    for precision in PRECISIONS:
        finals = [results[f"{precision}_seed{seed}"]["final_return"] for seed in args.seeds]
        seconds = [results[f"{precision}_seed{seed}"]["seconds"] for seed in args.seeds]
        summary[precision] = {"mean": float(np.mean(finals)), "std": float(np.std(finals)), "seconds": seconds}
        print(f"{precision}: final return {np.mean(finals):.2f} +/- {np.std(finals):.2f}, {np.mean(seconds):.0f} s/run")
    with open(os.path.join(args.out, "summary.json"), "w") as file:
        json.dump(summary, file, indent=2)
    plot(args.out, args.seeds, args.env)


if __name__ == "__main__":
    main()
