"""Probe: can plain SB3 SAC learn social navigation on ONE fixed task, and what breaks it?

Why: on ``SocialRL/SocialNavigation-v0`` the task-told SAC (``--algo oracle_sac``, 250k steps, train_freq 5,
learning_starts 50k) gets worse as it learns (meta-test 10.6 -> -239) and PEARL learns to stand still. This
script removes the multi-task part: one SB3 ``SAC`` (3 x 128 nets, batch 256, one torch thread) on a fixed
task set with ``env.unwrapped.set_task(weights)``, to separate "SAC cannot learn this env at all" (an env or
observation problem) from "the reward scale / update ratio / budget of our config is the problem".

Variants (``--variant``, see ``VARIANTS``):

- ``goal_utd1``: task ``[1, 0, 0, 0, 0]`` (goal only), train_freq 1, gradient_steps 1 (1 update per step).
- ``goal_utd02``: the same with train_freq 5 (our config's 1 update per 5 steps).
- ``mixed_utd1``: the meta-test set's first task (``sample_tasks(20, derive_task_seeds(0)[1])[0]``).
- ``mixed_clip``: the same with the env kwarg ``clip_social=True``.
- ``mixed_scale01``: the same with the training reward times 0.1 (evaluation returns are unscaled).
- ``goal_obsnorm`` / ``goal_obsnorm_utd02`` / ``mixed_obsnorm``: headings as (cos, sin), positions,
  velocities and the goal divided by their bounds (``NormalisedNavObservation``); ``mixed_obsnorm_clip`` and
  ``mixed_obsnorm_scale01`` add ``clip_social=True`` or the 0.1 reward scale to it.

Every ``--eval-freq`` steps (and at step 0) the deterministic policy runs ``--eval-episodes`` episodes with
``reset(seed=EVAL_SEED + i)`` on an unscaled env of the same task; we record the returns, goals reached, the
mean per-episode sum of each raw reward component and the mean robot speed, plus SAC's ``ent_coef``, critic
loss and the training episode returns. The scripted policies of ``research/scripts/reference_policies.py`` (static
robot, goal seeker with avoidance at 1 m/s, and the same seeker at full speed) run on the same eval
episodes as references. One JSON per variant goes to ``research/results/diagnostics/nav_probe/<variant>.json``.

    python -m research.experiments.nav_sac_probe --variant goal_utd1 --steps 50000 --eval-freq 5000

Run it from the repository root as a module: it imports the scripted policies from ``research.scripts``.

The committed results ran that command for the variants whose JSON is there, one at a time (about 10
minutes each at 1 update per step on a shared 2-core machine; learning_starts 5000, batch 256, lr 3e-4,
gamma 0.99, buffer = all steps, seed 0; see ``--help``). Each JSON holds the command that made it; the
committed ones name the script by its path before the move to ``research/`` (``experiments/nav_sac_probe.py``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

import envs  # noqa: F401  (registers SocialRL/*)
from envs.social_navigation import COMPONENT_NAMES, HUMAN_FEATURES
from research.scripts.reference_policies import social_goal_seeker, still_policy
from sb3_pearl.common.tasks import derive_task_seeds

ENV_ID = "SocialRL/SocialNavigation-v0"
EVAL_SEED = 1000
# research/results/diagnostics/nav_probe, wherever the command runs from.
OUT_DIR = Path(__file__).resolve().parents[1] / "results" / "diagnostics" / "nav_probe"
GOAL_TASK = [1.0, 0.0, 0.0, 0.0, 0.0]

# name -> task ("goal" or "test0"), train_freq, env kwargs, training reward scale, normalised observation
VARIANTS: dict[str, dict[str, Any]] = {
    "goal_utd1": {"task": "goal", "train_freq": 1},
    "goal_utd02": {"task": "goal", "train_freq": 5},
    "goal_obsnorm": {"task": "goal", "train_freq": 1, "obs_norm": True},
    "goal_obsnorm_utd02": {"task": "goal", "train_freq": 5, "obs_norm": True},
    "mixed_utd1": {"task": "test0", "train_freq": 1},
    "mixed_utd02": {"task": "test0", "train_freq": 5},
    "mixed_clip": {"task": "test0", "train_freq": 1, "env_kwargs": {"clip_social": True}},
    "mixed_scale01": {"task": "test0", "train_freq": 1, "reward_scale": 0.1},
    "mixed_obsnorm": {"task": "test0", "train_freq": 1, "obs_norm": True},
    "mixed_obsnorm_clip": {"task": "test0", "train_freq": 1, "obs_norm": True, "env_kwargs": {"clip_social": True}},
    "mixed_obsnorm_scale01": {"task": "test0", "train_freq": 1, "obs_norm": True, "reward_scale": 0.1},
}


class NormalisedNavObservation(gym.ObservationWrapper):
    """Headings as (cos, sin); positions, velocities and the goal divided by their bounds (to about [-1, 1])."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        nav = env.unwrapped
        self.n_humans = nav.n_humans
        high = nav.observation_space.high.astype(np.float64)
        self._scale = np.where(high > 0, high, 1.0)
        self._heading_index = [HUMAN_FEATURES * i + 4 for i in range(self.n_humans)] + [
            HUMAN_FEATURES * self.n_humans + 2
        ]
        size = nav.observation_space.shape[0] + len(self._heading_index)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        scaled = observation.astype(np.float64) / self._scale
        headings = observation[self._heading_index].astype(np.float64)
        scaled[self._heading_index] = np.cos(headings)
        return np.concatenate([scaled, np.sin(headings)]).astype(np.float32)


