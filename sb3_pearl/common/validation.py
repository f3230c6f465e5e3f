"""Checking constructor arguments: types and ranges, with the key, the bad value and what is allowed.

One rule per argument (:func:`integer`, :func:`number`, :func:`boolean`, :func:`one_of`, ...); a table of
rules per algorithm (:data:`PEARL_RULES`, :data:`SAC_RULES`, ...). The algorithms' constructors call
:func:`check_arguments` on their own arguments, and train.py calls it on every resolved hyperparameter
before a run folder exists, so that ``latent_dim: 3.0``, ``gamma: 1.5`` or ``learning_rate: abc`` is an
error that names the key instead of a traceback from deep inside torch, or NaN weights an hour later.
An argument without a rule of its own is checked against the type of its default.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from gymnasium import spaces

from sb3_pearl.pearl.encoder import CONTEXT_AGGREGATIONS

Rule = Callable[[Any], str | None]  # None if the value is allowed, else what is allowed


def integer(minimum: int | None = None, maximum: int | None = None) -> Rule:
    """An int (not a bool, not a float such as 3.0) within ``[minimum, maximum]``."""
    bounds = " and ".join(part for part in (_at_least(minimum), _at_most(maximum)) if part)

    def rule(value: Any) -> str | None:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
        return None if ok else f"an integer{' ' + bounds if bounds else ''}"

    return rule


def number(
    minimum: float | None = None, maximum: float | None = None, above: float | None = None, below: float | None = None
) -> Rule:
    """A finite real number (an int or a float, not a bool) within the given bounds (``above``/``below``
    exclude the bound itself)."""
    parts = [_at_least(minimum), _at_most(maximum)]
    parts += [f"> {above}" if above is not None else "", f"< {below}" if below is not None else ""]
    bounds = " and ".join(part for part in parts if part)

    def rule(value: Any) -> str | None:
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
        ok = ok and (above is None or value > above) and (below is None or value < below)
        return None if ok else f"a finite number{' ' + bounds if bounds else ''}"

    return rule


def boolean(value: Any) -> str | None:
    """true or false."""
    return None if isinstance(value, bool) else "true or false"


def one_of(*allowed: Any) -> Rule:
    """One of the listed values."""

    def rule(value: Any) -> str | None:
        return (
            None
            if any(value == option and type(value) is type(option) for option in allowed)
            else ("one of " + ", ".join(map(repr, allowed)))
        )

    return rule


def either(*rules: Rule) -> Rule:
    """A value that one of ``rules`` allows."""

    def rule(value: Any) -> str | None:
        failures = [found for found in (each(value) for each in rules) if found is not None]
        return None if len(failures) < len(rules) else " or ".join(failures)

    return rule


def optional(inner: Rule) -> Rule:
    """None (null in YAML) or a value ``inner`` allows."""
    return either(one_of(None), inner)


def integer_list(minimum: int = 1) -> Rule:
    """A list of integers >= ``minimum`` (layer widths)."""
    item = integer(minimum)

    def rule(value: Any) -> str | None:
        ok = isinstance(value, (list, tuple)) and all(item(entry) is None for entry in value)
        return None if ok else f"a list of integers >= {minimum}"

    return rule


def interval(value: Any) -> str | None:
    """Two finite numbers, the first below the second."""
    finite = number()
    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(finite(entry) is None for entry in value)
    return None if ok and value[0] < value[1] else "two finite numbers [low, high] with low < high"


def learning_rate(value: Any) -> str | None:
    """A finite number > 0, or a schedule (a callable of the remaining progress)."""
    return None if callable(value) else number(above=0)(value) and "a finite number > 0 or a schedule"


def entropy_coefficient(value: Any) -> str | None:
    """A finite number >= 0, ``"auto"`` or ``"auto_<initial value > 0>"``."""
    if isinstance(value, str) and value.startswith("auto"):
        initial = value[len("auto_") :] if value.startswith("auto_") else None
        if value == "auto" or (initial is not None and _positive_float(initial)):
            return None
    elif number(minimum=0)(value) is None:
        return None
    return "a finite number >= 0, 'auto' or 'auto_<initial value > 0>' (e.g. 'auto_0.1')"


def target_entropy(value: Any) -> str | None:
    """``"auto"`` or a finite number."""
    return None if value == "auto" or number()(value) is None else "'auto' or a finite number"


def train_frequency(value: Any) -> str | None:
    """An integer >= 1, or ``[n, "step" | "episode"]``."""
    if integer(1)(value) is None:
        return None
    pair = isinstance(value, (list, tuple)) and len(value) == 2
    if pair and integer(1)(value[0]) is None and value[1] in ("step", "episode"):
        return None
    return "an integer >= 1 or [n, 'step' | 'episode']"


def _positive_float(text: str) -> bool:
    try:
        return math.isfinite(float(text)) and float(text) > 0
    except ValueError:
        return False


def _at_least(bound: float | None) -> str:
    return f">= {bound}" if bound is not None else ""


def _at_most(bound: float | None) -> str:
    return f"<= {bound}" if bound is not None else ""


def rule_from_default(default: Any) -> Rule | None:
    """The rule an argument without a rule of its own gets from its default's type (None: no check)."""
    if isinstance(default, bool):
        return boolean
    if isinstance(default, numbers.Integral):
        return integer()
    if isinstance(default, numbers.Real):
        return number()
    return None


