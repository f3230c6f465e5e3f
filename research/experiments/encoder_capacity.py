"""Can PEARL's encoder infer a held-out task from the meta-test's exploration when it is trained to, directly?

``context_information.py`` shows that the 200 exploration steps of the meta-test single out a training task
whose reward fits, and that PEARL's z keeps much less of what that lookup knows. Two explanations remain:
the encoder's form (one Gaussian factor per transition, multiplied; a few latent dimensions) cannot hold the
task, or PEARL's training signal (the critic's Bellman error through z) does not shape it to. This probe
trains on the exploration of a finished PEARL run folder, with the RL left out, and scores each variant by
how well it predicts a held-out task's rewards:

- ``blind``: a reward decoder on (s, a[, s']) alone, the floor: what the states tell without the task;
- ``pearl``: the run's own encoder, frozen, with a decoder trained on its z: how much of the reward function
  PEARL's z holds;
- ``supervised``: an encoder of the run's form (architecture, latent size, aggregation; or the sizes and
  aggregations asked for), trained from scratch with the decoder, by the reward error and the run's KL
  weight: what the form can learn when the loss asks for the task;
- ``matched``: no network: the rewards of the training task whose rewards fit the context best (the reward
  lookup of ``context_information``), on the query transitions.

Data: the run's final model explores every task as in the meta-test (z from the prior, the run's exploration
length). Each training task is explored ``--train-rollouts`` times (the networks' training pool) and once
more (its held-out query); each test task from the meta-test's own start (its context: exactly what the
meta-test sees) and once from another start (its query). Score: R^2 of the predicted rewards on the query
transitions, pooled over tasks, z read from the whole context (the posterior mean), and the share of the gap
from ``blind`` to a perfect prediction it closes. ``matched`` needs dynamics that do not depend on the task
(checked, as in ``context_information``).

    python -m research.experiments.encoder_capacity RUN_DIR [RUN_DIR ...] --out FILE [--trusted] \
        [--latent-dims 3 8] [--aggregations product mean_pool] [--steps 5000]
"""

from __future__ import annotations

import argparse
import copy
import json
import pathlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv
from torch.nn import functional as F

from research.experiments.context_information import best_matches, candidate_rewards, replay
from research.experiments.run_arguments import load_final_model, run_header
from sb3_pearl import PEARL
from sb3_pearl.pearl.encoder import CONTEXT_AGGREGATIONS, ContextEncoder, RewardDecoder, kl_to_standard_normal
from sb3_pearl_zoo.experiment import EVAL_SEED

# Start-state seeds of the probe's own explorations (the meta-test's contexts use EVAL_SEED + i), far apart
# so that no two explorations of one task share a start.
TRAIN_POOL_SEED = 100_000
TRAIN_QUERY_SEED = 200_000
TEST_QUERY_SEED = 300_000
EXPLORATION_CHUNK = 50  # tasks explored side by side


@dataclass
class Explorations:
    """Contexts ``[tasks, transitions, context_dim]`` of one task set, and what the columns are."""

    contexts: th.Tensor
    actions: np.ndarray  # the env's (unscaled) actions, [tasks, transitions, action_dim]
    reward_index: int

    def inputs(self) -> th.Tensor:
        """(s, a[, s']): the context without its reward column, the decoder's input."""
        return th.cat([self.contexts[..., : self.reward_index], self.contexts[..., self.reward_index + 1 :]], dim=-1)

    def rewards(self) -> th.Tensor:
        return self.contexts[..., self.reward_index]


def explore_tasks(model: PEARL, make_env: Callable[[], gym.Env], tasks: list, n_steps: int, seed: int) -> Explorations:
    """The meta-test's exploration of every task, task ``i`` from the start state of ``seed + i``."""
    chunks, actions = [], []
    for start in range(0, len(tasks), EXPLORATION_CHUNK):
        chunk = tasks[start : start + EXPLORATION_CHUNK]
        vec_env = DummyVecEnv([make_env for _ in chunk])
        for index, task in enumerate(chunk):
            vec_env.env_method("set_task", task, indices=[index])
        context = model.explore_context(vec_env, n_steps, seed=seed + start)
        vec_env.close()
        chunks.append(context)
        scaled = context[..., model.policy.obs_dim : model.policy.obs_dim + model.policy.action_dim].numpy()
        actions.append(model.policy.unscale_action(scaled))
    reward_index = model.policy.obs_dim + model.policy.action_dim
    return Explorations(th.cat(chunks), np.concatenate(actions), reward_index)


