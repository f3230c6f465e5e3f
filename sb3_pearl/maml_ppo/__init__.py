"""MAML-PPO: the on-policy meta-RL baseline (MAML with a PPO outer objective and a linear baseline)."""

from sb3_pearl.maml_ppo.baselines import (
    discounted_returns,
    fit_linear_baseline,
    generalized_advantages,
    linear_baseline_features,
)
from sb3_pearl.maml_ppo.episodes import EpisodeBatch
from sb3_pearl.maml_ppo.evaluation import MAMLEvalCallback, evaluate_maml
from sb3_pearl.maml_ppo.maml_ppo import MAMLPPO

__all__ = [
    "MAMLPPO",
    "EpisodeBatch",
    "MAMLEvalCallback",
    "discounted_returns",
    "evaluate_maml",
    "fit_linear_baseline",
    "generalized_advantages",
    "linear_baseline_features",
]
