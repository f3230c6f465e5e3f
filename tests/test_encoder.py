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


# -- aggregation="mean_pool": the set encoder ------------------------------------------------------------
def test_the_set_encoder_reads_a_context_regardless_of_order_and_size():
    """The average of the embeddings: permuting the transitions or repeating the whole context changes nothing."""
    th.manual_seed(0)
    encoder = ContextEncoder(context_dim=7, latent_dim=3, net_arch=[16, 8], aggregation="mean_pool")
    context = th.randn(4, 6, 7)
    mean, variance = encoder.posterior(context)
    assert mean.shape == variance.shape == (4, 3) and (variance >= VARIANCE_FLOOR).all()
    permuted = context[:, th.randperm(6)]
    th.testing.assert_close(encoder.posterior(permuted), (mean, variance))
    th.testing.assert_close(encoder.posterior(th.cat([context, context], dim=1)), (mean, variance))


def test_the_set_encoder_combines_transitions_non_linearly():
    """Unlike a product of factors, its posterior of a context is not a function of per-transition factors
    alone: the mean of two contexts' posteriors is not the posterior of their union."""
    th.manual_seed(1)
    encoder = ContextEncoder(context_dim=5, latent_dim=2, net_arch=[32, 32], aggregation="mean_pool")
    first, second = th.randn(1, 4, 5), th.randn(1, 4, 5)
    union = encoder.posterior(th.cat([first, second], dim=1))[0]
    averaged = (encoder.posterior(first)[0] + encoder.posterior(second)[0]) / 2
    assert not th.allclose(union, averaged, atol=1e-4)


def test_the_set_encoder_has_no_per_transition_factors():
    encoder = ContextEncoder(context_dim=7, latent_dim=3, net_arch=[8], aggregation="mean_pool")
    with pytest.raises(ValueError, match="no per-transition factors"):
        encoder.factors(th.randn(2, 5, 7))
    with pytest.raises(ValueError, match="7"):
        encoder.posterior(th.randn(2, 5, 6))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"aggregation": "max"}, "Unknown aggregation 'max'"),
        ({"aggregation": "mean_pool", "net_arch": []}, "at least one"),
    ],
)
def test_bad_aggregations_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ContextEncoder(context_dim=7, latent_dim=3, **{"net_arch": [8], **kwargs})


def test_the_set_encoder_scales_the_reward_feature():
    th.manual_seed(2)
    encoder = ContextEncoder(context_dim=4, latent_dim=2, net_arch=[8], reward_index=2, aggregation="mean_pool")
    context = th.randn(1, 3, 4)
    scaled = context.clone()
    scaled[..., 2] *= 0.5
    expected = encoder.posterior(scaled)
    encoder.set_reward_scale(0.5)
    th.testing.assert_close(encoder.posterior(context), expected)
