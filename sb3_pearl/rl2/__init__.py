"""RL2: a GRU policy trained with PPO over trials of several episodes on one task (sb3-contrib's RecurrentPPO)."""

from sb3_pearl.rl2.policies import GRUActorCriticPolicy, GRUWithLSTMInterface
from sb3_pearl.rl2.rl2 import RL2, evaluate_rl2
from sb3_pearl.rl2.trial import RL2TrialWrapper

__all__ = ["RL2", "GRUActorCriticPolicy", "GRUWithLSTMInterface", "RL2TrialWrapper", "evaluate_rl2"]
