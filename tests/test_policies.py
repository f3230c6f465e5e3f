"""Policy networks: the task-factorised first layer, broadcasting over tasks, the squashed Gaussian."""

import math

import pytest
import torch as th
from torch.distributions import Normal

from sb3_pearl.pearl.policies import TaskConditionedMLP, squashed_gaussian


def test_task_conditioned_mlp_equals_an_mlp_on_the_concatenation():
    th.manual_seed(0)
    net = TaskConditionedMLP(input_dim=4, task_dim=3, net_arch=[8, 8], output_dim=2, activation_fn=th.nn.ReLU)
    x = th.randn(5, 7, 4)
    z_tilde = th.randn(5, 1, 3)
    concatenated = th.cat([x, z_tilde.expand(5, 7, 3)], dim=-1)
    expected = net.rest(net.first(concatenated))
    th.testing.assert_close(net(x, z_tilde), expected)
    # One z~ for a flat batch (predict) broadcasts the same way.
    th.testing.assert_close(net(x[0], z_tilde[0, 0]), expected[0])


def test_squashed_gaussian_log_prob_matches_change_of_variables():
    th.manual_seed(1)
    mean, log_std = th.randn(6, 2), th.randn(6, 2) * 0.3
    th.manual_seed(2)
    actions, log_prob = squashed_gaussian(mean, log_std, deterministic=False)
    th.manual_seed(2)
    pre_tanh = mean + log_std.exp() * th.randn_like(mean)
    expected = Normal(mean, log_std.exp()).log_prob(pre_tanh) - th.log(1 - th.tanh(pre_tanh) ** 2)
    th.testing.assert_close(actions, th.tanh(pre_tanh))
    th.testing.assert_close(log_prob, expected.sum(-1), rtol=1e-5, atol=1e-5)
    deterministic, _ = squashed_gaussian(mean, log_std, deterministic=True)
    th.testing.assert_close(deterministic, th.tanh(mean))
    assert math.isfinite(squashed_gaussian(th.full((1, 1), 30.0), th.zeros(1, 1), True)[1].item())


def test_task_conditioned_mlp_on_input_parts_equals_it_on_their_concatenation():
    th.manual_seed(3)
    net = TaskConditionedMLP(input_dim=5, task_dim=2, net_arch=[8], output_dim=1, activation_fn=th.nn.ReLU)
    obs, actions, z_tilde = th.randn(3, 4, 4), th.randn(3, 4, 1, requires_grad=True), th.randn(3, 1, 2)
    th.testing.assert_close(net((obs, actions), z_tilde), net(th.cat([obs, actions], dim=-1), z_tilde))
    # Only the part that needs a gradient gets one: no input gradient is formed for the observations.
    net((obs, actions), z_tilde).sum().backward()
    assert actions.grad is not None and obs.grad is None
    with pytest.raises(ValueError, match=r"\[4\] features, the first layer takes 5"):
        net((obs,), z_tilde)
