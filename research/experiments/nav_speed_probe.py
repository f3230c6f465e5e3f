"""Probe: does a finished multi-task SAC on social navigation drive slower where the velocity term weighs more?

Why: on velocity-dominated navigation tasks the task-told SAC (``oracle_sac``) ends below the static robot,
because it keeps driving (``research/notebook.md``). The velocity term is ``-exp(|v|) * closeness`` for the human
that faces the robot most, so standing still is its optimum, and a policy told the weights could stop where
they put most weight on it. This replays the run's final deterministic policy on every meta-test task, from
the start state of its evaluation (``reset(seed=EVAL_SEED + i)``), three ways:

- ``policy``: as trained (``model.zip``, saved at the end of training; the run's last evaluation can be up
  to ``eval_freq`` steps earlier, so its logged return is shown beside the replay, not compared);
- ``no drive``: the same policy with the linear-velocity action set to 0 (it still turns on the spot);
- ``static``: both actions 0 (the static robot).

It prints, per task, the velocity weight, the policy's mean |v| and mean signed v (m/s) and its mean
turning rate |omega| (rad/s; turning costs nothing here, so a policy may spin), the returns of
the three ways and of the run's last evaluation, and the policy's velocity-term loss against the static
robot (weighted, summed over the episode); then the correlation over tasks between the velocity weight
and the mean |v|. It writes the table with ``--out``.

It also asks the critic. Every ``PROBE_EVERY`` steps of the policy's episode it evaluates the twin critics'
minimum Q(s, (angular, v)) at the policy's angular action over a grid of linear actions, and records the
linear speed at which that Q is highest and Q(s, v = 0) - Q(s, policy's v): if the critic resolved the speed
cost, its best speed would be 0 and the difference positive on velocity-weighted tasks. The same difference
of the two critics' mean, and their disagreement |Q1 - Q2| at v = 0 and at the policy's v, say whether it is
the minimum taken at the probed state (lower where the critics disagree more) that ranks stopping below
driving. Pessimism that the minimum puts into the training target is inside both critics; this cannot
separate it.

    python -m research.experiments.nav_speed_probe RUN_DIR [RUN_DIR ...] \
        --out research/results/diagnostics/nav_speed_probe.md

Each RUN_DIR is a finished ``oracle_sac`` or ``blind_sac`` run of ``SocialRL/SocialNavigation-v0``.
"""

from __future__ import annotations

import argparse
import pathlib
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

import envs  # noqa: F401  (registers SocialRL/*)
from envs.social_navigation import COMPONENT_NAMES
from sb3_pearl_zoo.experiment import EVAL_SEED, read_config
from sb3_pearl_zoo.multitask_sac import observed_env, split_multitask, task_sets

ENV_ID = "SocialRL/SocialNavigation-v0"
VELOCITY = COMPONENT_NAMES.index("velocity")
Controller = Callable[[np.ndarray], np.ndarray]
PROBE_EVERY = 10  # steps between critic probes
LINEAR_GRID = np.linspace(-1.0, 1.0, 41, dtype=np.float32)  # linear actions of a probe (0 is on the grid)


