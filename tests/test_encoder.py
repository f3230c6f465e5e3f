"""The context encoder's Gaussian maths against closed forms and torch.distributions."""

import pytest
import torch as th
from torch.distributions import Normal, kl_divergence

from sb3_pearl.pearl.encoder import VARIANCE_FLOOR, ContextEncoder, kl_to_standard_normal, product_of_gaussians


def test_product_of_two_gaussians_matches_closed_form():
    mu1, var1, mu2, var2 = 1.0, 0.5, -2.0, 2.0
    means = th.tensor([[[mu1], [mu2]]])
    variances = th.tensor([[[var1], [var2]]])
    mean, variance = product_of_gaussians(means, variances)
    expected_variance = var1 * var2 / (var1 + var2)
    expected_mean = (mu1 * var2 + mu2 * var1) / (var1 + var2)
    assert mean.shape == variance.shape == (1, 1)
    assert variance.item() == pytest.approx(expected_variance)
    assert mean.item() == pytest.approx(expected_mean)


def test_product_of_identical_factors_divides_variance():
    means = th.full((3, 10, 4), 0.7)
    variances = th.full((3, 10, 4), 2.0)
    mean, variance = product_of_gaussians(means, variances)
    th.testing.assert_close(mean, th.full((3, 4), 0.7))
    th.testing.assert_close(variance, th.full((3, 4), 0.2))


def test_kl_matches_torch_distributions():
    th.manual_seed(0)
    mean = th.randn(5, 3)
    variance = th.rand(5, 3) + 0.1
    expected = kl_divergence(Normal(mean, variance.sqrt()), Normal(th.zeros(5, 3), th.ones(5, 3)))
    th.testing.assert_close(kl_to_standard_normal(mean, variance), expected)


def test_encoder_shapes_and_variance_floor():
    encoder = ContextEncoder(context_dim=7, latent_dim=3, net_arch=[8])
    context = th.randn(4, 6, 7)
    means, variances = encoder.factors(context)
    assert means.shape == variances.shape == (4, 6, 3)
    assert (variances >= VARIANCE_FLOOR).all()
    mean, variance = encoder.posterior(context)
    assert mean.shape == variance.shape == (4, 3)


def test_encoder_rejects_wrong_context_width():
    encoder = ContextEncoder(context_dim=7, latent_dim=3, net_arch=[8])
    with pytest.raises(ValueError, match="7"):
        encoder.factors(th.randn(2, 5, 6))