class RewardModel(th.nn.Module):
    """A reward decoder on (s, a[, s']) and z, with z from an encoder of the context (None: z = 0)."""

    def __init__(self, encoder: ContextEncoder | None, input_dim: int, latent_dim: int, decoder_arch: list[int]):
        super().__init__()
        self.encoder = encoder
        self.latent_dim = latent_dim
        self.decoder = RewardDecoder(input_dim, latent_dim, decoder_arch, th.nn.ReLU)

    def z(self, context: th.Tensor, sample: bool) -> tuple[th.Tensor, th.Tensor]:
        """z ``[tasks, latent_dim]`` of contexts ``[tasks, transitions, context_dim]`` (a reparameterised draw
        or the posterior mean) and the KL of its posterior to the prior, summed over dimensions, per task."""
        if self.encoder is None:
            zeros = th.zeros(len(context), self.latent_dim)
            return zeros, zeros.sum(dim=-1)
        mean, variance = self.encoder.posterior(context)
        kl = kl_to_standard_normal(mean, variance).sum(dim=-1)
        return (mean + variance.sqrt() * th.randn_like(mean) if sample else mean), kl

    def predict(self, z: th.Tensor, inputs: th.Tensor) -> th.Tensor:
        """Rewards ``[tasks, transitions]`` of inputs ``[tasks, transitions, input_dim]`` under each task's z."""
        return self.decoder(inputs, z[:, None, :]).squeeze(-1)


def train_reward_model(
    reward_model: RewardModel,
    pool: Explorations,
    steps: int,
    meta_batch_size: int,
    context_size: int,
    query_size: int,
    kl_weight: float,
    learning_rate: float,
    generator: np.random.Generator,
) -> list[float]:
    """Fits the decoder (and an encoder that has trainable parameters) on the training tasks' pool: each step
    draws ``meta_batch_size`` tasks, a context and a query of each task's transitions, and minimises the
    query's reward error plus ``kl_weight`` times the posterior's KL (summed over tasks, as PEARL does).
    Returns the reward error of every step."""
    parameters = [parameter for parameter in reward_model.parameters() if parameter.requires_grad]
    optimizer = th.optim.Adam(parameters, lr=learning_rate)
    inputs, rewards = pool.inputs(), pool.rewards()
    n_tasks, n_transitions = rewards.shape
    losses = []
    for _ in range(steps):
        tasks = generator.choice(n_tasks, size=min(meta_batch_size, n_tasks), replace=False)[:, None]
        context = pool.contexts[tasks, generator.integers(n_transitions, size=(len(tasks), context_size))]
        query = generator.integers(n_transitions, size=(len(tasks), query_size))
        z, kl = reward_model.z(context, sample=True)
        error = F.mse_loss(reward_model.predict(z, inputs[tasks, query]), rewards[tasks, query])
        loss = error + kl_weight * kl.sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(error.item())
    return losses


def pooled_r_squared(truth: np.ndarray, predicted: np.ndarray) -> float:
    """1 - SSE / SST over every task's query transitions together (SST about their common mean)."""
    return float(1.0 - ((truth - predicted) ** 2).sum() / max(((truth - truth.mean()) ** 2).sum(), 1e-12))


def score(reward_model: RewardModel, contexts: Explorations, queries: Explorations) -> float:
    """R^2 of the rewards predicted on each task's query transitions, z the posterior mean of its context."""
    with th.no_grad():
        z, _ = reward_model.z(contexts.contexts, sample=False)
        predicted = reward_model.predict(z, queries.inputs()).numpy()
    return pooled_r_squared(queries.rewards().numpy(), predicted)


def matched_rewards(
    env: gym.Env, train_tasks: list, test_tasks: list, contexts: Explorations, queries: Explorations
) -> np.ndarray:
    """On each test task's query transitions, the rewards of the training task whose rewards fit its context
    best: ``[test tasks, transitions]``."""
    observed = contexts.rewards().numpy().astype(np.float64)
    candidates = np.stack(
        [
            candidate_rewards(env, train_tasks, task, EVAL_SEED + index, contexts.actions[index], observed[index])
            for index, task in enumerate(test_tasks)
        ]
    )
    matches = best_matches(observed, candidates)
    found = []
    for index, match in enumerate(matches):
        _, rewards = replay(env, train_tasks[match], TEST_QUERY_SEED + index, queries.actions[index])
        found.append(rewards)
    return np.stack(found)


def fresh_encoder(template: ContextEncoder, latent_dim: int, aggregation: str, net_arch: list[int]) -> ContextEncoder:
    """An untrained encoder of ``template``'s input (and reward scale) with the given size and aggregation."""
    encoder = ContextEncoder(
        template.context_dim, latent_dim, net_arch, reward_index=template.reward_index, aggregation=aggregation
    )
    encoder.set_reward_scale(template.reward_scale)
    return encoder


