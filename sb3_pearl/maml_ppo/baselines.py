"""Returns, the linear feature baseline of the original MAML, and GAE, batched over tasks.

Every function takes padded episodes: tensors shaped ``[tasks, episodes, steps, ...]`` with a ``mask`` of
shape ``[tasks, episodes, steps]`` that is 1 where a step was taken and 0 on the padding after an episode's
end. An episode's return ends at its last step: MAML optimises the finite-horizon return, and the
baseline's time features let it tell how much of the horizon is left.
"""

from __future__ import annotations

import torch as th

# Observations are clipped before they enter the features, so that one far-off state cannot dominate the fit.
FEATURE_OBS_CLIP = 10.0
# Time enters the features as t / TIME_SCALE (step index within the episode), then squared and cubed.
TIME_SCALE = 100.0


def discounted_returns(rewards: th.Tensor, mask: th.Tensor, gamma: float) -> th.Tensor:
    """Discounted rewards-to-go ``G_t = r_t + gamma G_{t+1}`` of each episode, zero on the padding.

    :param rewards: ``[tasks, episodes, steps]``.
    :param mask: ``[tasks, episodes, steps]``, 1 on real steps.
    :param gamma: discount factor.
    :return: ``[tasks, episodes, steps]``.
    """
    return generalized_advantages(rewards, th.zeros_like(rewards), mask, gamma, 1.0)


def generalized_advantages(
    rewards: th.Tensor, values: th.Tensor, mask: th.Tensor, gamma: float, gae_lambda: float
) -> th.Tensor:
    """GAE: ``A_t = sum_k (gamma lambda)^k delta_{t+k}`` with ``delta_t = r_t + gamma V_{t+1} - V_t``.

    ``V`` after an episode's last step is 0 (finite horizon). With ``gae_lambda = 1`` this is the
    discounted return minus the baseline, the estimator of the original MAML.

    :param rewards: ``[tasks, episodes, steps]``.
    :param values: baseline values ``[tasks, episodes, steps]``.
    :param mask: ``[tasks, episodes, steps]``, 1 on real steps.
    :param gamma: discount factor.
    :param gae_lambda: GAE's lambda in [0, 1].
    :return: advantages ``[tasks, episodes, steps]``, zero on the padding.
    """
    n_steps = rewards.shape[-1]
    # A step's successor exists where the next step is real (the mask is a prefix of each episode).
    next_mask = th.cat([mask[..., 1:], th.zeros_like(mask[..., :1])], dim=-1)
    next_values = th.cat([values[..., 1:], th.zeros_like(values[..., :1])], dim=-1) * next_mask
    deltas = (rewards + gamma * next_values - values) * mask
    advantages = th.zeros_like(rewards)
    running = th.zeros_like(rewards[..., 0])
    for step in reversed(range(n_steps)):
        running = deltas[..., step] + gamma * gae_lambda * next_mask[..., step] * running
        advantages[..., step] = running
    return advantages * mask


def linear_baseline_features(observations: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """The original MAML baseline's features ``(o, o^2, t, t^2, t^3, 1)`` with ``t = step / 100``.

    :param observations: ``[tasks, episodes, steps, obs_dim]`` (flat observations).
    :param mask: ``[tasks, episodes, steps]``; features are zero on the padding.
    :return: ``[tasks, episodes, steps, 2 obs_dim + 4]``.
    """
    obs = observations.clamp(-FEATURE_OBS_CLIP, FEATURE_OBS_CLIP)
    n_steps = observations.shape[-2]
    time = th.arange(n_steps, dtype=obs.dtype, device=obs.device) / TIME_SCALE
    time = time.expand(*observations.shape[:-1]).unsqueeze(-1)
    features = th.cat([obs, obs**2, time, time**2, time**3, th.ones_like(time)], dim=-1)
    return features * mask.unsqueeze(-1)


def fit_linear_baseline(
    observations: th.Tensor, returns: th.Tensor, mask: th.Tensor, reg_coeff: float = 1e-5
) -> th.Tensor:
    """Fit one linear baseline per task to its returns and return its values on the same steps.

    Regularised least squares per task, ``w = (X^T X + reg_coeff I)^{-1} X^T G`` on the task's real steps,
    solved in float64 for all tasks at once.

    :param observations: ``[tasks, episodes, steps, obs_dim]``.
    :param returns: discounted returns ``[tasks, episodes, steps]``, the regression targets.
    :param mask: ``[tasks, episodes, steps]``, 1 on real steps.
    :param reg_coeff: ridge coefficient (> 0 keeps the system solvable when features are collinear).
    :return: values ``[tasks, episodes, steps]`` in the dtype of ``returns``, zero on the padding.
    """
    features = linear_baseline_features(observations.double(), mask.double())
    features = features.reshape(features.shape[0], -1, features.shape[-1])
    targets = (returns.double() * mask.double()).flatten(1).unsqueeze(-1)
    n_features = features.shape[-1]
    identity = th.eye(n_features, dtype=th.float64, device=features.device)
    gram = features.transpose(1, 2) @ features + reg_coeff * identity
    weights = th.linalg.solve(gram, features.transpose(1, 2) @ targets)
    values = (features @ weights).squeeze(-1).reshape(returns.shape)
    return values.to(returns.dtype) * mask
