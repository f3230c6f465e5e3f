"""Gymnasium environments of sb3-pearl; importing this package registers ``SocialRL/*-v0``."""

from gymnasium.envs.registration import register, registry

from envs.gaze_control import GazeControlEnv, GazeControlNonLinearEnv
from envs.point_robot import PointRobotEnv
from envs.racer import RacerEnv
from envs.social_navigation import SocialNavigationEnv

_ENVIRONMENTS = {
    "SocialRL/PointRobot-v0": ("envs.point_robot:PointRobotEnv", 20),
    "SocialRL/GazeControl-v0": ("envs.gaze_control:GazeControlEnv", 1000),
    "SocialRL/GazeControlNonLinear-v0": ("envs.gaze_control:GazeControlNonLinearEnv", 1000),
    "SocialRL/SocialNavigation-v0": ("envs.social_navigation:SocialNavigationEnv", 500),
    "SocialRL/Racer-v0": ("envs.racer:RacerEnv", 200),
}

ENV_IDS = tuple(_ENVIRONMENTS)

for _env_id, (_entry_point, _max_episode_steps) in _ENVIRONMENTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_episode_steps)

__all__ = ["ENV_IDS", "GazeControlEnv", "GazeControlNonLinearEnv", "PointRobotEnv", "RacerEnv", "SocialNavigationEnv"]