def argument_error(name: str, value: Any, rules: Mapping[str, Rule], defaults: Mapping[str, Any] = {}) -> str | None:
    """What is wrong with ``name = value`` (None if it is allowed)."""
    rule = rules.get(name) or rule_from_default(defaults.get(name))
    allowed = None if rule is None else rule(value)
    return None if allowed is None else f"{name} must be {allowed}, got {value!r}"


def check_arguments(
    values: Mapping[str, Any],
    rules: Mapping[str, Rule],
    defaults: Mapping[str, Any] = {},
    source: str = "",
    skip: Sequence[str] = (),
) -> None:
    """Raise ``ValueError`` listing every argument of ``values`` that its rule (or its default's type)
    refuses; ``source`` says whose arguments they are."""
    problems = [
        problem
        for name, value in values.items()
        if name not in skip and (problem := argument_error(name, value, rules, defaults)) is not None
    ]
    if problems:
        raise ValueError(f"{source + ': ' if source else ''}{'; '.join(problems)}.")


def check_value(name: str, value: Any, rule: Rule, error: type[Exception] = ValueError, note: str = "") -> None:
    """Raise ``error`` ("<name> must be <what the rule allows><note>, got <value>.") unless ``rule`` allows
    ``value``: the one check of a single argument outside the argument tables."""
    allowed = rule(value)
    if allowed is not None:
        raise error(f"{name} must be {allowed}{note}, got {value!r}.")


PROBABILITY = number(minimum=0, maximum=1)
SIZE = integer(1)
COUNT = integer(0)

# Arguments every SB3 algorithm of this package shares.
COMMON_RULES: dict[str, Rule] = {
    "learning_rate": learning_rate,
    "gamma": PROBABILITY,
    "verbose": integer(0),
    "stats_window_size": SIZE,
}

# The task sets of every meta-learner and baseline.
TASK_SET_RULES: dict[str, Rule] = {
    "n_train_tasks": SIZE,
    "n_test_tasks": SIZE,
    "task_seed": integer(0),
    "first_test_tasks": optional(SIZE),
}

PEARL_RULES: dict[str, Rule] = {
    **COMMON_RULES,
    **TASK_SET_RULES,
    "latent_dim": SIZE,
    "meta_batch_size": SIZE,
    "batch_size": SIZE,
    "context_batch_size": SIZE,
    "kl_lambda": number(minimum=0),
    "kl_reduction": one_of("sum", "mean"),
    "buffer_size": integer(2),
    "tau": PROBABILITY,
    "n_initial_steps": SIZE,
    "n_tasks_per_iteration": SIZE,
    "n_prior_steps": COUNT,
    "n_posterior_steps": COUNT,
    "n_extra_posterior_steps": COUNT,
    "gradient_steps": COUNT,
    "ent_coef": entropy_coefficient,
    "target_update_interval": SIZE,
    "target_entropy": target_entropy,
    "reward_scale": number(above=0),
    "use_next_obs_in_context": boolean,
    "normalize_context_rewards": boolean,
    "precision": one_of("auto", "fp32", "bf16"),
    "freeze_encoder": boolean,
    "reward_decoder_coef": number(minimum=0),
}

