"""Time PEARL's gradient step at the cpu scale of ``hyperparams/``, in fp32 and in bf16.

For each env and each PEARL variant of ``--algos`` (default RBF-PEARL), the model is built from its
cpu-scale configuration (10 training tasks, to collect less before timing), fills its buffer with the
initial collection, and times ``--steps`` gradient steps per repeat, alternating the ``--precisions``; the
median over ``--repeats`` is reported and written to ``--out`` as ``{"threads", "steps", "results": {env id:
{algo: {"fp32_ms", "bf16_ms", "ratio"}}}}`` (the timed precisions; ``ratio`` is bf16 / fp32 when both are).

    python benchmarks/cpu_scale_grad_step.py [--envs ID ...] [--algos NAME ...] [--precisions fp32 bf16]
        [--steps 60] [--repeats 3] [--threads 1] [--out FILE]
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


def build_model(env_id: str, precision: str, algo: str = "rbf_pearl") -> PEARL:
    """A PEARL variant at the cpu scale with 10 training tasks, after its initial collection."""
    kwargs = constructor_kwargs(resolve_config(algo, env_id, overrides={"n_train_tasks": 10}))
    model = PEARL(env=gym.make(env_id), seed=0, **{**kwargs, "precision": precision})
    model.learn(kwargs["n_initial_steps"] * 10 + 1)  # the initial collection and one iteration
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), help="env ids (default: racer, navigation, gaze)")
    parser.add_argument("--algos", nargs="+", default=["rbf_pearl"], help="PEARL variants (default: rbf_pearl)")
    parser.add_argument("--precisions", nargs="+", choices=PRECISIONS, default=list(PRECISIONS))
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("research/results/benchmarks/cpu_scale_grad_step.json")
    )
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    results: dict[str, dict] = {}
    for env_id, algo in ((env_id, algo) for env_id in args.envs for algo in args.algos):
        models = {precision: build_model(env_id, precision, algo) for precision in args.precisions}
        timings: dict[str, list[float]] = {precision: [] for precision in args.precisions}
        for _ in range(args.repeats):
            for precision, model in models.items():
                start = time.perf_counter()
                model.train(args.steps, model.batch_size)
                timings[precision].append((time.perf_counter() - start) / args.steps * 1e3)
        medians = {precision: statistics.median(values) for precision, values in timings.items()}
        cell = {f"{p}_ms": round(v, 2) for p, v in medians.items()}
        if len(medians) == len(PRECISIONS):
            cell["ratio"] = medians["bf16"] / medians["fp32"]
        results.setdefault(env_id, {})[algo] = cell
        timed = ", ".join(f"{p} {v:.1f} ms" for p, v in medians.items())
        print(f"{env_id}, {algo}: {timed} per step", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"threads": args.threads, "steps": args.steps, "results": results}, indent=2))


if __name__ == "__main__":
    main()
