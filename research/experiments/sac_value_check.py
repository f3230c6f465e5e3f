"""Does a multi-task SAC's critic predict the return its own policy gets, and does the policy beat the static one?

On non-linear gaze the task-blind and oracle SACs get worse on their own training tasks as they train
(training-rollout return about +366 at 44,000 steps, about -310 at the end, while the entropy coefficient
falls). Two explanations predict different things:

- **the objective is not the return.** SAC maximises the discounted (gamma 0.99, a horizon of about 100
  steps) return plus an entropy bonus; the episode is 1000 steps long. A policy can be better than the
  static head on that objective and worse on the undiscounted 1000-step return. Then the critic is
  about right (its Q matches the Monte-Carlo soft return) and the policy's discounted return beats the
  static head's;
- **the critic is wrong.** Q overestimates what the policy gets, so the actor follows values that are not
  there. Then Q is well above the Monte-Carlo return and the policy's discounted return is below the
  static head's as well.

For each finished multi-task SAC run (``--runs``: folders with ``model.zip`` and ``config.yml``) this
script replays, on the first ``--n-tasks`` tasks of the run's training (or test) task set, one stochastic
episode of the final policy (actions sampled, as in training) and one of the static head (the zero
action) from the same start state. Per policy step ``t`` it records the reward, the policy's log-probability
and the critic's ``min(Q1, Q2)`` at the action taken, and computes the Monte-Carlo returns-to-go:

- soft: ``G_t = r_t + sum_{k>=1} gamma^k (r_{t+k} - alpha log pi(a_{t+k} | s_{t+k}))``, SAC's soft Bellman
  target unrolled along the episode, i.e. the value an exact critic of this policy would give (alpha the
  run's final entropy coefficient);
- discounted: the same without the entropy terms (for the static head too).

It also reports the critics' mean disagreement ``|Q1 - Q2|`` at the actions taken (SAC's target takes the
smaller of the two, ``(Q1 + Q2) / 2 - |Q1 - Q2| / 2``).

In a truncated episode, steps whose look-ahead reaches past its end are left out of both (only ``t <
length - --lookahead``; gamma^460 is below 0.01), since SAC bootstraps at a time limit; a terminated episode
keeps every step. Per run and task set it reports the mean critic bias ``Q - G_soft`` with its standard error over
tasks, the rank correlation over tasks of mean Q with mean G_soft (whether the critic orders the tasks),
for the policy and for the static head the mean undiscounted episode return and the mean discounted
return-to-go, and the policy's return minus the static head's (mean, standard error, tasks below). Per-task
returns on the gaze families span thousands, so the standard errors decide what a mean difference says.
On non-linear gaze it also relates that difference to each task's ``movement_cost`` slope.

    python -m research.experiments.sac_value_check \\
        --runs runs/reproduction_v2/blind_sac/SocialRL-GazeControlNonLinear-v0_1 \\
               runs/reproduction_v2/oracle_sac/SocialRL-GazeControlNonLinear-v0_1 \\
        --n-tasks 80 --out research/results/diagnostics/sac_value_check_gaze_nonlinear_train.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from scipy.stats import spearmanr
from stable_baselines3 import SAC

import envs  # noqa: F401  (registers the SocialRL envs)
from research.experiments.gaze_nonlinear_outlier import ENV_ID as GAZE_NONLINEAR
from research.experiments.gaze_nonlinear_outlier import task_slopes
from sb3_pearl_zoo.config_file import read_config
from sb3_pearl_zoo.multitask_sac import MULTITASK_ALGORITHMS, observed_env, split_multitask, task_sets
from sb3_pearl_zoo.plots.runs import require_file
from sb3_pearl_zoo.run_config import EVAL_SEED

DEFAULT_LOOKAHEAD = 460
# A non-linear gaze task penalises movement much more than a typical one above this slope (the training
# tasks' median |movement_cost| is about 0.1), as in gaze_nonlinear_decline.
MOVE_PENALISING = 0.5


def returns_to_go(rewards: np.ndarray, gamma: float, entropy_bonus: np.ndarray | None = None) -> np.ndarray:
    """``G_t = r_t + sum_{k>=1} gamma^k (r_{t+k} + b_{t+k})`` for every step of one episode, with nothing
    after its last step; ``b`` is the per-step entropy bonus ``-alpha log pi`` (none: the plain discounted
    return). The bonus of step ``t`` itself is not in ``G_t``: SAC's Q(s_t, a_t) conditions on ``a_t``."""
    rewards = np.asarray(rewards, dtype=float)
    bonus = np.zeros_like(rewards) if entropy_bonus is None else np.asarray(entropy_bonus, dtype=float)
    if bonus.shape != rewards.shape:
        raise ValueError(f"the entropy bonus has shape {bonus.shape}, the rewards {rewards.shape}.")
    result = np.zeros_like(rewards)
    following = 0.0  # sum_{k>=1} gamma^(k-1) (r_{t+k} + b_{t+k}) of the step after t
    for t in range(len(rewards) - 1, -1, -1):
        result[t] = rewards[t] + gamma * following
        following = rewards[t] + bonus[t] + gamma * following
    return result


