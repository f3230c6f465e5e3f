"""Shared fixtures: tiny PEARL configurations that learn in a fraction of a second."""

from __future__ import annotations

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers SocialRL/*-v0)

TINY_NETS = {"net_arch": [16, 16], "encoder_net_arch": [16]}


def tiny_pearl_kwargs(**overrides) -> dict:
    """PEARL arguments for a point-robot run of a few hundred steps."""
    kwargs = dict(
        latent_dim=2,
        n_train_tasks=4,
        n_test_tasks=2,
        n_initial_steps=40,
        n_tasks_per_iteration=2,
        n_prior_steps=20,
        n_posterior_steps=0,
        n_extra_posterior_steps=20,
        gradient_steps=4,
        meta_batch_size=2,
        batch_size=8,
        context_batch_size=5,
        seed=0,
    )
    policy_kwargs = dict(TINY_NETS, **overrides.pop("policy_kwargs", {}))
    kwargs.update(overrides)
    kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


@pytest.fixture
def point_env() -> gym.Env:
    return gym.make("SocialRL/PointRobot-v0")
