"""Can PEARL's encoder infer a held-out task from the meta-test's exploration when it is trained to, directly?

``context_information.py`` shows that the 200 exploration steps of the meta-test single out a training task
whose reward fits, and that PEARL's z keeps much less of what that lookup knows. Two explanations remain:
the encoder's form (one Gaussian factor per transition, multiplied; a few latent dimensions) cannot hold the
task, or PEARL's training signal (the critic's Bellman error through z) does not shape it to. This probe
trains on the exploration of a finished PEARL run folder, with the RL left out, and scores each variant by
how well it predicts a held-out task's rewards:

- ``blind``: a reward decoder on (s, a[, s']) alone, the floor: what the states tell without the task;
- ``oracle``: the decoder told the task's description (``encode_task``), the ceiling of what a decoder of
  this size predicts from a perfect z;
- ``pearl``: the run's own encoder, frozen, with a decoder trained on its z: how much of the reward function
  PEARL's z holds;
- ``supervised``: an encoder of the run's form (architecture, latent size, aggregation; or the sizes and
  aggregations asked for), trained from scratch with the decoder, by the reward error and a KL penalty:
  what the form can learn when the loss asks for the task;
- ``matched``: no network: the rewards of the training task whose rewards fit the context best (the reward
  lookup of ``context_information``), on the query transitions.

Data: the run's final model explores every task as in the meta-test (z from the prior, the run's exploration
length). Each training task is explored ``--train-rollouts`` times (the networks' training pool) and once
more (its held-out query); each test task from the meta-test's own start (its context: exactly what the
meta-test sees) and once from another start (its query). The last tenth of the training tasks stay out of
the pool: every network is scored on them every 500 steps, kept at its best, and stopped after ``--patience``
(10) scores without a better one (early stopping, the test tasks untouched), within ``--steps`` (40,000 by default: the
gradient steps of PEARL's encoder in a cpu-scale run). Score: R^2 of the predicted rewards on the query
transitions, pooled over tasks, z read from the whole context (the posterior mean), and the share of the gap
from ``blind`` to a perfect prediction it closes; with the nats the posterior carries (its KL to the prior).
``matched`` needs dynamics that do not depend on the task (checked, as in ``context_information``).

``--n-train-tasks N`` asks whether the map from context to task is limited by the number of training tasks:
the probe then draws N training tasks from the run's training-task seed (the env draws as many as asked) in
place of the run's own, and explores them with the run's policy as before; the test tasks stay the run's.
``pearl``'s encoder was trained on the run's tasks only, so with N tasks it reads tasks it did not train on
(the racer's sampler draws a different set for another N, none of them the run's), as on the test tasks.

The loss is the squared error of rewards divided by the training pool's standard deviation (a fraction of
the reward variance) plus ``--kl-weight`` times the KL in nats, averaged over the meta-batch's tasks. PEARL's
own weight (``kl_lambda`` 0.01 on the KL summed over the 8 tasks of a meta-batch) balances the critic's Bellman
error; against a reward error of the racer's scale it collapsed every posterior to the prior (a first version
of this probe: the supervised encoder stayed at the blind floor on the training tasks too), so the probe's
weight is its own.

    python -m research.experiments.encoder_capacity RUN_DIR [RUN_DIR ...] --out FILE [--trusted] \
        [--latent-dims 3 8] [--aggregations product mean_pool] [--steps 40000] [--kl-weight 0.01] \
        [--n-train-tasks 3600]
"""

from __future__ import annotations

import argparse
import copy
import json
import pathlib
from collections.abc import Callable, Sequence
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
from sb3_pearl.common.tasks import derive_task_seeds, draw_tasks
from sb3_pearl.pearl.encoder import CONTEXT_AGGREGATIONS, ContextEncoder, RewardDecoder, kl_to_standard_normal
from sb3_pearl_zoo.experiment import EVAL_SEED

# Start-state seeds of the probe's own explorations (the meta-test's contexts use EVAL_SEED + i), far apart
# so that no two explorations of one task share a start.
TRAIN_POOL_SEED = 100_000
TRAIN_QUERY_SEED = 200_000
TEST_QUERY_SEED = 300_000
EXPLORATION_CHUNK = 50  # tasks explored side by side
# The kinds of variant; ``blind`` is always scored: it is every share's floor.
VARIANT_KINDS = ("blind", "oracle", "pearl", "supervised", "matched")