def entropy_coefficient(model: SAC) -> float:
    """The run's final alpha: ``exp(log_ent_coef)`` when it was learnt, else the fixed coefficient."""
    if getattr(model, "log_ent_coef", None) is not None:
        return float(th.exp(model.log_ent_coef.detach()).item())
    return float(model.ent_coef_tensor.item())


def policy_episode(model: SAC, env: gym.Env, seed: int) -> dict[str, np.ndarray]:
    """One episode of the SAC's stochastic policy from ``env.reset(seed=seed)``: per step the reward, the
    log-probability of the sampled action, the critic's ``min(Q1, Q2)`` of it and ``|Q1 - Q2|``, and whether
    the episode terminated (rather than being truncated). Seeds torch's global generator with ``seed``, so
    the sampled actions repeat."""
    th.manual_seed(seed)
    observation, _ = env.reset(seed=seed)
    rewards, log_probs, q_values, disagreements = [], [], [], []
    done = terminated = False
    while not done:
        obs_tensor, _ = model.policy.obs_to_tensor(observation)
        with th.no_grad():
            action, log_prob = model.actor.action_log_prob(obs_tensor)
            q1, q2 = model.critic(obs_tensor, action)
        env_action = model.policy.unscale_action(action.cpu().numpy())[0]
        observation, reward, terminated, truncated, _ = env.step(env_action)
        rewards.append(float(reward))
        log_probs.append(float(log_prob.item()))
        q_values.append(min(float(q1.item()), float(q2.item())))
        disagreements.append(abs(float(q1.item()) - float(q2.item())))
        done = terminated or truncated
    return {
        "terminated": bool(terminated),
        "rewards": np.array(rewards),
        "log_probs": np.array(log_probs),
        "q_values": np.array(q_values),
        "q_disagreements": np.array(disagreements),
    }


def static_episode(env: gym.Env, seed: int) -> tuple[np.ndarray, bool]:
    """The rewards of one episode of the zero action from ``env.reset(seed=seed)``, and whether it terminated."""
    env.reset(seed=seed)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    rewards, done, terminated = [], False, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(action)
        rewards.append(float(reward))
        done = terminated or truncated
    return np.array(rewards), bool(terminated)


def kept_steps(length: int, terminated: bool, lookahead: int) -> int:
    """How many leading steps of an episode have a complete return-to-go: all of a terminated episode (nothing
    follows its end), the first ``length - lookahead`` of a truncated one (SAC bootstraps past a time limit,
    which the replay cannot)."""
    if terminated:
        return length
    if length <= lookahead:
        raise ValueError(
            f"a truncated episode of {length} steps keeps no step whose look-ahead of {lookahead} steps stays "
            f"inside it; pass a --lookahead below {length}."
        )
    return length - lookahead