def evaluate_run(
    run_dir: pathlib.Path,
    trusted: bool,
    latent_dims: list[int] | None = None,
    aggregations: list[str] | None = None,
    steps: int = 5000,
    train_rollouts: int = 2,
    decoder_arch: tuple[int, ...] = (128, 128),
    query_size: int = 128,
    seed: int = 0,
    matched: bool = True,
) -> dict[str, Any]:
    """Every variant's reward R^2 on the test tasks' (and the training tasks' held-out) query transitions."""
    config, env, model = load_final_model(run_dir, trusted)
    train_tasks, test_tasks = list(model.train_tasks), list(model.test_tasks)
    n_steps = config.n_explore_steps
    pool_parts = [
        explore_tasks(model, config.make_env, train_tasks, n_steps, TRAIN_POOL_SEED + rollout * len(train_tasks))
        for rollout in range(train_rollouts)
    ]
    pool = Explorations(
        th.cat([part.contexts for part in pool_parts], dim=1),
        np.concatenate([part.actions for part in pool_parts], axis=1),
        pool_parts[0].reward_index,
    )
    train_query = explore_tasks(model, config.make_env, train_tasks, n_steps, TRAIN_QUERY_SEED)
    test_context = explore_tasks(model, config.make_env, test_tasks, n_steps, EVAL_SEED)
    test_query = explore_tasks(model, config.make_env, test_tasks, n_steps, TEST_QUERY_SEED)
    # The training tasks are scored from their first pool rollout: a context the networks trained on.
    train_context = pool_parts[0]

    template = model.encoder
    encoder_arch = [layer.out_features for layer in template.net if isinstance(layer, th.nn.Linear)][:-1]
    if template.head is not None:  # mean_pool: the embedding layer is the last of net
        encoder_arch = [layer.out_features for layer in template.net if isinstance(layer, th.nn.Linear)]
    input_dim = pool.inputs().shape[-1]
    frozen = copy.deepcopy(template).requires_grad_(False)
    variants: dict[str, RewardModel] = {
        "blind": RewardModel(None, input_dim, 1, list(decoder_arch)),
        "pearl": RewardModel(frozen, input_dim, template.latent_dim, list(decoder_arch)),
    }
    for latent_dim in latent_dims or [template.latent_dim]:
        for aggregation in aggregations or [template.aggregation]:
            encoder = fresh_encoder(template, latent_dim, aggregation, encoder_arch)
            variants[f"supervised_{aggregation}_latent{latent_dim}"] = RewardModel(
                encoder, input_dim, latent_dim, list(decoder_arch)
            )
    results: dict[str, Any] = {}
    for name, reward_model in variants.items():
        th.manual_seed(seed)
        losses = train_reward_model(
            reward_model,
            pool,
            steps,
            model.meta_batch_size,
            model.context_batch_size,
            query_size,
            model.kl_lambda,
            model.learning_rate if isinstance(model.learning_rate, float) else 3e-4,
            np.random.default_rng(seed),
        )
        results[name] = {
            "test_r_squared": score(reward_model, test_context, test_query),
            "train_r_squared": score(reward_model, train_context, train_query),
            "final_train_error": float(np.mean(losses[-100:])),
        }
    if matched:
        found = matched_rewards(env, train_tasks, test_tasks, test_context, test_query)
        results["matched"] = {"test_r_squared": pooled_r_squared(test_query.rewards().numpy(), found)}
    floor = results["blind"]["test_r_squared"]
    for entry in results.values():
        entry["test_share"] = (entry["test_r_squared"] - floor) / max(1.0 - floor, 1e-12)
    env.close()
    return {
        **run_header(config, "product"),
        "n_train_tasks": len(train_tasks),
        "n_test_tasks": len(test_tasks),
        "n_explore_steps": n_steps,
        "train_rollouts": train_rollouts,
        "steps": steps,
        "decoder_arch": list(decoder_arch),
        "kl_weight": model.kl_lambda,
        "variants": results,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="JSON file to write")
    parser.add_argument("--trusted", action="store_true", help="load the run's own zips (unpickles them)")
    parser.add_argument("--latent-dims", type=int, nargs="+", help="supervised encoders' latent sizes (run's)")
    parser.add_argument("--aggregations", nargs="+", choices=CONTEXT_AGGREGATIONS, help="and their aggregation")
    parser.add_argument("--steps", type=int, default=5000, help="gradient steps per variant")
    parser.add_argument("--train-rollouts", type=int, default=2, help="explorations per training task")
    parser.add_argument("--seed", type=int, default=0, help="the networks' initialisation and batches")
    parser.add_argument("--no-matched", action="store_true", help="skip the reward lookup (replays)")
    args = parser.parse_args()
    if args.steps < 1 or args.train_rollouts < 1:
        parser.error("--steps and --train-rollouts must be >= 1")
    results = {
        str(run_dir): evaluate_run(
            run_dir,
            args.trusted,
            args.latent_dims,
            args.aggregations,
            args.steps,
            args.train_rollouts,
            seed=args.seed,
            matched=not args.no_matched,
        )
        for run_dir in args.run_dirs
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print("| run | variant | test R^2 | share of blind -> perfect | training tasks' R^2 |")
    print("|---|---|---|---|---|")
    for run_dir, result in results.items():
        for name, entry in result["variants"].items():
            train = f"{entry['train_r_squared']:.3f}" if "train_r_squared" in entry else ""
            print(f"| {run_dir} | {name} | {entry['test_r_squared']:.3f} | {entry['test_share']:.0%} | {train} |")


if __name__ == "__main__":
    main()