@dataclass
class Explorations:
    """Contexts ``[tasks, transitions, context_dim]`` of one task set, what the columns are, and each task's
    description (``codes [tasks, code_dim]``: the oracle's encoding, standardised on the training tasks)."""

    contexts: th.Tensor
    actions: np.ndarray  # the env's (unscaled) actions, [tasks, transitions, action_dim]
    reward_index: int
    codes: th.Tensor

    def inputs(self) -> th.Tensor:
        """(s, a[, s']): the context without its reward column, the decoder's input."""
        return th.cat([self.contexts[..., : self.reward_index], self.contexts[..., self.reward_index + 1 :]], dim=-1)

    def rewards(self) -> th.Tensor:
        return self.contexts[..., self.reward_index]

    def subset(self, tasks: slice) -> Explorations:
        return Explorations(self.contexts[tasks], self.actions[tasks], self.reward_index, self.codes[tasks])


def explore_tasks(
    model: PEARL, make_env: Callable[[], gym.Env], tasks: list, n_steps: int, seed: int, codes: th.Tensor
) -> Explorations:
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
    return Explorations(th.cat(chunks), np.concatenate(actions), reward_index, codes)


def standardised_codes(env: gym.Env, train_tasks: list, test_tasks: list) -> tuple[th.Tensor, th.Tensor]:
    """Every task's ``encode_task``, standardised by the training tasks' mean and spread (constant entries
    kept at 0)."""
    train = np.stack([np.asarray(env.unwrapped.encode_task(task), dtype=np.float64) for task in train_tasks])
    test = np.stack([np.asarray(env.unwrapped.encode_task(task), dtype=np.float64) for task in test_tasks])
    mean, std = train.mean(axis=0), train.std(axis=0)
    std = np.where(std > 1e-8, std, 1.0)
    return (th.as_tensor((train - mean) / std, dtype=th.float32), th.as_tensor((test - mean) / std, dtype=th.float32))


class RewardModel(th.nn.Module):
    """A reward decoder on (s, a[, s']) and z, where z comes from an encoder of the context, is the task's
    own description (``told_task``: the decoder's ceiling), or is 0 (no encoder: the floor).

    The decoder's output is in units of ``reward_unit`` (the training pool's reward standard deviation, set
    by :func:`train_reward_model`), so that its error is a fraction of the reward variance whatever the
    family's reward scale."""

    def __init__(
        self,
        encoder: ContextEncoder | None,
        input_dim: int,
        latent_dim: int,
        decoder_arch: list[int],
        told_task: bool = False,
    ):
        super().__init__()
        if told_task and encoder is not None:
            raise ValueError("A reward model told the task has no encoder.")
        self.encoder = encoder
        self.told_task = told_task
        self.latent_dim = latent_dim
        self.decoder = RewardDecoder(input_dim, latent_dim, decoder_arch, th.nn.ReLU)
        self.reward_unit = 1.0

    def z(self, context: th.Tensor, codes: th.Tensor, sample: bool) -> tuple[th.Tensor, th.Tensor]:
        """z ``[tasks, latent_dim]`` for contexts ``[tasks, transitions, context_dim]`` of tasks described by
        ``codes`` (a reparameterised draw from the posterior, or its mean), and the KL of that posterior to
        the prior, summed over dimensions, per task (0 without an encoder)."""
        if self.encoder is None:
            z = codes if self.told_task else th.zeros(len(context), self.latent_dim)
            return z, th.zeros(len(context))
        mean, variance = self.encoder.posterior(context)
        kl = kl_to_standard_normal(mean, variance).sum(dim=-1)
        return (mean + variance.sqrt() * th.randn_like(mean) if sample else mean), kl

    def predict(self, z: th.Tensor, inputs: th.Tensor) -> th.Tensor:
        """Rewards ``[tasks, transitions]`` (in ``reward_unit``) of inputs ``[tasks, transitions, input_dim]``
        under each task's z."""
        return self.decoder(inputs, z[:, None, :]).squeeze(-1)


