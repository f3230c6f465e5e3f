"""sb3-pearl: PEARL and RBF-PEARL variational meta-RL for Stable-Baselines3."""

from sb3_pearl.buffers import MultiTaskReplayBuffer
from sb3_pearl.callbacks import IterationCallback, MetaEvalCallback
from sb3_pearl.evaluation import evaluate_meta
from sb3_pearl.pearl import PEARL, ContextPolicy, RBFContextPolicy
from sb3_pearl.tasks import TaskProtocolError, check_task_protocol, derive_task_seeds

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