CONTEXT_POLICY_RULES: dict[str, Rule] = {
    "net_arch": optional(integer_list()),
    "encoder_net_arch": optional(integer_list()),
    "latent_transform": one_of("identity", "rbf", "mlp"),
    "transform_units": SIZE,
    "n_rbf": SIZE,  # the old name of transform_units
    "rbf_trainable": boolean,
    "rbf_range": interval,
    "n_critics": SIZE,
    "reward_decoder_net_arch": optional(integer_list()),
    "context_aggregation": one_of(*CONTEXT_AGGREGATIONS),
}

SAC_RULES: dict[str, Rule] = {
    **COMMON_RULES,
    **TASK_SET_RULES,
    "buffer_size": SIZE,
    "learning_starts": COUNT,
    "batch_size": SIZE,
    "tau": PROBABILITY,
    "train_freq": train_frequency,
    "gradient_steps": either(integer(1), one_of(-1)),
    "ent_coef": entropy_coefficient,
    "target_update_interval": SIZE,
    "target_entropy": target_entropy,
    "use_sde": boolean,
    "sde_sample_freq": integer(-1),
    "use_sde_at_warmup": boolean,
    "optimize_memory_usage": boolean,
    "n_steps": SIZE,
}

RL2_RULES: dict[str, Rule] = {
    **COMMON_RULES,
    **TASK_SET_RULES,
    "n_explore_steps": SIZE,
    "n_steps": SIZE,
    "batch_size": SIZE,
    "n_epochs": SIZE,
    "gae_lambda": PROBABILITY,
    "clip_range": number(above=0),
    "clip_range_vf": optional(number(above=0)),
    "normalize_advantage": boolean,
    "ent_coef": number(minimum=0),
    "vf_coef": number(minimum=0),
    "max_grad_norm": number(above=0),
    "target_kl": optional(number(above=0)),
    "use_sde": boolean,
    "sde_sample_freq": integer(-1),
}

MAML_PPO_RULES: dict[str, Rule] = {
    **COMMON_RULES,
    **TASK_SET_RULES,
    "gamma": number(above=0, maximum=1),
    "n_test_tasks": COUNT,
    "meta_batch_size": SIZE,
    "n_inner_episodes": SIZE,
    "n_outer_episodes": optional(SIZE),
    "inner_lr": number(above=0),
    "n_inner_steps": SIZE,
    "n_outer_epochs": SIZE,
    "clip_range": number(above=0, maximum=1),
    "gae_lambda": PROBABILITY,
    "first_order": boolean,
    "baseline_reg_coeff": number(above=0),
}


# -- what a meta-learner is given: its policy and its env's spaces --------------------------------------


def check_policy_choice(
    policy: Any, aliases: Mapping[str, type], base: type, error: type[Exception] = TypeError
) -> None:
    """Raise unless ``policy`` is one of the ``aliases`` (ValueError naming the allowed ones) or a
    subclass of ``base`` (``error``)."""
    if isinstance(policy, str):
        if policy not in aliases:
            raise ValueError(f"Unknown policy {policy!r}; allowed: {', '.join(aliases)}.")
    elif not (isinstance(policy, type) and issubclass(policy, base)):
        raise error(f"policy must be a name in {list(aliases)} or a {base.__name__} subclass, got {policy!r}.")


def check_box_spaces(
    algorithm: str,
    observation_space: Any,
    action_space: Any,
    error: type[Exception] = TypeError,
    why: str = "",
) -> None:
    """Raise ``error`` unless both spaces are gymnasium ``Box`` spaces (continuous actions; ``why`` says
    what needs a Box observation space)."""
    if not isinstance(action_space, spaces.Box):
        raise error(f"{algorithm} needs a continuous Box action space, got {action_space}.")
    if not isinstance(observation_space, spaces.Box):
        raise error(f"{algorithm} needs a Box observation space{why}, got {observation_space}.")