@dataclass
class TrainingRecord:
    """The reward error of every step taken, and the step whose networks were kept (the last, or the best on
    the validation tasks) with their validation R^2."""

    errors: list[float]
    kept_step: int
    validation_r_squared: float | None = None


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
    validation: tuple[Explorations, Explorations] | None = None,
    eval_every: int = 500,
    patience: int = 10,
) -> TrainingRecord:
    """Fits the decoder (and an encoder that has trainable parameters) on the training tasks' pool: each step
    draws ``meta_batch_size`` tasks, a context and a query of each task's transitions, and minimises the
    query's reward error (in the pool's reward standard deviations) plus ``kl_weight`` times the posterior's
    KL, both averaged over the tasks. With ``validation`` (contexts and queries of tasks outside the pool),
    the networks are scored every ``eval_every`` steps, the best are kept, and training stops after
    ``patience`` scores without a better one (early stopping)."""
    parameters = [parameter for parameter in reward_model.parameters() if parameter.requires_grad]
    optimizer = th.optim.Adam(parameters, lr=learning_rate)
    reward_model.reward_unit = max(float(pool.rewards().std()), 1e-8)
    inputs, rewards = pool.inputs(), pool.rewards() / reward_model.reward_unit
    n_tasks, n_transitions = rewards.shape
    record = TrainingRecord(errors=[], kept_step=steps)
    best_state = None
    since_best = 0
    for step in range(1, steps + 1):
        tasks = generator.choice(n_tasks, size=min(meta_batch_size, n_tasks), replace=False)[:, None]
        context = pool.contexts[tasks, generator.integers(n_transitions, size=(len(tasks), context_size))]
        query = generator.integers(n_transitions, size=(len(tasks), query_size))
        z, kl = reward_model.z(context, pool.codes[tasks[:, 0]], sample=True)
        error = F.mse_loss(reward_model.predict(z, inputs[tasks, query]), rewards[tasks, query])
        loss = error + kl_weight * kl.mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        record.errors.append(error.item())
        if validation is not None and (step % eval_every == 0 or step == steps):
            r_squared, _ = score(reward_model, *validation)
            if record.validation_r_squared is None or r_squared > record.validation_r_squared:
                record.validation_r_squared, record.kept_step = r_squared, step
                best_state = copy.deepcopy(reward_model.state_dict())
                since_best = 0
            else:
                since_best += 1
                if since_best >= patience:
                    break
    if best_state is not None:
        reward_model.load_state_dict(best_state)
    return record


def pooled_r_squared(truth: np.ndarray, predicted: np.ndarray) -> float:
    """1 - SSE / SST over every task's query transitions together (SST about their common mean)."""
    return float(1.0 - ((truth - predicted) ** 2).sum() / max(((truth - truth.mean()) ** 2).sum(), 1e-12))


def score(reward_model: RewardModel, contexts: Explorations, queries: Explorations) -> tuple[float, float]:
    """``(R^2, nats)``: R^2 of the rewards predicted on each task's query transitions, z the posterior mean
    of its context, and the mean KL of those posteriors to the prior."""
    with th.no_grad():
        z, kl = reward_model.z(contexts.contexts, contexts.codes, sample=False)
        predicted = reward_model.predict(z, queries.inputs()).numpy() * reward_model.reward_unit
    return pooled_r_squared(queries.rewards().numpy(), predicted), float(kl.mean())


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


def fresh_encoder(model: PEARL, latent_dim: int, aggregation: str) -> ContextEncoder:
    """An untrained encoder of ``model``'s input, layers, activation and reward scale, with the given latent
    size and aggregation."""
    template = model.encoder
    encoder = ContextEncoder(
        template.context_dim,
        latent_dim,
        model.policy.encoder_net_arch,
        model.policy.activation_fn,
        reward_index=template.reward_index,
        aggregation=aggregation,
    )
    encoder.set_reward_scale(template.reward_scale)
    return encoder


