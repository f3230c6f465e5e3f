"""Steps per second of every registered ``SocialRL/*`` env under random actions, in one process.

    python benchmarks/env_speed.py [--steps 20000] [--pysocialforce]

Each env is built with ``gym.make`` (so the default TimeLimit, OrderEnforcing and PassiveEnvChecker wrappers
are included) and reset whenever an episode ends. The random actions are drawn up front: one
``action_space.sample()`` costs a few microseconds, a sizeable share of a racer step, and we want the env's
cost, not the sampler's. ``--pysocialforce`` also times the ``pysocialforce`` package's simulator on the
same crowd (5 humans plus the robot, 4 walls) for the comparison recorded in docs/environments.md.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import tempfile
import time

import gymnasium as gym
import numpy as np

import envs


@contextlib.contextmanager
def _working_directory(path: str):
    previous = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(previous)


def env_steps_per_second(env_id: str, n_steps: int, seed: int = 0) -> float:
    """Random-action steps per second of ``gym.make(env_id)``, resets included."""
    env = gym.make(env_id)
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(n_steps, *env.action_space.shape))
    actions = actions.astype(env.action_space.dtype)
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def pysocialforce_steps_per_second(n_steps: int, seed: int = 0) -> dict[str, float]:
    """Steps per second of ``pysocialforce.Simulator`` (its default forces, dt = 0.1 s) and of our model."""
    with tempfile.TemporaryDirectory() as scratch, _working_directory(scratch):
        import pysocialforce  # imported here: it writes file.log to the working directory

        logging.getLogger("root").setLevel(logging.WARNING)  # it sets its logger to DEBUG
        config = os.path.join(scratch, "config.toml")
        with open(config, "w") as handle:
            handle.write("[scene]\nenable_group = false\nstep_width = 0.1\n")
        env = envs.SocialNavigationEnv()
        env.reset(seed=seed)
        velocities = np.random.default_rng(seed).normal(0.0, 0.5, size=(6, 2))
        state = np.concatenate(
            [
                np.vstack([env._human_positions, env._robot_position]),
                velocities,
                np.vstack([env._human_goals, env._goal]),
            ],
            axis=1,
        )
        walls = [[0, 15, 0, 0], [0, 15, 10, 10], [0, 0, 0, 10], [15, 15, 0, 10]]
        results = {}
        for label, obstacles in (("pysocialforce, no walls", None), ("pysocialforce, 4 walls", walls)):
            simulator = pysocialforce.Simulator(state.copy(), obstacles=obstacles, config_file=config)
            simulator.step(5)  # numba compilation
            start = time.perf_counter()
            simulator.step(n_steps)
            results[label] = n_steps / (time.perf_counter() - start)
        crowd = env.crowd
        positions, velocities = env._human_positions.copy(), env._human_velocities.copy()
        robot = (env._robot_position[None], np.array([[-1.0, 0.0]]), np.array([1.0]))
        start = time.perf_counter()
        for _ in range(n_steps):
            positions, velocities = crowd.step(
                positions, velocities, env._human_goals, env._desired_speeds, *robot, env.human_radius
            )
        results["envs.social_force (humans only, 4 walls)"] = n_steps / (time.perf_counter() - start)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="steps per env (default 20000)")
    parser.add_argument("--pysocialforce", action="store_true", help="also time the pysocialforce simulator")
    args = parser.parse_args()
    print(f"{'env':44s} steps/s")
    for env_id in sorted(envs._ENVIRONMENTS):
        print(f"{env_id:44s} {env_steps_per_second(env_id, args.steps):9,.0f}")
    if args.pysocialforce:
        for label, rate in pysocialforce_steps_per_second(min(args.steps, 5_000)).items():
            print(f"{label:44s} {rate:9,.0f}")


if __name__ == "__main__":
    main()