class ProbedPolicy:
    """The SAC's deterministic policy, which probes its critic's speed preference every ``PROBE_EVERY`` calls."""

    def __init__(self, model: SAC, max_linear_velocity: float):
        self.model, self.max_linear_velocity = model, max_linear_velocity
        self.calls, self.best_speeds, self.preferences = 0, [], []
        self.mean_preferences: list[float] = []
        self.disagreements: list[tuple[float, float]] = []

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        action = self.model.predict(observation, deterministic=True)[0]
        if self.calls % PROBE_EVERY == PROBE_EVERY // 2:
            self.probe(observation, action)
        self.calls += 1
        return action

    def probe(self, observation: np.ndarray, action: np.ndarray) -> None:
        observations = torch.as_tensor(np.repeat(observation[None], len(LINEAR_GRID), axis=0))
        actions = torch.as_tensor(np.stack([np.full_like(LINEAR_GRID, action[0]), LINEAR_GRID], axis=1))
        with torch.no_grad():
            q1, q2 = (q.squeeze(-1).numpy() for q in self.model.critic(observations, actions))
        q_values = np.minimum(q1, q2)
        stop, nearest = len(LINEAR_GRID) // 2, int(np.argmin(np.abs(LINEAR_GRID - action[1])))
        self.best_speeds.append(abs(float(LINEAR_GRID[q_values.argmax()])) * self.max_linear_velocity)
        self.preferences.append(float(q_values[stop] - q_values[nearest]))
        mean_q = (q1 + q2) / 2
        self.mean_preferences.append(float(mean_q[stop] - mean_q[nearest]))
        self.disagreements.append((float(abs(q1[stop] - q2[stop])), float(abs(q1[nearest] - q2[nearest]))))

    def summary(self) -> dict[str, float]:
        """Mean critic-preferred speed (m/s), mean Q(v=0) - Q(policy v) and how often that is > 0, the same
        difference of the two critics' mean instead of their minimum, and the critics' mean |Q1 - Q2| at v = 0
        and at the policy's v. The minimum is the mean less half of |Q1 - Q2|, so where the critics disagree
        more about stopping than about driving, the minimum ranks stopping lower than either critic does."""
        preferences = np.array(self.preferences)
        disagreements = np.array(self.disagreements)
        return {
            "critic_best_speed": float(np.mean(self.best_speeds)),
            "q_stop_minus_policy": float(preferences.mean()),
            "stop_preferred": float((preferences > 0).mean()),
            "mean_q_stop_minus_policy": float(np.mean(self.mean_preferences)),
            "disagreement_stop": float(disagreements[:, 0].mean()),
            "disagreement_policy": float(disagreements[:, 1].mean()),
        }


def run_episode(env: gym.Env, controller: Controller, seed: int) -> dict[str, float]:
    """One episode from ``reset(seed=seed)``: its return, mean |v|, mean signed v (a policy that dithers about
    0 has a small one, a policy that drives has |mean v| = mean |v|), mean |angular velocity| and weighted
    velocity-term sum."""
    observation, _ = env.reset(seed=seed)
    weights = np.asarray(env.unwrapped.get_task(), dtype=float)
    total, velocity_term, speeds, turn_rates, done = 0.0, 0.0, [], [], False
    while not done:
        action = controller(observation)
        observation, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        velocity_term += weights[VELOCITY] * info["reward_components"]["velocity"]
        turn_rates.append(abs(float(np.clip(action[0], -1.0, 1.0))) * env.unwrapped.max_velocities[0])
        speeds.append(float(np.clip(action[1], -1.0, 1.0)) * env.unwrapped.max_velocities[1])
        done = terminated or truncated
    return {
        "return": total,
        "mean_speed": float(np.mean(np.abs(speeds))),
        "mean_velocity": float(np.mean(speeds)),
        "mean_turn_rate": float(np.mean(turn_rates)),
        "velocity_term": velocity_term,
    }


