"""The context encoder q(z | c): one Gaussian factor per transition, multiplied into a posterior.

PEARL's inference network maps every context transition (s, a, r[, s']) independently to a diagonal
Gaussian factor N(mu_n, var_n); the posterior over the task variable z is proportional to the product
of the factors, which is again Gaussian with precision-weighted mean. Shapes are batched as
``[tasks, transitions, dim]`` so that one forward pass serves a whole meta-batch.

``aggregation="mean_pool"`` (not in PEARL; off by default) replaces the product by a permutation-invariant
set encoder in the manner of Deep Sets (Zaheer et al. 2017): every transition is embedded, the embeddings are
averaged, and a second network maps the average to the posterior's mean and variance. A product of one
Gaussian per transition can only narrow a single mode; evidence such as "this reward comes from one of
three markers" needs transitions to be read jointly, which the network after the average can do.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn
from torch.nn import functional as F

DEFAULT_ENCODER_NET_ARCH = (200, 200, 200)
VARIANCE_FLOOR = 1e-7
CONTEXT_AGGREGATIONS = ("product", "mean_pool")


def product_of_gaussians(means: th.Tensor, variances: th.Tensor, dim: int = -2) -> tuple[th.Tensor, th.Tensor]:
    """Multiply independent diagonal Gaussian factors along ``dim``.

    The product of N(mu_n, var_n) is proportional to N(mu, var) with
    ``1 / var = sum_n 1 / var_n`` and ``mu = var * sum_n mu_n / var_n``.

    :param means: factor means, e.g. ``[tasks, transitions, latent_dim]``.
    :param variances: factor variances (positive), same shape as ``means``.
    :param dim: the factor axis that is reduced.
    :return: the posterior ``(mean, variance)`` with ``dim`` removed.
    """
    precisions = 1.0 / variances.clamp_min(VARIANCE_FLOOR)
    variance = 1.0 / precisions.sum(dim=dim)
    mean = variance * (means * precisions).sum(dim=dim)
    return mean, variance


def kl_to_standard_normal(mean: th.Tensor, variance: th.Tensor) -> th.Tensor:
    """KL( N(mean, diag(variance)) || N(0, I) ), element-wise per latent dimension (not summed)."""
    return 0.5 * (variance + mean.pow(2) - 1.0 - variance.log())


class ContextEncoder(nn.Module):
    """MLP mapping each context transition to the mean and variance of its Gaussian factor (``"product"``),
    or a set encoder over the whole context (``"mean_pool"``).

    :param context_dim: size of one flattened transition (obs + action + reward [+ next obs]).
    :param latent_dim: size of the task variable z.
    :param net_arch: hidden layer sizes (the PEARL paper's 3 x 200 by default). With ``"mean_pool"`` the
        transitions pass all of them, the last being the embedding that is averaged; one more hidden layer of
        that width then maps the average to the posterior.
    :param activation_fn: hidden activation.
    :param reward_index: the reward's position in a context transition, which :meth:`set_reward_scale`
        rescales (None: no reward feature to scale).
    :param aggregation: ``"product"`` (PEARL's product of per-transition Gaussian factors) or ``"mean_pool"``
        (see the module docstring).
    """

    def __init__(
        self,
        context_dim: int,
        latent_dim: int,
        net_arch: tuple[int, ...] | list[int] = DEFAULT_ENCODER_NET_ARCH,
        activation_fn: type[nn.Module] = nn.ReLU,
        reward_index: int | None = None,
        aggregation: str = "product",
    ):
        super().__init__()
        if latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {latent_dim}.")
        if aggregation not in CONTEXT_AGGREGATIONS:
            raise ValueError(f"Unknown aggregation {aggregation!r}; allowed: {', '.join(CONTEXT_AGGREGATIONS)}.")
        net_arch = list(net_arch)
        self.head: nn.Module | None = None
        if aggregation == "product":
            # Linear, activation, ..., Linear to the factor's mean and (pre-softplus) variance.
            self.net = nn.Sequential(*create_mlp(context_dim, 2 * latent_dim, net_arch, activation_fn))
        else:
            if not net_arch:
                raise ValueError("aggregation='mean_pool' needs at least one encoder layer: the embedding.")
            width = net_arch[-1]
            self.net = nn.Sequential(*create_mlp(context_dim, width, net_arch[:-1], activation_fn), activation_fn())
            self.head = nn.Sequential(*create_mlp(width, 2 * latent_dim, [width], activation_fn))
        self.aggregation = aggregation
        self.context_dim = context_dim
        self.latent_dim = latent_dim
        self.reward_index = reward_index
        self.reward_scale = 1.0
        self.optimizer: th.optim.Optimizer

    def set_reward_scale(self, scale: float) -> None:
        """Multiply the reward feature of every context transition by ``scale`` before the network (1: raw)."""
        if scale != 1.0 and self.reward_index is None:
            raise ValueError("This encoder was built without a reward_index, so its rewards cannot be scaled.")
        self.reward_scale = float(scale)

    def _scaled(self, context: th.Tensor) -> th.Tensor:
        """``context`` checked for its width, its reward feature multiplied by the reward scale."""
        if context.shape[-1] != self.context_dim:
            raise ValueError(
                f"Context transitions have {context.shape[-1]} features, the encoder expects {self.context_dim}."
            )
        if self.reward_scale == 1.0:
            return context
        assert self.reward_index is not None
        scale = th.ones(self.context_dim, dtype=context.dtype, device=context.device)
        scale[self.reward_index] = self.reward_scale
        return context * scale

    @staticmethod
    def _gaussian(parameters: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(mean, variance)`` from a network output ``[..., 2 * latent_dim]``: mean, pre-softplus variance.
        The network may run in bf16 under autocast; the Gaussian maths is done in fp32."""
        mean, raw_variance = parameters.float().chunk(2, dim=-1)
        return mean, F.softplus(raw_variance).clamp_min(VARIANCE_FLOOR)

    def factors(self, context: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Per-transition factors ``(means, variances)``, each ``[..., transitions, latent_dim]``.

        :raises ValueError: for ``aggregation="mean_pool"``, which reads the context as a whole."""
        if self.head is not None:
            raise ValueError(
                "This encoder (aggregation='mean_pool') has no per-transition factors; their estimates (the "
                "paper's 'mean') need aggregation='product'."
            )
        return self._gaussian(self.net(self._scaled(context)))

    def posterior(self, context: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The posterior ``(mean, variance)``, each ``[..., latent_dim]``, of a context ``[..., transitions,
        context_dim]``: the product of the factors, or the set encoder's output."""
        if self.head is None:
            return product_of_gaussians(*self.factors(context))
        return self._gaussian(self.head(self.net(self._scaled(context)).mean(dim=-2)))


class RewardDecoder(nn.Module):
    """An auxiliary head that predicts a transition's reward from (s, a[, s']) and the task variable z.

    Not in PEARL or the paper: VariBAD (Zintgraf et al. 2020) trains its encoder by decoding rewards, so
    that z must carry what the reward function is. PEARL's ``reward_decoder_coef > 0`` adds this head's
    squared error, through a reparameterised z, to the encoder's loss (see :class:`sb3_pearl.PEARL`).

    :param input_dim: features of (s, a[, s']).
    :param latent_dim: size of z.
    :param net_arch: hidden layer widths.
    :param activation_fn: activation between layers.
    """

    def __init__(self, input_dim: int, latent_dim: int, net_arch: list[int], activation_fn: type[nn.Module]):
        super().__init__()
        self.net = nn.Sequential(*create_mlp(input_dim + latent_dim, 1, list(net_arch), activation_fn))

    def forward(self, transition: th.Tensor, z: th.Tensor) -> th.Tensor:
        """Predicted rewards ``[..., 1]`` for transitions ``[..., input_dim]`` and z broadcast to them."""
        return self.net(th.cat([transition, z.expand(*transition.shape[:-1], z.shape[-1])], dim=-1))