def task_row(model: SAC, env: gym.Env, seed: int, gamma: float, alpha: float, lookahead: int) -> dict[str, float]:
    """One task's policy and static-head episodes, reduced to the means over the steps kept (see the module
    docstring)."""
    episode = policy_episode(model, env, seed)
    soft = returns_to_go(episode["rewards"], gamma, entropy_bonus=-alpha * episode["log_probs"])
    plain = returns_to_go(episode["rewards"], gamma)
    static_rewards, static_terminated = static_episode(env, seed)
    static_plain = returns_to_go(static_rewards, gamma)
    kept = kept_steps(len(episode["rewards"]), episode["terminated"], lookahead)
    kept_static = kept_steps(len(static_rewards), static_terminated, lookahead)
    return {
        "return": float(episode["rewards"].sum()),
        "mean_q": float(episode["q_values"][:kept].mean()),
        "mean_q_disagreement": float(episode["q_disagreements"][:kept].mean()),
        "mean_soft_return_to_go": float(soft[:kept].mean()),
        "mean_discounted_return_to_go": float(plain[:kept].mean()),
        "static_return": float(static_rewards.sum()),
        "static_mean_discounted_return_to_go": float(static_plain[:kept_static].mean()),
        "steps_kept": kept,
    }


def run_value_check(run_dir: pathlib.Path, task_set: str, n_tasks: int, lookahead: int) -> dict[str, Any]:
    """Every task's row (``task_row``) and the run's summary over them."""
    config = read_config(run_dir)
    if config.algo not in MULTITASK_ALGORITHMS:
        raise ValueError(f"{run_dir} is a run of {config.algo}; this script reads {', '.join(MULTITASK_ALGORITHMS)}.")
    model = SAC.load(require_file(run_dir / "model.zip", "the run has not finished"), device="cpu")
    _, task_settings = split_multitask(config.hyperparams)
    train_tasks, test_tasks = task_sets(config.make_env, task_settings)
    tasks = train_tasks if task_set == "train" else test_tasks
    if not 1 <= n_tasks <= len(tasks):
        raise ValueError(f"--n-tasks must be in [1, {len(tasks)}] (the run's {task_set} tasks), got {n_tasks}.")
    env = observed_env(config.make_env(), observe_task=config.algo == "oracle_sac")
    gamma, alpha = float(model.gamma), entropy_coefficient(model)
    rows = []
    for index in range(n_tasks):
        env.unwrapped.set_task(tasks[index])
        rows.append(task_row(model, env, EVAL_SEED + index, gamma, alpha, lookahead))
    env.close()

    def mean(key: str) -> float:
        return float(np.mean([row[key] for row in rows]))

    q = np.array([row["mean_q"] for row in rows])
    soft = np.array([row["mean_soft_return_to_go"] for row in rows])
    versus_static = np.array([row["return"] - row["static_return"] for row in rows])
    summary: dict[str, Any] = {
        "algo": config.algo,
        "seed": config.seed,
        "task_set": task_set,
        "gamma": gamma,
        "alpha": alpha,
        "mean_q": float(q.mean()),
        "mean_soft_return_to_go": float(soft.mean()),
        "critic_bias": float((q - soft).mean()),
        "critic_bias_standard_error": standard_error(q - soft),
        "critic_disagreement": mean("mean_q_disagreement"),
        "spearman_q_vs_soft_return_over_tasks": float(spearmanr(q, soft).statistic) if n_tasks > 2 else None,
        "policy_return": mean("return"),
        "static_return": mean("static_return"),
        "return_minus_static": float(versus_static.mean()),
        "return_minus_static_standard_error": standard_error(versus_static),
        "tasks_below_static": int(np.sum(versus_static < 0)),
        "policy_discounted_return_to_go": mean("mean_discounted_return_to_go"),
        "static_discounted_return_to_go": mean("static_mean_discounted_return_to_go"),
        "tasks": rows,
    }
    if config.env_id == GAZE_NONLINEAR:
        slope_env = config.make_env()
        summary["movement_cost"] = movement_cost_relation(slope_env, tasks[:n_tasks], versus_static)
        slope_env.close()
    return summary