def probe_run(run_dir: pathlib.Path) -> list[dict[str, float]]:
    """Per test task: the velocity weight and the three variants' episodes."""
    config = read_config(run_dir)
    if config.env_id != ENV_ID or config.algo not in ("oracle_sac", "blind_sac"):
        raise SystemExit(
            f"{run_dir} is {config.algo} on {config.env_id}; the probe needs oracle_sac or blind_sac on {ENV_ID}."
        )
    _, task_set = split_multitask(dict(config.hyperparams))
    _, tests = task_sets(config.make_env, task_set)
    env = observed_env(config.make_env(), config.algo == "oracle_sac")
    model = SAC.load(run_dir / "model.zip", device="cpu")

    max_linear_velocity = float(env.unwrapped.max_velocities[1])

    def no_drive(observation: np.ndarray) -> np.ndarray:
        return model.predict(observation, deterministic=True)[0] * np.array([1.0, 0.0], dtype=np.float32)

    def static(observation: np.ndarray) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)

    with np.load(run_dir / "evaluations.npz") as data:
        logged, logged_at = data["task_returns"][-1].mean(axis=-1), int(data["timesteps"][-1])
    rows = []
    for index, task in enumerate(tests):
        env.unwrapped.set_task(task)
        policy = ProbedPolicy(model, max_linear_velocity)
        controllers = (("policy", policy), ("no drive", no_drive), ("static", static))
        episodes = {name: run_episode(env, controller, EVAL_SEED + index) for name, controller in controllers}
        episodes["critic"] = policy.summary()
        episodes["logged"] = {"return": float(logged[index]), "at": logged_at, "model_steps": config.n_timesteps}
        rows.append(
            {
                "task": index,
                "w_velocity": float(task[VELOCITY]),
                "velocity_loss": episodes["policy"]["velocity_term"] - episodes["static"]["velocity_term"],
                **{f"{name}/{key}": value for name, episode in episodes.items() for key, value in episode.items()},
            }
        )
    env.close()
    return rows


# The table's columns: header, row key, format, and whether the "mean" row averages it.
COLUMNS = (
    ("task", "task", "{:d}", False),
    ("w_velocity", "w_velocity", "{:.2f}", True),
    ("mean abs(v)", "policy/mean_speed", "{:.2f}", True),
    ("mean v", "policy/mean_velocity", "{:.2f}", False),
    ("mean abs(omega)", "policy/mean_turn_rate", "{:.1f}", True),
    ("return", "policy/return", "{:.1f}", True),
    ("no drive", "no drive/return", "{:.1f}", True),
    ("static", "static/return", "{:.1f}", True),
    ("logged", "logged/return", "{:.1f}", True),
    ("velocity loss vs static", "velocity_loss", "{:.1f}", False),
    ("critic's best abs(v)", "critic/critic_best_speed", "{:.2f}", True),
    ("Q(v=0) - Q(policy v)", "critic/q_stop_minus_policy", "{:.3f}", True),
    ("states where Q(v=0) is higher", "critic/stop_preferred", "{:.0%}", True),
    ("same, mean of the critics", "critic/mean_q_stop_minus_policy", "{:.3f}", True),
    ("abs(Q1 - Q2) at v=0", "critic/disagreement_stop", "{:.3f}", True),
    ("abs(Q1 - Q2) at policy v", "critic/disagreement_policy", "{:.3f}", True),
)


def table(run_dir: pathlib.Path, rows: list[dict[str, float]]) -> str:
    """The Markdown table of one run (tasks by decreasing velocity weight, then the means over tasks)."""
    lines = [
        f"### {run_dir}",
        "",
        f"Final model ({rows[0]['logged/model_steps']} steps) replayed; 'logged': the run's last evaluation, at "
        f"{rows[0]['logged/at']} steps.",
        "",
        "| " + " | ".join(header for header, *_ in COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    for row in sorted(rows, key=lambda row: -row["w_velocity"]):
        lines.append("| " + " | ".join(fmt.format(row[key]) for _, key, fmt, _ in COLUMNS) + " |")
    means = [
        fmt.format(float(np.mean([row[key] for row in rows]))) if averaged else ""
        for _, key, fmt, averaged in COLUMNS[1:]
    ]
    weights = np.array([row["w_velocity"] for row in rows])
    speeds = np.array([row["policy/mean_speed"] for row in rows])
    lines += [
        "| mean | " + " | ".join(means) + " |",
        "",
        f"Correlation over the {len(rows)} tasks of w_velocity and mean abs(v): "
        f"{np.corrcoef(weights, speeds)[0, 1]:.2f}.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, help="Markdown file to write")
    args = parser.parse_args()
    text = "\n".join(table(run_dir, probe_run(run_dir)) for run_dir in args.run_dirs)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
