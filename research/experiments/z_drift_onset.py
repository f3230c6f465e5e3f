"""When and why z drifts away from the prior on non-linear gaze for PEARL and Vanilla PEARL, not for RBF-PEARL.

In the re-run of the reproduction grid (``research/results/reproduction_v2/``, seed 0, non-linear gaze) the KL
of PEARL's and Vanilla PEARL's training posteriors to the prior ends at 928 and 1630 nats per task, against
10.8-13.0 for RBF-PEARL and RBF-PEARL-fp, and it is already 48 and 95 at the first logged iteration (500
gradient steps), against 4.2-5.1. The encoder is trained by the critics' loss through z plus ``kl_lambda``
times the KL, so z can drift when the critics' loss pulls harder on z than the KL holds it. Two candidate
reasons, which this probe separates:

- the critics' sensitivity to z: the RBF layer's features are bounded Gaussians of z, PEARL's parameter-matched
  MLP and Vanilla PEARL's identity are not, so a critic can read (and its loss push) an unbounded z;
- the size of the critics' loss: non-linear gaze's rewards (up to thousands per episode) make the squared
  TD error large next to the KL term; ``reward_scale`` shrinks the critics' targets (and so their loss and
  its pull on z) without touching what the encoder sees.

For each configuration the cpu-scale model of non-linear gaze is built with ``--n-train-tasks`` training
tasks (the same seed, so the same tasks and initial collection for every variant), then trained for
``--steps`` gradient steps in chunks of ``--chunk``; after each chunk the probe records the chunk's mean KL
per task and critic loss (the values ``train()`` logs) and the critics' mean absolute gradient of Q with
respect to z on a fresh meta-batch (each training task's own posterior mean as z).

    python -m research.experiments.z_drift_onset [--steps 1000] [--chunk 100] [--n-train-tasks 40]
        [--out research/results/diagnostics/z_drift_onset.json]
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_pearl import PEARL
from sb3_pearl_zoo.experiment import constructor_kwargs, resolve_config

ENV_ID = "SocialRL/GazeControlNonLinear-v0"
# (label, algorithm, overrides): the four variants as the grid runs them, and PEARL with its critics'
# targets scaled down, which shrinks their loss's pull on z and leaves the features of z as they are.
CONFIGURATIONS = (
    ("RBF-PEARL", "rbf_pearl", {}),
    ("RBF-PEARL-fp", "rbf_pearl_fp", {}),
    ("PEARL", "mlp_pearl", {}),
    ("Vanilla PEARL", "vanilla_pearl", {}),
    ("PEARL, reward_scale 0.1", "mlp_pearl", {"reward_scale": 0.1}),
)


def build(algo: str, overrides: dict[str, Any], n_train_tasks: int, seed: int) -> PEARL:
    """The cpu-scale model of non-linear gaze with ``n_train_tasks`` training tasks, after its initial
    collection (``learn`` up to the first iteration's gradient steps would start)."""
    config = resolve_config(algo, ENV_ID, overrides={"n_train_tasks": n_train_tasks, "precision": "fp32", **overrides})
    kwargs = constructor_kwargs(config)
    model = PEARL(env=gym.make(ENV_ID), seed=seed, **kwargs)
    model.learn(kwargs["n_initial_steps"] * n_train_tasks + 1)  # the initial collection and one iteration
    return model


def z_sensitivity(model: PEARL) -> float:
    """The critics' mean absolute dQ/dz on a meta-batch, z being each task's own posterior mean."""
    tasks = np.random.choice(model.n_train_tasks, model.meta_batch_size, replace=False)
    context = model.replay_buffer.sample_context(tasks, model.context_batch_size)
    batch = model.replay_buffer.sample(tasks, model.batch_size)
    with th.no_grad():
        mean, _ = model.encoder.posterior(context)
    z = mean.unsqueeze(1).clone().requires_grad_(True)
    obs = model.policy.flatten_obs(batch.observations)
    q_values = model.critic(obs, batch.actions, z)
    gradient = th.autograd.grad(sum(q.sum() for q in q_values), z)[0]
    n_samples = len(q_values) * batch.actions.shape[0] * batch.actions.shape[1]
    return float(gradient.abs().sum() / (n_samples * model.latent_dim))


def trajectory(model: PEARL, steps: int, chunk: int) -> list[dict[str, float]]:
    """The KL per task, critic loss and z sensitivity after each chunk of gradient steps."""
    rows = []
    for done in range(chunk, steps + 1, chunk):
        model.train(chunk, model.batch_size)
        logged = model.logger.name_to_value
        rows.append(
            {
                "gradient_steps": done,
                "kl": float(logged["train/kl"]),
                "critic_loss": float(logged["train/critic_loss"]),
                "dq_dz": z_sensitivity(model),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="gradient steps per configuration")
    parser.add_argument("--chunk", type=int, default=100, help="gradient steps between records")
    parser.add_argument("--n-train-tasks", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", nargs="+", help="labels of the configurations to run (default: all)")
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("research/results/diagnostics/z_drift_onset.json")
    )
    args = parser.parse_args(argv)
    if args.steps < args.chunk or args.chunk < 1:
        raise SystemExit(f"--steps ({args.steps}) must be at least --chunk ({args.chunk}), and --chunk at least 1.")
    labels = [label for label, _, _ in CONFIGURATIONS]
    unknown = sorted(set(args.only or []) - set(labels))
    if unknown:
        raise SystemExit(f"Unknown configurations {unknown}; known: {labels}.")
    th.set_num_threads(1)
    results: dict[str, Any] = {"env_id": ENV_ID, "n_train_tasks": args.n_train_tasks, "seed": args.seed, "runs": {}}
    for label, algo, overrides in CONFIGURATIONS:
        if args.only and label not in args.only:
            continue
        model = build(algo, overrides, args.n_train_tasks, args.seed)
        rows = trajectory(model, args.steps, args.chunk)
        results["runs"][label] = {"algo": algo, "overrides": overrides, "rows": rows}
        last = rows[-1]
        print(
            f"{label}: after {last['gradient_steps']} steps KL {last['kl']:.1f} nats per task, critic loss "
            f"{last['critic_loss']:.1f}, mean |dQ/dz| {last['dq_dz']:.3f}",
            flush=True,
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