def standard_error(values: np.ndarray) -> float | None:
    """The standard error of the mean over tasks (None for a single task)."""
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else None


def movement_cost_relation(env: gym.Env, tasks: list[Any], versus_static: np.ndarray) -> dict[str, Any]:
    """Non-linear gaze: each task's ``movement_cost`` slope (``gaze_nonlinear_outlier.task_slopes``), its rank
    correlation with the policy's return minus the static head's, and that difference summed over the
    move-penalising tasks (``movement_cost`` above ``MOVE_PENALISING``) and over the others."""
    costs = np.array([task_slopes(env, task)["movement_cost"] for task in tasks])
    penalised = costs > MOVE_PENALISING
    correlation = float(spearmanr(costs, versus_static).statistic) if len(tasks) > 2 else None
    return {
        "per_task": costs.tolist(),
        "spearman_with_return_minus_static": correlation,
        "move_penalising_tasks": [int(i) for i in np.flatnonzero(penalised)],
        "return_minus_static_summed_there": float(versus_static[penalised].sum()),
        "return_minus_static_summed_elsewhere": float(versus_static[~penalised].sum()),
    }


def fmt(value: float | None, spec: str = ".1f") -> str:
    """``value`` formatted by ``spec``, or ``-`` when there is none."""
    return "-" if value is None else format(value, spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", type=pathlib.Path, required=True, help="finished multi-task SAC runs")
    parser.add_argument("--task-set", choices=("train", "test"), default="train", help="which tasks (default train)")
    parser.add_argument("--n-tasks", type=int, default=20, help="the first N tasks of the set (default 20)")
    parser.add_argument(
        "--lookahead", type=int, default=DEFAULT_LOOKAHEAD, help="steps a kept return-to-go must see (default 460)"
    )
    parser.add_argument("--out", type=pathlib.Path, help="JSON file to write")
    args = parser.parse_args()
    if args.lookahead < 0:
        parser.error(f"--lookahead must be >= 0, got {args.lookahead}")
    if args.n_tasks < 1:
        parser.error(f"--n-tasks must be >= 1, got {args.n_tasks}")
    th.set_num_threads(1)
    try:
        runs = {str(run): run_value_check(run, args.task_set, args.n_tasks, args.lookahead) for run in args.runs}
    except ValueError as error:
        parser.error(str(error))
    summary = {"lookahead": args.lookahead, "runs": runs}
    print(
        "| run | alpha | mean Q | mean soft G | Q - G (s.e.) | abs(Q1 - Q2) "
        "| Spearman(Q, G) over tasks | return: policy / static | policy - static (s.e.), tasks below "
        "| discounted G: policy / static |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run, row in summary["runs"].items():
        print(
            f"| {run} | {row['alpha']:.3f} | {row['mean_q']:.1f} | {row['mean_soft_return_to_go']:.1f} "
            f"| {row['critic_bias']:+.1f} ({fmt(row['critic_bias_standard_error'])}) "
            f"| {row['critic_disagreement']:.2f} "
            f"| {fmt(row['spearman_q_vs_soft_return_over_tasks'], '.2f')} "
            f"| {row['policy_return']:.1f} / {row['static_return']:.1f} "
            f"| {row['return_minus_static']:+.0f} ({fmt(row['return_minus_static_standard_error'], '.0f')}), "
            f"{row['tasks_below_static']} of {len(row['tasks'])} "
            f"| {row['policy_discounted_return_to_go']:.1f} / {row['static_discounted_return_to_go']:.1f} |"
        )
        if "movement_cost" in row:
            relation = row["movement_cost"]
            print(
                "    movement_cost: Spearman with policy - static "
                f"{fmt(relation['spearman_with_return_minus_static'], '.2f')}; move-penalising tasks "
                f"{relation['move_penalising_tasks']} sum {relation['return_minus_static_summed_there']:+.0f}, "
                f"the others {relation['return_minus_static_summed_elsewhere']:+.0f}"
            )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
