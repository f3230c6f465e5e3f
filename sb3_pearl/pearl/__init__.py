"""PEARL / RBF-PEARL: the algorithm and its policies."""

from sb3_pearl.pearl.pearl import PEARL
from sb3_pearl.pearl.policies import ContextPolicy, RBFContextPolicy

__all__ = ["PEARL", "ContextPolicy", "RBFContextPolicy"]
