"""Task-conditioned SAC networks for PEARL: context encoder, latent transforms, actor and twin critics.

All networks take a task variable z whose leading dimensions broadcast against the observations', so a
meta-batch is processed as ``obs [tasks, batch, obs_dim]`` with ``z [tasks, 1, latent_dim]``: the latent
transform runs once per task and its output is broadcast over the task's samples.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from sb3_pearl.common.validation import CONTEXT_POLICY_RULES, PEARL_RULES, check_arguments
from sb3_pearl.pearl.encoder import DEFAULT_ENCODER_NET_ARCH, ContextEncoder, RewardDecoder
from sb3_pearl.pearl.latent_transforms import DEFAULT_RBF_RANGE, DEFAULT_TRANSFORM_UNITS, make_latent_transform

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
DEFAULT_NET_ARCH = (300, 300, 300)


class TaskConditionedMLP(nn.Module):
    """An MLP on ``concat(x, z~)`` whose first layer handles the task part once per task.

    Mathematically the first layer is ``Linear(input_dim + task_dim, width)`` on the concatenation (and it
    is stored as one), but it is evaluated as ``W_x x + W_z z~ + b`` with ``W_z z~`` computed on the
    un-broadcast ``z~`` (one row per task) and added by broadcasting: z~ is constant over a task's
    samples, so the per-sample matmul over its columns would repeat the same work for every sample.

    :param input_dim: per-sample features (observation, or observation and action).
    :param task_dim: features of the transformed task z~.
    :param net_arch: hidden widths (the last hidden activation is kept when ``output_dim`` is None).
    :param output_dim: width of a final linear layer, or None to return the last hidden features.
    :param activation_fn: hidden activation.
    """

    def __init__(
        self,
        input_dim: int,
        task_dim: int,
        net_arch: list[int],
        output_dim: int | None,
        activation_fn: type[nn.Module],
    ):
        super().__init__()
        self.input_dim = input_dim
        self.first = nn.Linear(input_dim + task_dim, net_arch[0])
        layers: list[nn.Module] = [activation_fn()]
        for in_width, out_width in itertools.pairwise(net_arch):
            layers += [nn.Linear(in_width, out_width), activation_fn()]
        if output_dim is not None:
            layers.append(nn.Linear(net_arch[-1], output_dim))
        self.rest = nn.Sequential(*layers)

    def forward(self, x: th.Tensor | Sequence[th.Tensor], z_tilde: th.Tensor) -> th.Tensor:
        """``x [..., input_dim]`` with ``z_tilde [..., task_dim]`` broadcastable to its leading dimensions.

        ``x`` may also be given as its parts (e.g. ``(obs, actions)``) whose widths add up to
        ``input_dim``: each part meets its own columns of the first layer, as if concatenated, so that a
        backward pass computes no input gradient for a part that needs none (the observation columns in
        SAC's actor loss, where only the actions carry a gradient), and no concatenated copy is made.
        """
        weight, bias = self.first.weight, self.first.bias
        parts = (x,) if isinstance(x, th.Tensor) else tuple(x)
        if sum(part.shape[-1] for part in parts) != self.input_dim:
            widths = [part.shape[-1] for part in parts]
            raise ValueError(f"The inputs have {widths} features, the first layer takes {self.input_dim} in all.")
        hidden = F.linear(z_tilde, weight[:, self.input_dim :])
        column = 0
        for index, part in enumerate(parts):
            width = part.shape[-1]
            # The bias joins the first per-sample matmul (one fused addmm), as in a plain Linear.
            hidden = F.linear(part, weight[:, column : column + width], bias if index == 0 else None) + hidden
            column += width
        return self.rest(hidden)


def squashed_gaussian(
    mean: th.Tensor, log_std: th.Tensor, deterministic: bool, noise: th.Tensor | None = None
) -> tuple[th.Tensor, th.Tensor]:
    """Sample tanh(u), u ~ N(mean, std), and its log-density summed over the last (action) axis.

    ``noise`` (standard normal, shaped like ``mean``) replaces the fresh draw, so that a caller can take
    each env's noise from a generator of its own; ``deterministic`` ignores it.
    The tanh correction uses ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))``, which is exact and
    stable for large |u| (no epsilon needed).
    """
    if deterministic:
        noise = th.zeros_like(mean)
    elif noise is None:
        noise = th.randn_like(mean)
    pre_tanh = mean + log_std.exp() * noise
    gaussian_log_prob = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
    correction = 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))
    return th.tanh(pre_tanh), (gaussian_log_prob - correction).sum(dim=-1)


class ContextActor(nn.Module):
    """pi(a | s, z~): a squashed diagonal Gaussian policy conditioned on the transformed task."""

    def __init__(
        self, obs_dim: int, action_dim: int, transform: nn.Module, net_arch: list[int], activation_fn: type[nn.Module]
    ):
        super().__init__()
        self.transform = transform
        self.trunk = TaskConditionedMLP(obs_dim, transform.out_dim, net_arch, None, activation_fn)
        self.mu = nn.Linear(net_arch[-1], action_dim)
        self.log_std = nn.Linear(net_arch[-1], action_dim)
        self.optimizer: th.optim.Optimizer

    def distribution_params(self, obs: th.Tensor, z: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Mean and clamped log-std of the pre-tanh Gaussian."""
        features = self.trunk(obs, self.transform(z))
        # The heads may run in bf16 under autocast; the Gaussian maths that follows is done in fp32.
        return self.mu(features).float(), self.log_std(features).float().clamp(LOG_STD_MIN, LOG_STD_MAX)

    def action_log_prob(
        self, obs: th.Tensor, z: th.Tensor, deterministic: bool = False, noise: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Actions in [-1, 1] and their log-probabilities (shape without the action axis); ``noise``: see
        :func:`squashed_gaussian`."""
        return squashed_gaussian(*self.distribution_params(obs, z), deterministic=deterministic, noise=noise)

    def forward(self, obs: th.Tensor, z: th.Tensor, deterministic: bool = False) -> th.Tensor:
        return self.action_log_prob(obs, z, deterministic)[0]


class ContextCritic(nn.Module):
    """n_critics Q(s, a, z~) networks, each with its own latent transform."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        transform: nn.Module,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        n_critics: int = 2,
    ):
        super().__init__()
        self.transforms = nn.ModuleList(copy.deepcopy(transform) for _ in range(n_critics))
        self.q_networks = nn.ModuleList(
            TaskConditionedMLP(obs_dim + action_dim, transform.out_dim, net_arch, 1, activation_fn)
            for _ in range(n_critics)
        )
        self.optimizer: th.optim.Optimizer

    def forward(self, obs: th.Tensor, actions: th.Tensor, z: th.Tensor) -> tuple[th.Tensor, ...]:
        return tuple(
            q_network((obs, actions), transform(z)).float()
            for transform, q_network in zip(self.transforms, self.q_networks, strict=True)
        )


