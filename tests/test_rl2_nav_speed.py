"""rl2_nav_speed: the speed recorder's per-episode lists (the split of the tasks is per_task_returns' split_means)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers SocialRL/*)
from research.experiments.rl2_nav_speed import SpeedRecorder


def test_the_recorder_keeps_each_episodes_commanded_speed_in_metres_per_second():
    recorder = SpeedRecorder(gym.make("SocialRL/SocialNavigation-v0"))
    top_speed = float(recorder.unwrapped.max_velocities[1])
    recorder.reset(seed=0)
    recorder.step(np.array([0.3, 0.5], dtype=np.float32))
    recorder.step(np.array([0.0, -2.0], dtype=np.float32))  # clipped to -1, as the env clips it
    recorder.reset(seed=1)
    recorder.step(np.zeros(2, dtype=np.float32))
    assert recorder.episodes == [[pytest.approx(0.5 * top_speed), pytest.approx(top_speed)], [0.0]]
