"""sb3-pearl: PEARL and RBF-PEARL variational meta-RL for Stable-Baselines3."""

from sb3_pearl.common.callbacks import IterationCallback
from sb3_pearl.common.tasks import TaskProtocolError, check_task_protocol, derive_task_seeds
from sb3_pearl.pearl import PEARL, ContextPolicy, RBFContextPolicy
from sb3_pearl.pearl.buffers import MultiTaskReplayBuffer
from sb3_pearl.pearl.callbacks import MetaEvalCallback
from sb3_pearl.pearl.evaluation import evaluate_meta

__all__ = [
    "PEARL",
    "ContextPolicy",
    "IterationCallback",
    "MetaEvalCallback",
    "MultiTaskReplayBuffer",
    "RBFContextPolicy",
    "TaskProtocolError",
    "check_task_protocol",
    "derive_task_seeds",
    "evaluate_meta",
]
__version__ = "0.1.0"
