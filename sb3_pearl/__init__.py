"""sb3-pearl: PEARL and RBF-PEARL variational meta-RL for Stable-Baselines3."""

from sb3_pearl.tasks import TaskProtocolError, check_task_protocol, derive_task_seeds

__all__ = ["TaskProtocolError", "check_task_protocol", "derive_task_seeds"]
__version__ = "0.1.0"