def transform_units_of(transform_units: int, n_rbf: int | None) -> int:
    """``transform_units``, or its old name ``n_rbf`` where that is given (a ValueError if both are, and differ)."""
    if n_rbf is None:
        return transform_units
    if transform_units not in (DEFAULT_TRANSFORM_UNITS, n_rbf):
        raise ValueError(
            f"policy_kwargs: transform_units={transform_units!r} and its old name n_rbf={n_rbf!r} disagree; give one."
        )
    return n_rbf


def check_transform_arguments(
    latent_transform: str, transform_units: int, rbf_trainable: bool, rbf_range: tuple[float, float]
) -> None:
    """Refuse the arguments of one latent transform given to another, which would build without them: the
    RBF layer's ``rbf_trainable`` and ``rbf_range`` away from their defaults for ``"mlp"`` or ``"identity"``,
    and ``transform_units`` other than its default for ``"identity"`` (which has no units)."""
    unused = []
    if latent_transform != "rbf":
        if rbf_trainable is not True:
            unused.append(f"rbf_trainable={rbf_trainable!r}")
        if tuple(float(bound) for bound in rbf_range) != DEFAULT_RBF_RANGE:
            unused.append(f"rbf_range={list(rbf_range)!r}")
    if latent_transform == "identity" and transform_units != DEFAULT_TRANSFORM_UNITS:
        unused.append(f"transform_units={transform_units!r}")
    if unused:
        raise ValueError(
            f"policy_kwargs: {', '.join(unused)} would be ignored by latent_transform={latent_transform!r}; "
            "rbf_trainable and rbf_range shape the 'rbf' transform only (RBFContextPolicy), transform_units "
            "the 'rbf' and 'mlp' ones. Leave them out or choose the transform they belong to."
        )


