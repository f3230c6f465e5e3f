"""reference_policies: the task-aware choice between hand-written policies."""

from __future__ import annotations

import numpy as np
import pytest

from research.scripts.reference_policies import REFERENCE_POLICIES, TASK_AWARE_CHOICES, task_aware_choice


def test_the_task_aware_choice_takes_the_better_policy_on_each_task():
    returns = {"static": np.array([1.0, 5.0, -2.0]), "tracker": np.array([3.0, -1.0, -4.0])}
    np.testing.assert_array_equal(task_aware_choice(returns), [3.0, 5.0, -2.0])
    with pytest.raises(ValueError, match="cover different numbers of tasks"):
        task_aware_choice({"static": np.zeros(3), "tracker": np.zeros(2)})


def test_every_task_aware_choice_names_policies_of_its_env():
    for env_id, names in TASK_AWARE_CHOICES.items():
        assert set(names) <= set(REFERENCE_POLICIES[env_id][1]), env_id
