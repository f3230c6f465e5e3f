"""Time one cpu-scale PEARL iteration and one meta-test per paper family, one task at a time against batched.

For each family, RBF-PEARL is built from the cpu-scale configuration of ``hyperparams/rbf_pearl.yml``
(10 training tasks instead of 100, so that the initial collection before timing is short; nothing timed
depends on the task count) twice in this process: with one training env (today's one-at-a-time path:
each task collects alone, one policy forward per step) and with ``n_envs`` envs (the iteration's tasks
side by side). Both use the precision that ``precision="auto"`` picks here. Timed, in CPU seconds of this
process (``time.process_time``):

- collection: one iteration's collection on the same 5 distinct tasks in each model;
- gradient steps: ``--grad-steps`` steps (scaled to the configuration's ``gradient_steps`` per iteration),
  with the achieved GFLOP/s (the step's matmul FLOPs over its time) against plain matmuls of the step's
  own layer shapes on this thread;
- meta-test: the 20 test tasks with the run's protocol (200 exploration steps, one evaluation episode,
  seeded) three ways: today's loop (per task ``adapt`` on one env, then SB3's ``evaluate_policy``,
  :func:`sb3_pearl.common.evaluation.evaluate_on_tasks`), :func:`sb3_pearl.evaluate_meta` on one env, and
  ``evaluate_meta`` on a VecEnv of 20; all three must give the same returns (up to float rounding).

    python benchmarks/iteration.py [--envs ID ...] [--grad-steps 50] [--out research/results/benchmarks/iteration.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import pathlib
import platform
import time

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from sb3_pearl import PEARL, evaluate_meta
from sb3_pearl.common.evaluation import evaluate_on_tasks
from sb3_pearl.pearl.precision import cpu_model_name
from sb3_pearl_zoo.experiment import constructor_kwargs, resolve_config
from sb3_pearl_zoo.run_config import EVAL_SEED

ENV_IDS = (
    "SocialRL/GazeControl-v0",
    "SocialRL/GazeControlNonLinear-v0",
    "SocialRL/SocialNavigation-v0",
    "SocialRL/Racer-v0",
)
N_TRAIN_TASKS = 10
META_TEST_KEYS = {"today": "today", "one_at_a_time": "one", "batched": "wide"}


def build_model(env_id: str, n_envs: int) -> tuple[PEARL, dict]:
    """RBF-PEARL at the cpu scale with ``N_TRAIN_TASKS`` training tasks, after its initial collection."""
    config = resolve_config("rbf_pearl", env_id, overrides={"n_train_tasks": N_TRAIN_TASKS})
    kwargs = constructor_kwargs(config)
    model = PEARL(env=config.make_vec_env(n_envs), seed=0, **kwargs)
    model.set_logger(configure(None, []))
    model.learn(kwargs["n_initial_steps"] * N_TRAIN_TASKS)  # the initial collection only
    return model, {"config": config, "kwargs": kwargs}


def cpu_seconds(work) -> float:
    start = time.process_time()
    work()
    return time.process_time() - start


def mlp_layer_shapes(widths: list[int]) -> list[tuple[int, int]]:
    return list(itertools.pairwise(widths))


def step_matmuls(model: PEARL) -> list[tuple[int, int, int, int]]:
    """The matmuls of one gradient step as ``(rows, inner, columns, passes)``, ``passes`` counting a
    forward as 1 and a forward with backward as 3 (the weight and input gradients each cost a forward).

    Per step: encoder on the context (3), actor on s (3) and on s' (1), two target critics (1 each), two
    critics with gradients (3 each) and two critics for the actor loss (2 each: input gradients only).
    Only the per-sample part of each first layer is counted (the task part runs once per task)."""
    samples = model.meta_batch_size * model.batch_size
    obs_dim = int(np.prod(model.observation_space.shape))
    action_dim = int(np.prod(model.action_space.shape))
    net_arch = model.policy.net_arch
    actor = mlp_layer_shapes([obs_dim, *net_arch, 2 * action_dim])
    critic = mlp_layer_shapes([obs_dim + action_dim, *net_arch, 1])
    encoder = mlp_layer_shapes([model.context_dim, *model.policy.encoder_net_arch, 2 * model.latent_dim])
    context_rows = model.meta_batch_size * model.context_batch_size
    matmuls = [(context_rows, k, n, 3) for k, n in encoder]
    matmuls += [(samples, k, n, 3 + 1) for k, n in actor]
    n_critics = model.policy.n_critics
    matmuls += [(samples, k, n, n_critics * (1 + 3 + 2)) for k, n in critic]
    return matmuls


def step_flops(model: PEARL) -> float:
    return float(sum(2 * m * k * n * passes for m, k, n, passes in step_matmuls(model)))


def plain_matmul_gflops(model: PEARL, repeats: int = 5) -> float:
    """GFLOP/s of plain fp32 matmuls of the step's own shapes, each weighted by its passes."""
    operands = [(th.randn(m, k), th.randn(k, n), passes) for m, k, n, passes in step_matmuls(model)]
    for a, b, _ in operands:
        a @ b

    def run() -> None:
        for a, b, passes in operands:
            for _ in range(passes):
                a @ b

    seconds = min(cpu_seconds(run) for _ in range(repeats))
    return step_flops(model) / seconds / 1e9