class ContextPolicy(BasePolicy):
    """PEARL's policy: context encoder, task-conditioned actor, twin critics and their targets.

    The task variable used by :meth:`predict` is the registered buffer ``z``; PEARL sets it during
    collection and :meth:`sb3_pearl.PEARL.adapt` fixes it to the posterior of a new task, so ``predict``
    acts for that task afterwards (and ``z`` is saved with the model).

    :param observation_space: a ``Box`` observation space.
    :param action_space: a ``Box`` action space.
    :param lr_schedule: learning rate schedule of the actor, critic and encoder optimizers.
    :param latent_dim: size of z (set by the algorithm).
    :param context_dim: features of one context transition (set by the algorithm).
    :param net_arch: hidden layers of the actor and of each critic (default [300, 300, 300]).
    :param encoder_net_arch: hidden layers of the context encoder (default [200, 200, 200]).
    :param activation_fn: hidden activation of all networks.
    :param latent_transform: ``"identity"`` (vanilla PEARL), ``"mlp"`` (parameter-matched PEARL) or
        ``"rbf"`` (RBF-PEARL).
    :param transform_units: outputs k per latent dimension of the ``rbf`` transform (its Gaussian units) and
        of the ``mlp`` transform (Linear(d, k d)); default 9.
    :param rbf_trainable: train the RBF centres and scales (False: RBF-PEARL-fp).
    :param rbf_range: interval of the initial RBF centres.
    :param n_critics: number of Q networks (clipped double Q with 2).
    :param optimizer_class: optimizer of all networks.
    :param optimizer_kwargs: its extra keyword arguments (for Adam, ``fused=True`` unless given: one
        kernel per step instead of one per parameter tensor).
    :param reward_decoder_net_arch: hidden layers of the auxiliary reward decoder (``reward_decoder``,
        trained by the encoder's optimizer), or None for none; PEARL sets it when its
        ``reward_decoder_coef`` is above 0.
    :param n_rbf: the old name of ``transform_units`` (runs and saved models use it), or None.
    :param context_aggregation: how the encoder turns a context into the posterior: ``"product"`` (PEARL's
        product of per-transition Gaussian factors, the default) or ``"mean_pool"`` (a set encoder:
        averaged transition embeddings, then a network; not in PEARL, see
        :mod:`sb3_pearl.pearl.encoder`). ``"mean_pool"`` has no per-transition factors, so the paper's
        ``"mean"`` meta-test estimate does not apply to it.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        latent_dim: int,
        context_dim: int,
        net_arch: list[int] | None = None,
        encoder_net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        latent_transform: str = "identity",
        transform_units: int = DEFAULT_TRANSFORM_UNITS,
        rbf_trainable: bool = True,
        rbf_range: tuple[float, float] = DEFAULT_RBF_RANGE,
        n_critics: int = 2,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        reward_decoder_net_arch: list[int] | None = None,
        n_rbf: int | None = None,
        context_aggregation: str = "product",
    ):
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
        )
        check_arguments(
            {
                "latent_dim": latent_dim,
                "net_arch": net_arch,
                "encoder_net_arch": encoder_net_arch,
                "latent_transform": latent_transform,
                "transform_units": transform_units,
                **({} if n_rbf is None else {"n_rbf": n_rbf}),
                "rbf_trainable": rbf_trainable,
                "rbf_range": rbf_range,
                "n_critics": n_critics,
                "reward_decoder_net_arch": reward_decoder_net_arch,
                "context_aggregation": context_aggregation,
            },
            {**CONTEXT_POLICY_RULES, "latent_dim": PEARL_RULES["latent_dim"]},
            source="policy_kwargs",
        )
        transform_units = transform_units_of(transform_units, n_rbf)
        check_transform_arguments(latent_transform, transform_units, rbf_trainable, rbf_range)
        self.latent_dim = latent_dim
        self.context_dim = context_dim
        self.net_arch = list(DEFAULT_NET_ARCH if net_arch is None else net_arch)
        if not self.net_arch:
            raise ValueError("net_arch must list at least one hidden layer, e.g. [300, 300, 300].")
        self.encoder_net_arch = list(DEFAULT_ENCODER_NET_ARCH if encoder_net_arch is None else encoder_net_arch)
        self.activation_fn = activation_fn
        self.latent_transform = latent_transform
        self.transform_units = transform_units
        self.rbf_trainable = rbf_trainable
        self.rbf_range = tuple(rbf_range)
        self.n_critics = n_critics
        self.reward_decoder_net_arch = None if reward_decoder_net_arch is None else list(reward_decoder_net_arch)
        self.context_aggregation = context_aggregation
        self.obs_dim = int(np.prod(observation_space.shape))
        self.action_dim = int(np.prod(action_space.shape))
        self.register_buffer("z", th.zeros(latent_dim))
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        # One prototype, copied into every network, so that all transforms start identical.
        prototype = make_latent_transform(
            self.latent_transform, self.latent_dim, self.transform_units, self.rbf_range, self.rbf_trainable
        )
        # A context transition is (s, a, r[, s']): the reward follows the observation and the action.
        self.encoder = ContextEncoder(
            self.context_dim,
            self.latent_dim,
            self.encoder_net_arch,
            self.activation_fn,
            reward_index=self.obs_dim + self.action_dim,
            aggregation=self.context_aggregation,
        )
        self.actor = ContextActor(
            self.obs_dim, self.action_dim, copy.deepcopy(prototype), self.net_arch, self.activation_fn
        )
        self.critic = ContextCritic(
            self.obs_dim, self.action_dim, prototype, self.net_arch, self.activation_fn, self.n_critics
        )
        # The auxiliary reward decoder (PEARL's reward_decoder_coef), if any, learns with the encoder.
        self.reward_decoder = None
        if self.reward_decoder_net_arch is not None:
            transition_dim = self.context_dim - 1  # (s, a[, s']): the context without its reward
            self.reward_decoder = RewardDecoder(
                transition_dim, self.latent_dim, self.reward_decoder_net_arch, self.activation_fn
            )
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_target.requires_grad_(False)
        self.critic_target.train(False)
        learning_rate = lr_schedule(1)
        optimizer_kwargs = dict(self.optimizer_kwargs)
        if self.optimizer_class is th.optim.Adam:
            optimizer_kwargs.setdefault("fused", True)
        for network in (self.encoder, self.actor, self.critic):
            trainable = [p for p in network.parameters() if p.requires_grad]
            if network is self.encoder and self.reward_decoder is not None:
                trainable += list(self.reward_decoder.parameters())
            network.optimizer = self.optimizer_class(trainable, lr=learning_rate, **optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            latent_dim=self.latent_dim,
            context_dim=self.context_dim,
            net_arch=self.net_arch,
            encoder_net_arch=self.encoder_net_arch,
            activation_fn=self.activation_fn,
            latent_transform=self.latent_transform,
            transform_units=self.transform_units,
            rbf_trainable=self.rbf_trainable,
            rbf_range=self.rbf_range,
            n_critics=self.n_critics,
            reward_decoder_net_arch=self.reward_decoder_net_arch,
            context_aggregation=self.context_aggregation,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            lr_schedule=self._dummy_schedule,
        )
        return data

    def set_z(self, z: th.Tensor | np.ndarray) -> None:
        """Fix the task variable used by :meth:`predict`."""
        z = th.as_tensor(z, dtype=th.float32, device=self.z.device).reshape(-1)
        if z.shape[0] != self.latent_dim:
            raise ValueError(f"z must have {self.latent_dim} entries (latent_dim), got {z.shape[0]}.")
        self.z.copy_(z)

    def flatten_obs(self, obs: th.Tensor) -> th.Tensor:
        """Observations as float ``[..., obs_dim]`` tensors."""
        n_obs_axes = len(self.observation_space.shape)
        return obs.float().flatten(start_dim=obs.dim() - n_obs_axes) if n_obs_axes != 1 else obs.float()

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor)
        return self.actor(self.flatten_obs(observation), self.z, deterministic)

    def set_training_mode(self, mode: bool) -> None:
        if self.reward_decoder is not None:
            self.reward_decoder.train(mode)
        self.encoder.train(mode)
        self.actor.train(mode)
        self.critic.train(mode)
        self.training = mode


class RBFContextPolicy(ContextPolicy):
    """:class:`ContextPolicy` with the paper's RBF layer as latent transform (RBF-PEARL) by default."""

    def __init__(self, *args, latent_transform: str = "rbf", **kwargs):
        super().__init__(*args, latent_transform=latent_transform, **kwargs)
