"""Latent transforms z -> z~ applied before the actor and each critic.

- ``identity``: vanilla PEARL, the networks see z itself.
- ``mlp``: Linear(d, k d) + ReLU, the paper's parameter-matched "PEARL" baseline.
- ``rbf``: the paper's RBF layer; every latent dimension j is lifted to k Gaussian units
  ``exp(-delta_jm (z_j - c_jm)^2)``. Centres start evenly spread over ``rbf_range``; delta starts from
  the spacing h so that two neighbouring units both give 0.5 half-way between their centres:
  ``exp(-delta (h / 2)^2) = 0.5``, i.e. ``delta = 4 ln 2 / h^2``. Centres and scales are trainable
  (RBF-PEARL) or fixed (RBF-PEARL-fp).
"""

from __future__ import annotations

import math

import torch as th
from torch import nn

LATENT_TRANSFORMS = ("identity", "mlp", "rbf")
DEFAULT_TRANSFORM_UNITS = 9  # k, the paper's RBF units per latent dimension
DEFAULT_N_RBF = DEFAULT_TRANSFORM_UNITS  # the old name
DEFAULT_RBF_RANGE = (-3.0, 3.0)


def rbf_scale_from_spacing(spacing: float) -> float:
    """The RBF scale delta for which neighbours ``spacing`` apart both give 0.5 half-way between them."""
    if spacing <= 0:
        raise ValueError(f"The RBF spacing must be > 0, got {spacing}.")
    return 4.0 * math.log(2.0) / spacing**2


class IdentityTransform(nn.Module):
    """z~ = z (vanilla PEARL)."""

    def __init__(self, latent_dim: int):
        super().__init__()
        self.out_dim = latent_dim

    def forward(self, z: th.Tensor) -> th.Tensor:
        return z


class MLPTransform(nn.Module):
    """z~ = ReLU(W z + b) with k d outputs: the parameter-matched PEARL baseline."""

    def __init__(self, latent_dim: int, n_units: int = DEFAULT_N_RBF):
        super().__init__()
        self.out_dim = latent_dim * n_units
        self.net = nn.Sequential(nn.Linear(latent_dim, self.out_dim), nn.ReLU())

    def forward(self, z: th.Tensor) -> th.Tensor:
        return self.net(z)


class RBFTransform(nn.Module):
    """The paper's RBF layer: k Gaussian units per latent dimension, flattened dimension-major.

    The scale delta is stored as its logarithm so that gradient steps keep it positive.

    :param latent_dim: size d of z.
    :param n_rbf: units k per latent dimension.
    :param rbf_range: interval over which the initial centres are spread evenly; it should cover the
        task representations (the prior N(0, 1) and the learned posterior means).
    :param trainable: learn centres and scales (RBF-PEARL) or keep them fixed (RBF-PEARL-fp).
    """

    def __init__(
        self,
        latent_dim: int,
        n_rbf: int = DEFAULT_N_RBF,
        rbf_range: tuple[float, float] = DEFAULT_RBF_RANGE,
        trainable: bool = True,
    ):
        super().__init__()
        if n_rbf < 1:
            raise ValueError(f"n_rbf must be >= 1, got {n_rbf}.")
        low, high = (float(bound) for bound in rbf_range)
        if not low < high:
            raise ValueError(f"rbf_range must be an interval (low, high) with low < high, got {rbf_range}.")
        if n_rbf == 1:
            centres_1d, spacing = th.tensor([(low + high) / 2]), high - low
        else:
            centres_1d, spacing = th.linspace(low, high, n_rbf), (high - low) / (n_rbf - 1)
        centres = centres_1d.repeat(latent_dim, 1)
        log_scales = th.full((latent_dim, n_rbf), math.log(rbf_scale_from_spacing(spacing)))
        self.centres = nn.Parameter(centres, requires_grad=trainable)
        self.log_scales = nn.Parameter(log_scales, requires_grad=trainable)
        self.out_dim = latent_dim * n_rbf

    @property
    def scales(self) -> th.Tensor:
        """delta, shape ``[latent_dim, n_rbf]``."""
        return self.log_scales.exp()

    def forward(self, z: th.Tensor) -> th.Tensor:
        activations = th.exp(-self.scales * (z.unsqueeze(-1) - self.centres).pow(2))
        return activations.flatten(start_dim=-2)


def make_latent_transform(
    name: str,
    latent_dim: int,
    units: int = DEFAULT_TRANSFORM_UNITS,
    rbf_range: tuple[float, float] = DEFAULT_RBF_RANGE,
    rbf_trainable: bool = True,
) -> nn.Module:
    """Build the transform called ``name`` (one of :data:`LATENT_TRANSFORMS`) with ``units`` outputs per
    latent dimension (the RBF units k, or the MLP's k d outputs; the identity has one)."""
    if units < 1:
        raise ValueError(f"units must be >= 1, got {units}.")
    if name == "identity":
        return IdentityTransform(latent_dim)
    if name == "mlp":
        return MLPTransform(latent_dim, units)
    if name == "rbf":
        return RBFTransform(latent_dim, units, rbf_range, rbf_trainable)
    raise ValueError(f"Unknown latent_transform {name!r}; allowed: {', '.join(LATENT_TRANSFORMS)}.")