def benchmark_env(env_id: str, grad_steps: int) -> dict:
    sequential, settings = build_model(env_id, n_envs=1)
    config = settings["config"]
    n_envs = config.n_envs
    batched, _ = build_model(env_id, n_envs=n_envs)
    tasks = np.arange(n_envs)
    callbacks = {model: model._init_callback(None) for model in (sequential, batched)}
    collect = {
        "one_at_a_time": cpu_seconds(
            lambda: [sequential._collect_round(callbacks[sequential], tasks[i : i + 1]) for i in range(n_envs)]
        ),
        "batched": cpu_seconds(lambda: batched._collect_round(callbacks[batched], tasks)),
    }
    batched.train(2, batched.batch_size)  # warm-up
    per_step = cpu_seconds(lambda: batched.train(grad_steps, batched.batch_size)) / grad_steps
    gradient_steps = settings["kwargs"]["gradient_steps"]
    test_tasks = batched.test_tasks
    protocol = {"n_explore_steps": config.n_explore_steps, "posterior": config.eval_posterior, "seed": EVAL_SEED}
    results = {}
    meta_test = {
        "today": cpu_seconds(
            lambda: results.update(
                today=evaluate_on_tasks(
                    batched,
                    config.make_env(),
                    test_tasks,
                    config.n_explore_steps,
                    1,
                    True,
                    EVAL_SEED,
                    posterior=config.eval_posterior,
                )[0]
            )
        ),
        "one_at_a_time": cpu_seconds(
            lambda: results.update(one=evaluate_meta(batched, config.make_env(), test_tasks, **protocol)[0])
        ),
        "batched": cpu_seconds(
            lambda: results.update(
                wide=evaluate_meta(batched, config.make_vec_env(len(test_tasks)), test_tasks, **protocol)[0]
            )
        ),
    }
    step_gflops = step_flops(batched) / per_step / 1e9
    return {
        "precision": batched.precision,
        "precision_reason": batched.precision_reason,
        "n_envs": n_envs,
        "collection_steps": int(
            sum(getattr(batched, key) for key in ("n_prior_steps", "n_posterior_steps", "n_extra_posterior_steps"))
            * n_envs
        ),
        "collect_s": collect,
        "collect_ratio": collect["batched"] / collect["one_at_a_time"],
        "gradient_step_ms": 1e3 * per_step,
        "gradient_steps_per_iteration": gradient_steps,
        "train_s_per_iteration": per_step * gradient_steps,
        "step_gflops": step_gflops,
        "plain_matmul_gflops": plain_matmul_gflops(batched),
        "meta_test_s": meta_test,
        "meta_test_ratio": meta_test["batched"] / meta_test["today"],
        "meta_test_return": {name: float(results[key].mean()) for name, key in META_TEST_KEYS.items()},
        "meta_test_max_abs_difference": float(
            max(np.abs(results[key] - results["today"]).max() for key in META_TEST_KEYS.values())
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS))
    parser.add_argument("--grad-steps", type=int, default=50, help="gradient steps timed per env")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("research/results/benchmarks/iteration.json"))
    args = parser.parse_args()
    th.set_num_threads(1)
    report = {
        "cpu": cpu_model_name() or platform.processor(),
        "torch": th.__version__,
        "threads": 1,
        "grad_steps_timed": args.grad_steps,
        "results": {},
    }
    for env_id in args.envs:
        result = benchmark_env(env_id, args.grad_steps)
        report["results"][env_id] = result
        print(
            f"{env_id} ({result['precision']}): collection {result['collect_s']['one_at_a_time']:.2f} -> "
            f"{result['collect_s']['batched']:.2f} s ({result['collect_ratio']:.2f} x); gradient step "
            f"{result['gradient_step_ms']:.1f} ms, {result['step_gflops']:.1f} GFLOP/s against "
            f"{result['plain_matmul_gflops']:.1f} for plain matmuls of its shapes; meta-test "
            f"{result['meta_test_s']['today']:.1f} (today) / {result['meta_test_s']['one_at_a_time']:.1f} "
            f"(evaluate_meta, one env) -> {result['meta_test_s']['batched']:.1f} s batched "
            f"({result['meta_test_ratio']:.2f} x today's), returns "
            + " / ".join(f"{value:.2f}" for value in result["meta_test_return"].values()),
            flush=True,
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
