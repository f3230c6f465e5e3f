"""Time PEARL's gradient step at the cpu scale of ``hyperparams/rbf_pearl.yml``, in fp32 and in bf16.

For each env, RBF-PEARL is built from the cpu-scale configuration (10 training tasks, to collect less
before timing), fills its buffer with the initial collection, and times ``--steps`` gradient steps per
repeat, alternating fp32 and bf16; the median over ``--repeats`` is reported and written to ``--out``.

    python benchmarks/cpu_scale_grad_step.py [--envs ID ...] [--steps 60] [--repeats 3] [--threads 1] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

import gymnasium as gym
import torch as th

from sb3_pearl import PEARL
from sb3_pearl_zoo.experiment import constructor_kwargs, resolve_config

ENV_IDS = ("SocialRL/Racer-v0", "SocialRL/SocialNavigation-v0", "SocialRL/GazeControl-v0")
PRECISIONS = ("fp32", "bf16")


def build_model(env_id: str, precision: str) -> PEARL:
    """RBF-PEARL at the cpu scale with 10 training tasks, after its initial collection."""
    kwargs = constructor_kwargs(resolve_config("rbf_pearl", env_id, overrides={"n_train_tasks": 10}))
    model = PEARL(env=gym.make(env_id), seed=0, **{**kwargs, "precision": precision})
    model.learn(kwargs["n_initial_steps"] * 10 + 1)  # the initial collection and one iteration
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), help="env ids (default: racer, navigation, gaze)")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("research/results/benchmarks/cpu_scale_grad_step.json")
    )
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    results = {}
    for env_id in args.envs:
        models = {precision: build_model(env_id, precision) for precision in PRECISIONS}
        timings: dict[str, list[float]] = {precision: [] for precision in PRECISIONS}
        for _ in range(args.repeats):
            for precision, model in models.items():
                start = time.perf_counter()
                model.train(args.steps, model.batch_size)
                timings[precision].append((time.perf_counter() - start) / args.steps * 1e3)
        medians = {precision: statistics.median(values) for precision, values in timings.items()}
        results[env_id] = {
            **{f"{p}_ms": round(v, 2) for p, v in medians.items()},
            "ratio": medians["bf16"] / medians["fp32"],
        }
        print(
            f"{env_id}: fp32 {medians['fp32']:.1f} ms, bf16 {medians['bf16']:.1f} ms per step "
            f"(bf16 / fp32 = {results[env_id]['ratio']:.2f})",
            flush=True,
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"threads": args.threads, "steps": args.steps, "results": results}, indent=2))


if __name__ == "__main__":
    main()