def probe_task(name: str) -> np.ndarray:
    """The fixed task of a variant: goal only, or the meta-test set's first task (task_seed 0)."""
    if name == "goal":
        return np.array(GOAL_TASK)
    tasks = gym.make(ENV_ID).unwrapped.sample_tasks(20, seed=derive_task_seeds(0)[1])
    return np.asarray(tasks[0], dtype=np.float64)


def make_env(task: np.ndarray, env_kwargs: dict[str, Any], obs_norm: bool, reward_scale: float = 1.0) -> gym.Env:
    env = gym.make(ENV_ID, **env_kwargs)
    env.unwrapped.set_task(task)
    if obs_norm:
        env = NormalisedNavObservation(env)
    if reward_scale != 1.0:
        env = gym.wrappers.TransformReward(env, lambda r: reward_scale * r)
    return env


def run_episodes(env: gym.Env, act, episodes: int) -> dict[str, Any]:
    """``episodes`` episodes with reset(seed=EVAL_SEED + i); returns, goals, mean component sums, speed."""
    rng = np.random.default_rng(0)
    returns, goals, speeds, mean_x, final_positions = [], [], [], [], []
    nav = env.unwrapped
    clipped_steps = 0  # steps whose raw observation lies outside the observation bounds (the env clips it)
    sums = dict.fromkeys(COMPONENT_NAMES, 0.0)
    for index in range(episodes):
        observation, _ = env.reset(seed=EVAL_SEED + index)
        total, done, speed, steps, x_sum = 0.0, False, 0.0, 0, 0.0
        while not done:
            observation, reward, terminated, truncated, info = env.step(act(env, observation, rng))
            total += float(reward)
            for name, value in info["reward_components"].items():
                sums[name] += float(value) / episodes
            speed += abs(float(env.unwrapped._robot_velocity[0]))
            x_sum += float(env.unwrapped._robot_position[0])
            raw = nav._observation
            clipped_steps += bool(np.any(raw < nav._observation_low) or np.any(raw > nav._observation_high))
            steps += 1
            done = terminated or truncated
        returns.append(total)
        goals.append(int(info["goals_reached"]))
        speeds.append(speed / steps)
        mean_x.append(x_sum / steps)
        final_positions.append([round(float(c), 2) for c in env.unwrapped._robot_position])
    return {
        "mean_return": float(np.mean(returns)),
        "returns": [round(r, 2) for r in returns],
        "goals_reached": goals,
        "mean_goals_reached": float(np.mean(goals)),
        "component_sums": {k: round(v, 2) for k, v in sums.items()},
        "mean_abs_speed": round(float(np.mean(speeds)), 3),
        "mean_robot_x": round(float(np.mean(mean_x)), 2),  # the goals lie in x in [0, 2]; the start is x = 14
        "final_robot_positions": final_positions,
        "clipped_observation_steps": clipped_steps,
    }


