"""Probe: does RL2 drive slower on social navigation's velocity-weighted tasks than the SACs do?

Why: in the re-run grid RL2 has social navigation's best mean, and all of its lead is on the test tasks whose
velocity weight is at least 0.25 (``research/results/reproduction_v2/nav_per_task_last5.md``). The velocity
term is ``-exp(|v|) * closeness`` for the human that faces the robot most, so standing still is its optimum;
``nav_speed_probe`` found the SACs driving on those tasks (mean |v| about 0.3 m/s at a weight of 0.71). This
replays each RL2 run's final model through the meta-test exactly as its evaluations ran it
(:func:`sb3_pearl.rl2.evaluate_rl2`, task ``i`` from ``reset(seed=EVAL_SEED + i)``, exploration then one
deterministic episode), records the linear speed it commands in the evaluation episode, and prints per test
task the velocity weight, the mean |v| (m/s) of each run and the replayed return; then, over the tasks, the
correlation (Pearson, as ``nav_speed_probe`` reports it) between the velocity weight and the runs' mean |v|,
and the mean |v| on the tasks with a velocity weight of at least ``--split`` and on the others.

    python -m research.experiments.rl2_nav_speed RUN_DIR [RUN_DIR ...] --split 0.25 \
        --out research/results/diagnostics/rl2_nav_speed.md

Each RUN_DIR is a finished ``rl2`` run of ``SocialRL/SocialNavigation-v0`` with its ``model.zip``.
"""

from __future__ import annotations

import argparse
import pathlib

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SocialRL/*)
from envs.social_navigation import COMPONENT_NAMES
from research.experiments.per_task_returns import split_means
from sb3_pearl.rl2 import RL2, evaluate_rl2
from sb3_pearl_zoo.experiment import EVAL_SEED, read_config
from sb3_pearl_zoo.run_config import RunConfig

ENV_ID = "SocialRL/SocialNavigation-v0"
VELOCITY = COMPONENT_NAMES.index("velocity")


class SpeedRecorder(gym.Wrapper):
    """Records the commanded linear speed |v| (m/s) of every step, one list per inner episode."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.episodes: list[list[float]] = []

    def reset(self, **kwargs):
        self.episodes.append([])
        return self.env.reset(**kwargs)

    def step(self, action):
        linear = float(np.clip(np.asarray(action, dtype=np.float64)[1], -1.0, 1.0))
        self.episodes[-1].append(abs(linear) * float(self.env.unwrapped.max_velocities[1]))
        return self.env.step(action)


def evaluation_speeds(run_dir: pathlib.Path, config: RunConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per test task of the run (``config``: its config): velocity weight, evaluation episode's mean |v|, return."""
    if config.env_id != ENV_ID or config.algo != "rl2":
        raise SystemExit(f"{run_dir} is a {config.algo} run on {config.env_id}; this probe reads rl2 on {ENV_ID}.")
    model = RL2.load(run_dir / "model.zip", device="cpu")
    recorder = SpeedRecorder(config.make_env())
    speeds, returns = [], []
    for index, task in enumerate(model.test_tasks):
        recorder.episodes.clear()
        task_returns, _ = evaluate_rl2(model, recorder, [task], seed=EVAL_SEED + index)
        speeds.append(float(np.mean(recorder.episodes[-1])))  # the last inner episode is the evaluation
        returns.append(float(task_returns.mean()))
    weights = np.array([np.asarray(task, dtype=float)[VELOCITY] for task in model.test_tasks])
    return weights, np.array(speeds), np.array(returns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--split", type=float, default=0.25, help="velocity weight that splits the tasks")
    parser.add_argument("--out", type=pathlib.Path, help="Markdown file to write")
    args = parser.parse_args()
    configs = [read_config(run_dir) for run_dir in args.run_dirs]
    results = [evaluation_speeds(run_dir, config) for run_dir, config in zip(args.run_dirs, configs, strict=True)]
    weights = results[0][0]
    names = [f"{config.algo} s{config.seed}" for config in configs]
    header = " | ".join(f"{name} mean abs(v) | {name} return" for name in names)
    lines = [f"| task | w_velocity | {header} |", f"|---|---|{'---|---|' * len(names)}"]
    for index in np.argsort(-weights):
        cells = " | ".join(f"{speeds[index]:.2f} | {returns[index]:.1f}" for _, speeds, returns in results)
        lines.append(f"| {index} | {weights[index]:.2f} | {cells} |")
    lines.append(f"| mean | | {' | '.join(f'{s.mean():.2f} | {r.mean():.1f}' for _, s, r in results)} |")
    mean_speeds = np.mean([speeds for _, speeds, _ in results], axis=0)
    high, low = split_means(mean_speeds, weights, args.split)
    n_high = int((weights >= args.split).sum())
    correlation = np.corrcoef(weights, mean_speeds)[0, 1]
    summary = (
        f"\nOver the runs: correlation of w_velocity and mean abs(v) {correlation:.2f}; mean abs(v) {high:.2f} m/s "
        f"on the {n_high} tasks with w_velocity >= {args.split:g}, {low:.2f} on the other {len(weights) - n_high}."
    )
    text = "\n".join(lines) + "\n" + summary
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
