"""Time a PEARL gradient step against SB3 SAC's on the same number of samples, and size the replay memory.

PEARL step: meta-batch 16 tasks x 256 transitions, context 100 per task, latent 5, RBF k = 9, 3 x 300 actor
and critics, 3 x 200 encoder, in fp32 and in bf16 (autocast). SB3 SAC step: 4096 transitions, the same
3 x 300 networks, fp32. All run in this process on random data, interleaved, and the median of
``--repeats`` timings of ``--steps`` steps each is reported, with the achieved GFLOP/s (matmul FLOPs of
the step over its time) against a plain matmul of the networks' dominant shape in each precision.

    python benchmarks/grad_step.py [--steps 20] [--repeats 5] [--obs-dim 32] [--action-dim 2] [--threads N]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from sb3_pearl import PEARL
from sb3_pearl.pearl.buffers import MultiTaskReplayBuffer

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


def build_pearl(env: gym.Env, steps_per_task: int, precision: str) -> PEARL:
    model = PEARL(
        "RBFContextPolicy",
        env,
        latent_dim=LATENT,
        n_train_tasks=N_TASKS,
        meta_batch_size=META_BATCH,
        batch_size=BATCH,
        context_batch_size=CONTEXT,
        buffer_size=steps_per_task + 10,
        policy_kwargs={"net_arch": NET_ARCH, "transform_units": N_RBF},
        device="cpu",
        precision=precision,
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


def mlp_macs(widths: list[int]) -> int:
    """Multiply-accumulates per sample of an MLP with the given layer widths (input first)."""
    return sum(a * b for a, b in itertools.pairwise(widths))


def step_flops(obs_dim: int, action_dim: int, pearl: bool) -> float:
    """Floating-point operations of one gradient step (matmuls only; backward = 2 x forward).

    Passes: actor on s with gradients (3x), actor on s' without (1x), two target critics (1x each), two
    critics with gradients (3x each) and two critics for the actor loss: 2x each when their weight
    gradients are skipped (PEARL), 3x when they are computed and discarded (SB3's SAC). PEARL adds the
    encoder over the context (3x) and its latent features in the first layers.
    """
    n = META_BATCH * BATCH
    latent_features = LATENT * N_RBF if pearl else 0
    actor = mlp_macs([obs_dim + latent_features, *NET_ARCH, 2 * action_dim])
    critic = mlp_macs([obs_dim + action_dim + latent_features, *NET_ARCH, 1])
    actor_loss_critic_passes = 2 if pearl else 3
    macs = n * (4 * actor + 2 * critic + 2 * 3 * critic + 2 * actor_loss_critic_passes * critic)
    if pearl:
        context_dim = obs_dim + action_dim + 1
        macs += 3 * META_BATCH * CONTEXT * mlp_macs([context_dim, 200, 200, 200, 2 * LATENT])
    return 2.0 * macs


def matmul_gflops(dtype: th.dtype, repeats: int = 20) -> float:
    """GFLOP/s of a plain [4096, 300] x [300, 300] matmul, the networks' dominant shape."""
    a = th.randn(META_BATCH * BATCH, NET_ARCH[0], dtype=dtype)
    b = th.randn(NET_ARCH[0], NET_ARCH[1], dtype=dtype)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    seconds = (time.perf_counter() - start) / repeats
    return 2 * a.shape[0] * a.shape[1] * b.shape[1] / seconds / 1e9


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
    pearl_fp32 = build_pearl(env, steps_per_task=1000, precision="fp32")
    pearl_bf16 = build_pearl(env, steps_per_task=1000, precision="bf16")
    sac = build_sac(env, n_transitions=20_000)
    runs = {
        "SB3 SAC fp32": lambda n: sac.train(n, META_BATCH * BATCH),
        "PEARL fp32": lambda n: pearl_fp32.train(n, BATCH),
        "PEARL bf16": lambda n: pearl_bf16.train(n, BATCH),
    }
    for train in runs.values():  # warm-up
        time_steps(train, 3)
    timings: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):  # interleaved, so that load changes hit every run alike
        for name, train in runs.items():
            timings[name].append(time_steps(train, args.steps))
    ms = {name: 1000 * statistics.median(values) for name, values in timings.items()}
    peak = {"fp32": matmul_gflops(th.float32), "bf16": matmul_gflops(th.bfloat16)}

    threads = th.get_num_threads()
    print(f"torch {th.__version__}, {threads} threads, obs dim {args.obs_dim}, action dim {args.action_dim}")
    print(
        f"PEARL: {META_BATCH} tasks x {BATCH}, context {CONTEXT}, latent {LATENT}, RBF k={N_RBF}; "
        f"SAC: {META_BATCH * BATCH} samples"
    )
    print(f"plain [4096, 300] x [300, 300] matmul: fp32 {peak['fp32']:.0f} GFLOP/s, bf16 {peak['bf16']:.0f} GFLOP/s")
    for name, value in ms.items():
        precision = name.split()[-1]
        gflops = step_flops(args.obs_dim, args.action_dim, pearl=name.startswith("PEARL")) / (value / 1000) / 1e9
        print(
            f"{name:13s} {value:7.1f} ms/step  {gflops:5.0f} GFLOP/s "
            f"({100 * gflops / peak[precision]:.0f}% of the {precision} matmul)"
        )
    sac_ms = ms["SB3 SAC fp32"]
    print(f"ratio PEARL fp32 / SAC fp32: {ms['PEARL fp32'] / sac_ms:.2f} (target <= 0.85)")
    print(f"ratio PEARL bf16 / SAC fp32: {ms['PEARL bf16'] / sac_ms:.2f} (target <= 0.4)")
    ours, naive = paper_gaze_replay_bytes()
    print(
        f"replay memory, paper-scale gaze (1.6 M transitions x 996 dims): {ours / 1e9:.2f} GB "
        f"(target < 8 GB; storing next observations separately would take {naive / 1e9:.2f} GB)"
    )


if __name__ == "__main__":
    main()