def evaluate_run(
    run_dir: pathlib.Path,
    trusted: bool,
    latent_dims: list[int] | None = None,
    aggregations: list[str] | None = None,
    steps: int = 40_000,
    train_rollouts: int = 2,
    decoder_arch: tuple[int, ...] = (128, 128),
    query_size: int = 128,
    seed: int = 0,
    kinds: Sequence[str] = VARIANT_KINDS,
    kl_weight: float = 0.01,
    learning_rate: float = 1e-3,
    patience: int = 10,
    n_train_tasks: int | None = None,
) -> dict[str, Any]:
    """Every variant's reward R^2 on the test tasks' (and the training tasks' held-out) query transitions,
    for the variants of ``kinds`` (and ``blind``); on ``n_train_tasks`` tasks drawn from the run's
    training-task seed instead of the run's own where it is given."""
    unknown = sorted(set(kinds) - set(VARIANT_KINDS))
    if unknown:
        raise ValueError(f"Unknown variant kinds {unknown}; allowed: {', '.join(VARIANT_KINDS)}.")
    if n_train_tasks is not None and n_train_tasks < 2:
        raise ValueError(f"n_train_tasks must be >= 2 (a tenth, at least one, is held out), got {n_train_tasks}.")
    config, env, model = load_final_model(run_dir, trusted)
    train_tasks, test_tasks = list(model.train_tasks), list(model.test_tasks)
    drawn = n_train_tasks is not None and n_train_tasks != len(train_tasks)
    if drawn:
        train_tasks = draw_tasks(env, n_train_tasks, derive_task_seeds(model.task_seed)[0], "train")
    train_codes, test_codes = standardised_codes(env, train_tasks, test_tasks)
    n_steps = config.n_explore_steps

    def explore(tasks: list, seed: int, codes: th.Tensor) -> Explorations:
        return explore_tasks(model, config.make_env, tasks, n_steps, seed, codes)

    rollouts = [
        explore(train_tasks, TRAIN_POOL_SEED + k * len(train_tasks), train_codes) for k in range(train_rollouts)
    ]
    everything = Explorations(
        th.cat([rollout.contexts for rollout in rollouts], dim=1),
        np.concatenate([rollout.actions for rollout in rollouts], axis=1),
        rollouts[0].reward_index,
        train_codes,
    )
    train_query = explore(train_tasks, TRAIN_QUERY_SEED, train_codes)
    test_context = explore(test_tasks, EVAL_SEED, test_codes)
    test_query = explore(test_tasks, TEST_QUERY_SEED, test_codes)
    # The last tenth of the training tasks stay out of the pool: the networks are kept at their best on them.
    n_validation = max(1, len(train_tasks) // 10)
    fit, held = slice(0, len(train_tasks) - n_validation), slice(len(train_tasks) - n_validation, None)
    pool = everything.subset(fit)
    validation = (rollouts[0].subset(held), train_query.subset(held))
    # The pool's tasks are scored from their first rollout: a context the networks trained on.
    seen = (rollouts[0].subset(fit), train_query.subset(fit))

    template = model.encoder
    input_dim = pool.inputs().shape[-1]
    variants: dict[str, RewardModel] = {"blind": RewardModel(None, input_dim, 1, list(decoder_arch))}
    if "oracle" in kinds:
        variants["oracle"] = RewardModel(None, input_dim, train_codes.shape[1], list(decoder_arch), told_task=True)
    if "pearl" in kinds:
        frozen = copy.deepcopy(template).requires_grad_(False)
        variants["pearl"] = RewardModel(frozen, input_dim, template.latent_dim, list(decoder_arch))
    supervised_sizes = (latent_dims or [template.latent_dim]) if "supervised" in kinds else []
    for latent_dim in supervised_sizes:
        for aggregation in aggregations or [template.aggregation]:
            encoder = fresh_encoder(model, latent_dim, aggregation)
            variants[f"supervised_{aggregation}_latent{latent_dim}"] = RewardModel(
                encoder, input_dim, latent_dim, list(decoder_arch)
            )
    results: dict[str, Any] = {}
    for name, reward_model in variants.items():
        th.manual_seed(seed)
        record = train_reward_model(
            reward_model,
            pool,
            steps,
            model.meta_batch_size,
            model.context_batch_size,
            query_size,
            kl_weight,
            learning_rate,
            np.random.default_rng(seed),
            validation=validation,
            patience=patience,
        )
        test_r_squared, test_nats = score(reward_model, test_context, test_query)
        train_r_squared, train_nats = score(reward_model, *seen)
        results[name] = {
            "test_r_squared": test_r_squared,
            "train_r_squared": train_r_squared,
            "validation_r_squared": record.validation_r_squared,
            "kept_step": record.kept_step,
            "test_nats": test_nats,
            "train_nats": train_nats,
        }
    if "matched" in kinds:
        found = matched_rewards(env, train_tasks, test_tasks, test_context, test_query)
        results["matched"] = {"test_r_squared": pooled_r_squared(test_query.rewards().numpy(), found)}
    floor = results["blind"]["test_r_squared"]
    for entry in results.values():
        entry["test_share"] = (entry["test_r_squared"] - floor) / max(1.0 - floor, 1e-12)
    env.close()
    return {
        **run_header(config, "product"),
        "n_train_tasks": len(train_tasks),
        "train_tasks": f"{len(train_tasks)} drawn from the run's training-task seed" if drawn else "the run's",
        "n_validation_tasks": n_validation,
        "n_test_tasks": len(test_tasks),
        "n_explore_steps": n_steps,
        "train_rollouts": train_rollouts,
        "steps": steps,
        "decoder_arch": list(decoder_arch),
        "kl_weight": kl_weight,
        "learning_rate": learning_rate,
        "patience": patience,
        "variants": results,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="JSON file to write")
    parser.add_argument("--trusted", action="store_true", help="load the run's own zips (unpickles them)")
    parser.add_argument("--latent-dims", type=int, nargs="+", help="supervised encoders' latent sizes (run's)")
    parser.add_argument("--aggregations", nargs="+", choices=CONTEXT_AGGREGATIONS, help="and their aggregation")
    parser.add_argument(
        "--steps", type=int, default=40_000, help="most gradient steps per variant (PEARL's encoder: 40,000)"
    )
    parser.add_argument("--train-rollouts", type=int, default=2, help="explorations per training task")
    parser.add_argument("--kl-weight", type=float, default=0.01, help="KL penalty per task, in nats")
    parser.add_argument("--learning-rate", type=float, default=1e-3, help="Adam's step size")
    parser.add_argument(
        "--patience", type=int, default=10, help="validation scores (every 500 steps) without a better one to stop"
    )
    parser.add_argument("--seed", type=int, default=0, help="the networks' initialisation and batches")
    parser.add_argument(
        "--variants", nargs="+", choices=VARIANT_KINDS, default=list(VARIANT_KINDS), help="what to score (all)"
    )
    parser.add_argument(
        "--n-train-tasks", type=int, help="draw this many training tasks from the run's seed (default: the run's)"
    )
    args = parser.parse_args()
    if min(args.steps, args.train_rollouts, args.patience) < 1:
        parser.error("--steps, --train-rollouts and --patience must be >= 1")
    if args.n_train_tasks is not None and args.n_train_tasks < 2:
        parser.error(f"--n-train-tasks must be >= 2, got {args.n_train_tasks}")
    results = {
        str(run_dir): evaluate_run(
            run_dir,
            args.trusted,
            args.latent_dims,
            args.aggregations,
            args.steps,
            args.train_rollouts,
            seed=args.seed,
            kinds=args.variants,
            kl_weight=args.kl_weight,
            learning_rate=args.learning_rate,
            patience=args.patience,
            n_train_tasks=args.n_train_tasks,
        )
        for run_dir in args.run_dirs
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print("| run | variant | test R^2 | share of blind -> perfect | nats (test) | training tasks' R^2 |")
    print("|---|---|---|---|---|---|")
    for run_dir, result in results.items():
        for name, entry in result["variants"].items():
            train = f"{entry['train_r_squared']:.3f}" if "train_r_squared" in entry else ""
            nats = f"{entry['test_nats']:.1f}" if "test_nats" in entry else ""
            print(
                f"| {run_dir} | {name} | {entry['test_r_squared']:.3f} | {entry['test_share']:.0%} | {nats} | {train} |"
            )


if __name__ == "__main__":
    main()
