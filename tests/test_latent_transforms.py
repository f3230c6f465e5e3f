"""Latent transforms: the RBF scale rule, output shapes, identical initialisation, bad arguments."""

import math

import pytest
import torch as th

from sb3_pearl.pearl.latent_transforms import RBFTransform, make_latent_transform, rbf_scale_from_spacing
from sb3_pearl.pearl.policies import ContextPolicy


def test_rbf_neighbours_give_one_half_midway():
    transform = RBFTransform(latent_dim=1, n_rbf=5, rbf_range=(-2.0, 2.0))
    centres = transform.centres[0]
    midpoint = (centres[1] + centres[2]) / 2
    activations = transform(midpoint.reshape(1))
    assert activations[1].item() == pytest.approx(0.5)
    assert activations[2].item() == pytest.approx(0.5)
    assert transform.scales[0, 0].item() == pytest.approx(4 * math.log(2) / 1.0**2)
    assert rbf_scale_from_spacing(0.5) == pytest.approx(4 * math.log(2) / 0.25)


def test_rbf_centres_spread_evenly_over_range():
    transform = RBFTransform(latent_dim=3, n_rbf=9, rbf_range=(-3.0, 3.0))
    th.testing.assert_close(transform.centres.detach(), th.linspace(-3, 3, 9).repeat(3, 1))
    at_centre = transform(th.zeros(3)).reshape(3, 9)
    th.testing.assert_close(at_centre[:, 4], th.ones(3))


@pytest.mark.parametrize(("name", "out_dim"), [("identity", 3), ("mlp", 27), ("rbf", 27)])
def test_transform_output_shapes(name, out_dim):
    transform = make_latent_transform(name, latent_dim=3, units=9)
    assert transform.out_dim == out_dim
    assert transform(th.randn(4, 1, 3)).shape == (4, 1, out_dim)
    assert transform(th.randn(3)).shape == (out_dim,)


def test_fixed_rbf_has_no_trainable_parameters():
    fixed = make_latent_transform("rbf", 2, rbf_trainable=False)
    trainable = make_latent_transform("rbf", 2, rbf_trainable=True)
    assert not any(p.requires_grad for p in fixed.parameters())
    assert all(p.requires_grad for p in trainable.parameters())


@pytest.mark.parametrize("name", ["mlp", "rbf"])
def test_every_network_gets_its_own_identically_initialised_transform(point_env, name):
    policy = ContextPolicy(
        point_env.observation_space,
        point_env.action_space,
        lambda _: 1e-3,
        latent_dim=2,
        context_dim=5,
        net_arch=[8],
        encoder_net_arch=[8],
        latent_transform=name,
    )
    transforms = [policy.actor.transform, *policy.critic.transforms]
    assert len({id(t) for t in transforms}) == len(transforms)
    reference = transforms[0].state_dict()
    for transform in transforms[1:]:
        for key, value in transform.state_dict().items():
            th.testing.assert_close(value, reference[key])


def test_bad_transform_arguments():
    with pytest.raises(ValueError, match="allowed: identity, mlp, rbf"):
        make_latent_transform("gaussian", 2)
    with pytest.raises(ValueError, match="units must be >= 1"):
        make_latent_transform("rbf", 2, units=0)
    with pytest.raises(ValueError, match="low < high"):
        make_latent_transform("rbf", 2, rbf_range=(1.0, -1.0))
