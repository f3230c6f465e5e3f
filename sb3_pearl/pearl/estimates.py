"""The meta-test z estimates PEARL offers (:meth:`sb3_pearl.PEARL.infer_z_estimates`) and the default one.

- ``"mean"``: the mean of the per-transition factors' means (the paper's formula);
- ``"product"``: the product-of-Gaussians posterior's mean, the z the networks are trained on (with the
  set encoder of ``policy_kwargs.context_aggregation: mean_pool``: its posterior's mean);
- ``"sample"``: one draw from that posterior;
- ``"online"``: oyster's protocol, z redrawn from the posterior so far after each exploration episode.
"""

from collections.abc import Iterable

POSTERIOR_ESTIMATES = ("mean", "product", "sample", "online")


def check_posterior_estimates(estimates: Iterable[str], error: type[Exception] = ValueError) -> None:
    """Raise ``error`` naming the first of ``estimates`` that is not one of :data:`POSTERIOR_ESTIMATES`."""
    for estimate in estimates:
        if estimate not in POSTERIOR_ESTIMATES:
            raise error(f"Unknown posterior {estimate!r}; allowed: {', '.join(POSTERIOR_ESTIMATES)}.")


# The meta-test z estimate by default: PEARL's posterior mean (the product of the per-transition
# factors), the z the networks are trained on; at least as good as the paper's mean of the factors' means
# on every family measured (research/results/generalisation/README.md). posterior="mean" is the paper's
# protocol.
DEFAULT_POSTERIOR = "product"
