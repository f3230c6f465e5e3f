"""The README's usage snippet runs as written."""

from __future__ import annotations

import pathlib
import re

import pytest
import torch as th

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def usage_snippet() -> str:
    """The first Python block of the README's Usage section."""
    usage = README.read_text().split("## Usage", 1)[1]
    return re.search(r"```python\n(.*?)```", usage, re.DOTALL).group(1)


def test_the_usage_snippet_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    th.set_num_threads(1)
    namespace: dict = {}
    exec(compile(usage_snippet(), "README.md", "exec"), namespace)
    model, returns = namespace["model"], namespace["returns"]
    assert model.num_timesteps >= 10_000 and returns.shape == (20, 1)
    assert (tmp_path / "point_rbf_pearl.zip").is_file() and (tmp_path / "logs" / "evaluations.npz").is_file()
    assert namespace["action"].shape == (2,)


def test_a_budget_the_initial_collection_uses_up_is_an_error():
    snippet = usage_snippet()
    assert "total_timesteps=10_000" in snippet
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pearl import PEARL

    model = PEARL(
        "RBFContextPolicy",
        make_vec_env("SocialRL/PointRobot-v0", n_envs=2),
        n_train_tasks=20,
        n_initial_steps=200,
        n_prior_steps=100,
        n_extra_posterior_steps=100,
    )
    with pytest.raises(
        ValueError,
        match=r"learn\(1000\) would end within the initial collection \(4000 steps.*"
        r"Ask for at least 5000 steps",
    ):
        model.learn(1000)
    assert model.num_timesteps == 0
