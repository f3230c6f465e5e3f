"""When and why z drifts away from the prior on non-linear gaze for PEARL and Vanilla PEARL, not for RBF-PEARL.

In the re-run of the reproduction grid (``research/results/reproduction_v2/``, non-linear gaze) the KL of PEARL's
and Vanilla PEARL's training posteriors to the prior ends at 928 and 1630 nats per task (seed 0), against
10.8-13.0 for RBF-PEARL's three seeds and RBF-PEARL-fp's seed 0, and it is already 48 and 95 at the first logged
iteration (after 500 gradient steps), against 4.2-5.1. The encoder is trained by the critics' loss through the
reparameterised z plus ``kl_lambda`` times the KL, so z moves as far as the critics' loss pulls it against the
KL's pull back. This probe measures the two pulls and the critics' sensitivity to z as training starts:

- ``critic_pull``: the mean absolute gradient of the critics' loss with respect to each task's z, as
  ``train()`` computes it (a forward hook on the critics records it at every gradient step of a chunk; the
  KL does not depend on z, so this is all of the loss's pull through z);
- ``kl_pull``: the KL term's gradient with respect to a posterior mean, ``kl_lambda x |mean|`` per task and
  dimension (with ``kl_reduction: sum``), on a fresh meta-batch;
- ``dq_dz``: the critics' mean absolute per-sample dQ/dz on that meta-batch (each sample with its own copy of
  its task's posterior mean), how strongly the critics read z at all.

For each configuration the cpu-scale model of ``--env`` is built with ``--n-train-tasks`` training tasks and the
same seed (so the same tasks; the initial collection's actions differ with each variant's untrained policy),
trained through its initial collection and first iteration, then for ``--steps`` more gradient steps in chunks
of ``--chunk``. After each chunk it records the gradient steps so far, the chunk's mean KL per task and critic
loss (what ``train()`` logs), and the three quantities above. One configuration scales the critics' targets
down (``reward_scale`` 0.1 instead of the cpu scale's 5), which shrinks their loss and its pull on z.

    python -m research.experiments.z_drift_onset [--steps 1000] [--chunk 100] [--n-train-tasks 40]
        [--env SocialRL/GazeControlNonLinear-v0] [--only LABEL ...]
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

DEFAULT_ENV_ID = "SocialRL/GazeControlNonLinear-v0"
# (label, algorithm, overrides): the four variants as the grid runs them, and PEARL with its critics'
# targets scaled down, which shrinks their loss's pull on z and leaves the features of z as they are.
CONFIGURATIONS = (
    ("RBF-PEARL", "rbf_pearl", {}),
    ("RBF-PEARL-fp", "rbf_pearl_fp", {}),
    ("PEARL", "mlp_pearl", {}),
    ("Vanilla PEARL", "vanilla_pearl", {}),
    ("PEARL, reward_scale 0.1", "mlp_pearl", {"reward_scale": 0.1}),
)


def build(env_id: str, algo: str, overrides: dict[str, Any], n_train_tasks: int, seed: int) -> PEARL:
    """The cpu-scale model of ``env_id`` with ``n_train_tasks`` training tasks, after its initial collection and
    its first iteration (whose ``gradient_steps`` updates have run)."""
    config = resolve_config(algo, env_id, overrides={"n_train_tasks": n_train_tasks, "precision": "fp32", **overrides})
    kwargs = constructor_kwargs(config)
    model = PEARL(env=gym.make(env_id), seed=seed, **kwargs)
    model.learn(kwargs["n_initial_steps"] * n_train_tasks + 1)  # the initial collection and one iteration
    return model


class CriticPull:
    """Records, at every gradient step, the mean absolute gradient of the critics' loss with respect to the
    reparameterised z ``[tasks, 1, latent]`` (the only critic call whose z requires a gradient)."""

    def __init__(self, model: PEARL):
        self.values: list[float] = []
        self.handle = model.critic.register_forward_hook(self._on_forward)

    def _on_forward(self, module: th.nn.Module, inputs: tuple[th.Tensor, ...], output: Any) -> None:
        z = inputs[2]
        if z.requires_grad:
            z.register_hook(lambda gradient: self.values.append(float(gradient.abs().mean())))

    def take(self) -> float:
        """The mean over the steps recorded since the last call (NaN if none)."""
        values, self.values = self.values, []
        return float(np.mean(values)) if values else float("nan")


def fresh_batch_measures(model: PEARL) -> dict[str, float]:
    """``kl_pull`` and ``dq_dz`` (see the module docstring) on a fresh meta-batch."""
    tasks = np.random.choice(model.n_train_tasks, model.meta_batch_size, replace=False)
    context = model.replay_buffer.sample_context(tasks, model.context_batch_size)
    batch = model.replay_buffer.sample(tasks, model.batch_size)
    with th.no_grad():
        mean, _ = model.encoder.posterior(context)
    obs = model.policy.flatten_obs(batch.observations)
    z = mean.unsqueeze(1).expand(-1, batch.actions.shape[1], -1).clone().requires_grad_(True)
    q_values = model.critic(obs, batch.actions, z)
    sensitivities = [th.autograd.grad(q.sum(), z, retain_graph=True)[0].abs().mean() for q in q_values]
    per_task_scale = 1.0 if model.kl_reduction == "sum" else 1.0 / len(tasks)
    return {
        "kl_pull": float(model.kl_lambda * per_task_scale * mean.abs().mean()),
        "dq_dz": float(th.stack(sensitivities).mean()),
    }


def trajectory(model: PEARL, steps: int, chunk: int) -> list[dict[str, float]]:
    """The records after each chunk of gradient steps."""
    pull = CriticPull(model)
    rows = []
    try:
        for _ in range(steps // chunk):
            model.train(chunk, model.batch_size)
            logged = model.logger.name_to_value
            rows.append(
                {
                    "gradient_steps": int(model._n_updates),
                    "kl": float(logged["train/kl"]),
                    "critic_loss": float(logged["train/critic_loss"]),
                    "critic_pull": pull.take(),
                    **fresh_batch_measures(model),
                }
            )
    finally:
        pull.handle.remove()
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="gradient steps after the first iteration")
    parser.add_argument("--chunk", type=int, default=100, help="gradient steps between records")
    parser.add_argument("--n-train-tasks", type=int, default=40)
    parser.add_argument("--env", default=DEFAULT_ENV_ID, help=f"env id (default {DEFAULT_ENV_ID})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", nargs="+", help="labels of the configurations to run (default: all)")
    parser.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("research/results/diagnostics/z_drift_onset.json")
    )
    args = parser.parse_args(argv)
    if args.chunk < 1 or args.steps < args.chunk:
        raise SystemExit(f"--chunk ({args.chunk}) must be at least 1 and --steps ({args.steps}) at least --chunk.")
    labels = [label for label, _, _ in CONFIGURATIONS]
    unknown = sorted(set(args.only or []) - set(labels))
    if unknown:
        raise SystemExit(f"Unknown configurations {unknown}; known: {labels}.")
    th.set_num_threads(1)
    results: dict[str, Any] = {"env_id": args.env, "n_train_tasks": args.n_train_tasks, "seed": args.seed, "runs": {}}
    for label, algo, overrides in CONFIGURATIONS:
        if args.only and label not in args.only:
            continue
        rows = trajectory(build(args.env, algo, overrides, args.n_train_tasks, args.seed), args.steps, args.chunk)
        results["runs"][label] = {"algo": algo, "overrides": overrides, "rows": rows}
        last = rows[-1]
        print(
            f"{label}: after {last['gradient_steps']} gradient steps KL {last['kl']:.1f} nats per task, critic loss "
            f"{last['critic_loss']:.1f}, pulls on z: critics {last['critic_pull']:.4f}, KL {last['kl_pull']:.4f}; "
            f"mean |dQ/dz| {last['dq_dz']:.3f}",
            flush=True,
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
