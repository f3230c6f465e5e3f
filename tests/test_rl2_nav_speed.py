"""rl2_nav_speed: the speed recorder's per-episode lists and the split of the tasks by velocity weight."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers SocialRL/*)
from research.experiments.rl2_nav_speed import SpeedRecorder, split_speeds


def test_the_recorder_keeps_each_episodes_commanded_speed_in_metres_per_second():
    recorder = SpeedRecorder(gym.make("SocialRL/SocialNavigation-v0"))
    top_speed = float(recorder.unwrapped.max_velocities[1])
    recorder.reset(seed=0)
    recorder.step(np.array([0.3, 0.5], dtype=np.float32))
    recorder.step(np.array([0.0, -2.0], dtype=np.float32))  # clipped to -1, as the env clips it
    recorder.reset(seed=1)
    recorder.step(np.zeros(2, dtype=np.float32))
    assert recorder.episodes == [[pytest.approx(0.5 * top_speed), pytest.approx(top_speed)], [0.0]]


def test_split_speeds_average_each_side_of_the_weight():
    weights, speeds = np.array([0.7, 0.1, 0.25, 0.0]), np.array([0.1, 0.5, 0.3, 0.7])
    assert split_speeds(weights, speeds, 0.25) == (pytest.approx(0.2), pytest.approx(0.6))
    with pytest.raises(SystemExit, match="every task on one side"):
        split_speeds(weights, speeds, 0.9)
