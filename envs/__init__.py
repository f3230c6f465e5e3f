"""Gymnasium environments of sb3-pearl; importing this package registers ``SocialRL/*-v0``, and the meta-RL
benchmark families ``PEARLMujoco/*-v0`` and ``MetaWorldML1/*`` (docs/benchmarks.md), whose simulators are optional."""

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

# The benchmark families (issue 23): id -> (entry point, horizon, kwargs). They stay out of _ENVIRONMENTS, whose ids
# tests/test_envs_common.py checks with the base install, because their simulators are extras. String entry points
# keep ``import envs`` free of MuJoCo and Meta-World: gym.make imports the module, which raises an ImportError naming
# the extra to install (pip install -e ".[mujoco]" or ".[metaworld]") when its simulator is missing.
_BENCHMARK_ENVIRONMENTS = {
    "PEARLMujoco/HalfCheetahVel-v0": ("envs.mujoco_tasks:HalfCheetahVelEnv", 200, {}),
    "PEARLMujoco/HalfCheetahDir-v0": ("envs.mujoco_tasks:HalfCheetahDirEnv", 200, {}),
    "PEARLMujoco/AntDir-v0": ("envs.mujoco_tasks:AntDirEnv", 200, {}),
    "PEARLMujoco/AntGoal-v0": ("envs.mujoco_tasks:AntGoalEnv", 200, {}),
    **{
        f"MetaWorldML1/{_name}": ("envs.metaworld_ml1:MetaWorldML1Env", 500, {"env_name": _name})
        for _name in ("reach-v3", "push-v3", "pick-place-v3")
    },
}

BENCHMARK_ENV_IDS = tuple(_BENCHMARK_ENVIRONMENTS)

for _env_id, (_entry_point, _max_episode_steps, _kwargs) in _BENCHMARK_ENVIRONMENTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_episode_steps, kwargs=_kwargs)

__all__ = [
    "BENCHMARK_ENV_IDS",
    "ENV_IDS",
    "GazeControlEnv",
    "GazeControlNonLinearEnv",
    "PointRobotEnv",
    "RacerEnv",
    "SocialNavigationEnv",
]