class ProbeCallback(BaseCallback):
    """Deterministic evaluations every ``eval_freq`` steps, with SAC's ent_coef and critic loss.

    After each evaluation ``on_eval(history)`` is called (the script rewrites its JSON, so a run cut short
    keeps its curve).
    """

    def __init__(self, eval_env: gym.Env, eval_freq: int, episodes: int, on_eval=None):
        super().__init__()
        self.eval_env, self.eval_freq, self.episodes = eval_env, eval_freq, episodes
        self.on_eval = on_eval
        self.history: list[dict[str, Any]] = []

    def evaluate(self) -> None:
        model = self.model

        def act(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            return model.predict(observation, deterministic=True)[0]

        record = {"timesteps": int(model.num_timesteps), **run_episodes(self.eval_env, act, self.episodes)}
        record["ent_coef"] = float(torch.exp(model.log_ent_coef.detach()).item())
        critic_loss = model.logger.name_to_value.get("train/critic_loss")
        record["critic_loss"] = None if critic_loss is None else float(critic_loss)
        buffer = [info["r"] for info in model.ep_info_buffer]
        record["train_ep_return_last10"] = float(np.mean(buffer[-10:])) if buffer else None
        record["elapsed_s"] = round(time.perf_counter() - self.start, 1)
        self.history.append(record)
        print(
            f"{record['timesteps']:7d}  eval {record['mean_return']:8.1f}  goals {record['mean_goals_reached']:4.1f}  "
            f"|v| {record['mean_abs_speed']:.2f}  train {record['train_ep_return_last10']}  "
            f"ent {record['ent_coef']:.4f}  critic {record['critic_loss']}  {record['elapsed_s']} s",
            flush=True,
        )
        if self.on_eval is not None:
            self.on_eval(self.history)

    def _on_training_start(self) -> None:
        self.start = time.perf_counter()
        self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.eval_freq == 0:
            self.evaluate()
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", choices=sorted(VARIANTS), required=True)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--learning-starts", type=int, default=5_000)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = VARIANTS[args.variant]
    task = probe_task(spec["task"])
    env_kwargs = spec.get("env_kwargs", {})
    obs_norm = spec.get("obs_norm", False)
    reward_scale = spec.get("reward_scale", 1.0)

    eval_env = make_env(task, env_kwargs, obs_norm)
    plain_env = make_env(task, env_kwargs, obs_norm=False)
    references = {
        "static robot": run_episodes(plain_env, still_policy, args.eval_episodes),
        "goal seeker with avoidance (1 m/s)": run_episodes(plain_env, social_goal_seeker(), args.eval_episodes),
        "goal seeker with avoidance (2 m/s)": run_episodes(
            plain_env, social_goal_seeker(cruise=1.0), args.eval_episodes
        ),
    }
    for name, reference in references.items():
        print(
            f"reference {name}: {reference['mean_return']:.1f}, goals {reference['mean_goals_reached']:.1f}", flush=True
        )

    model = SAC(
        "MlpPolicy",
        make_env(task, env_kwargs, obs_norm, reward_scale),
        learning_rate=3e-4,
        buffer_size=args.steps,
        learning_starts=args.learning_starts,
        batch_size=256,
        gamma=0.99,
        train_freq=spec["train_freq"],
        gradient_steps=1,
        policy_kwargs={"net_arch": [128, 128, 128]},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{args.variant}.json"
    result: dict[str, Any] = {
        "variant": args.variant,
        "command": f"python -m research.experiments.nav_sac_probe --variant {args.variant} --steps {args.steps} "
        f"--learning-starts {args.learning_starts} --eval-freq {args.eval_freq} --eval-episodes {args.eval_episodes} "
        f"--seed {args.seed}",
        "complete": False,
        "task": [round(float(w), 4) for w in task],
        "task_components": list(COMPONENT_NAMES),
        "config": {
            "steps": args.steps,
            "learning_starts": args.learning_starts,
            "train_freq": spec["train_freq"],
            "gradient_steps": 1,
            "batch_size": 256,
            "net_arch": [128, 128, 128],
            "gamma": 0.99,
            "learning_rate": 3e-4,
            "env_kwargs": env_kwargs,
            "reward_scale": reward_scale,
            "obs_norm": obs_norm,
            "seed": args.seed,
            "torch_threads": torch.get_num_threads(),
        },
        "eval_seeds": [EVAL_SEED + i for i in range(args.eval_episodes)],
        "references": references,
    }

    def write(history: list[dict[str, Any]]) -> None:
        result["final"] = history[-1]
        result["best"] = max(history, key=lambda record: record["mean_return"])
        result["history"] = history
        path.write_text(json.dumps(result, indent=1) + "\n")

    callback = ProbeCallback(eval_env, args.eval_freq, args.eval_episodes, on_eval=write)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=callback, log_interval=10**9)
    train_time = time.perf_counter() - start
    result.update(complete=True, train_time_s=round(train_time, 1), gradient_steps_total=int(model._n_updates))
    if callback.history[-1]["timesteps"] != model.num_timesteps:
        callback.evaluate()
    else:
        write(callback.history)
    print(f"wrote {path} ({train_time:.0f} s, {model._n_updates} gradient steps)")


if __name__ == "__main__":
    main()
