"""Gymnasium environments of sb3-pearl; importing this package registers ``SocialRL/*-v0``."""

from gymnasium.envs.registration import register, registry

from envs.point_robot import PointRobotEnv

_ENVIRONMENTS = {
    "SocialRL/PointRobot-v0": ("envs.point_robot:PointRobotEnv", 20),
}

for _env_id, (_entry_point, _max_episode_steps) in _ENVIRONMENTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_episode_steps)

__all__ = ["PointRobotEnv"]
