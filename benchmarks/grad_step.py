"""Time a PEARL gradient step against SB3 SAC's on the same number of samples, and size the replay memory.

PEARL step: meta-batch 16 tasks x 256 transitions, context 100 per task, latent 5, RBF k = 9, 3 x 300 actor
and critics, 3 x 200 encoder. SAC step: 4096 transitions, the same 3 x 300 networks. Both run in this
process on random data, alternating, and the median of ``--repeats`` timings of ``--steps`` steps each is
reported.

    python benchmarks/grad_step.py [--steps 20] [--repeats 5] [--obs-dim 32] [--action-dim 2] [--threads N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from sb3_pearl import PEARL
from sb3_pearl.buffers import MultiTaskReplayBuffer

N_TASKS, META_BATCH, BATCH, CONTEXT, LATENT, N_RBF = 100, 16, 256, 100, 5, 9
NET_ARCH = [300, 300, 300]


class RandomTaskEnv(gym.Env):
    """A placeholder env with the task protocol and the benchmark's dimensions (never stepped here)."""

    def __init__(self, obs_dim: int, action_dim: int):
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = spaces.Box(-1, 1, (action_dim,), np.float32)
        self._task = 0

    def sample_tasks(self, n: int, seed: int) -> list[int]:
        return list(np.random.default_rng(seed).integers(0, 1_000_000, n))

    def set_task(self, task: int) -> None:
        self._task = task

    def get_task(self) -> int:
        return self._task

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


def build_pearl(env: gym.Env, steps_per_task: int) -> PEARL:
    model = PEARL(
        "RBFContextPolicy",
        env,
        latent_dim=LATENT,
        n_train_tasks=N_TASKS,
        meta_batch_size=META_BATCH,
        batch_size=BATCH,
        context_batch_size=CONTEXT,
        buffer_size=steps_per_task + 10,
        policy_kwargs={"net_arch": NET_ARCH, "n_rbf": N_RBF},
        device="cpu",
        seed=0,
    )
    model.set_logger(configure(None, []))
    buffer, rng = model.replay_buffer, np.random.default_rng(0)
    obs_dim, action_dim = buffer.obs_dim, buffer.action_dim
    for task in range(N_TASKS):
        buffer.start_encoder_round(task)
        observations = rng.standard_normal((steps_per_task + 1, obs_dim))
        actions = rng.uniform(-1, 1, (steps_per_task, action_dim))
        rewards = rng.standard_normal(steps_per_task)
        for t in range(steps_per_task):
            last = t == steps_per_task - 1
            buffer.add(task, observations[t], observations[t + 1], actions[t], rewards[t], False, last, t < 200)
    return model


def build_sac(env: gym.Env, n_transitions: int) -> SAC:
    model = SAC("MlpPolicy", env, batch_size=META_BATCH * BATCH, policy_kwargs={"net_arch": NET_ARCH}, device="cpu")
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(1)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    for _ in range(n_transitions // 1000):
        obs = rng.standard_normal((1000, 1, obs_dim)).astype(np.float32)
        model.replay_buffer.extend(
            obs,
            obs,
            rng.uniform(-1, 1, (1000, 1, action_dim)).astype(np.float32),
            rng.standard_normal((1000, 1)).astype(np.float32),
            np.zeros((1000, 1), np.float32),
            [[{}]] * 1000,
        )
    return model


def time_steps(train, steps: int) -> float:
    """Seconds per gradient step of ``train(steps)``."""
    start = time.perf_counter()
    train(steps)
    return (time.perf_counter() - start) / steps


def paper_gaze_replay_bytes() -> tuple[int, int]:
    """Replay memory of a paper-scale gaze run (100 tasks, 1.6 M transitions, 996-dim observations).

    Returns (this buffer's bytes, the bytes of a buffer that also stores next observations in full).
    """
    per_task = 1_600_000 // N_TASKS
    # One extra slot per episode end: 1000-step episodes and collection runs that stop mid-episode.
    episode_ends = per_task // 1000 + per_task // 200
    obs_space = spaces.Box(-np.inf, np.inf, (996,), np.float32)
    buffer = MultiTaskReplayBuffer(per_task + episode_ends, obs_space, spaces.Box(-1, 1, (2,)), N_TASKS, 1000)
    arrays = ("observations", "actions", "rewards", "dones", "is_transition", "encoder_slots")
    ours = sum(getattr(buffer, name).nbytes for name in arrays)
    naive = 1_600_000 * (2 * 996 + 2 + 1 + 1) * 4
    return ours, naive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20, help="gradient steps per timing")
    parser.add_argument("--repeats", type=int, default=5, help="timings per algorithm (the median is reported)")
    parser.add_argument("--obs-dim", type=int, default=32)
    parser.add_argument("--action-dim", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    args = parser.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)

    env = RandomTaskEnv(args.obs_dim, args.action_dim)
    pearl = build_pearl(env, steps_per_task=1000)
    sac = build_sac(env, n_transitions=20_000)
    pearl_train = lambda n: pearl.train(n, BATCH)  # noqa: E731
    sac_train = lambda n: sac.train(n, META_BATCH * BATCH)  # noqa: E731
    time_steps(pearl_train, 3)  # warm-up
    time_steps(sac_train, 3)
    pearl_times, sac_times = [], []
    for _ in range(args.repeats):
        pearl_times.append(time_steps(pearl_train, args.steps))
        sac_times.append(time_steps(sac_train, args.steps))
    pearl_ms, sac_ms = 1000 * statistics.median(pearl_times), 1000 * statistics.median(sac_times)

    threads = th.get_num_threads()
    print(f"torch {th.__version__}, {threads} threads, obs dim {args.obs_dim}, action dim {args.action_dim}")
    pearl_shape = f"{META_BATCH} tasks x {BATCH}, context {CONTEXT}, latent {LATENT}, RBF k={N_RBF}"
    print(f"PEARL step ({pearl_shape}): {pearl_ms:.1f} ms")
    print(f"SB3 SAC step ({META_BATCH * BATCH} samples): {sac_ms:.1f} ms")
    print(f"ratio PEARL / SAC: {pearl_ms / sac_ms:.2f} (target <= 1.0)")
    ours, naive = paper_gaze_replay_bytes()
    print(
        f"replay memory, paper-scale gaze (1.6 M transitions x 996 dims): {ours / 1e9:.2f} GB "
        f"(target < 8 GB; storing next observations separately would take {naive / 1e9:.2f} GB)"
    )


if __name__ == "__main__":
    main()
