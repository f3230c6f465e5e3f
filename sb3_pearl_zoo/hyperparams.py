"""RL-Zoo-style hyperparameter files: read, pick the env's entry at a scale, apply overrides, validate.

A file ``hyperparams/<algo>.yml`` maps env ids (and ``default``) to entries. An entry holds RL Zoo's keys
(``n_timesteps``, ``policy``, ``policy_kwargs`` as a mapping, ``env_kwargs``), ``eval_freq`` and the
algorithm's constructor arguments. An entry may hold a ``paper`` mapping whose keys replace the entry's
own at the paper's scale. The resolved hyperparameters of an env are, each layer replacing the keys of
the one before (mappings such as ``policy_kwargs`` are merged key by key):

    default  <-  default.paper (paper scale)  <-  env entry  <-  env entry.paper (paper scale)  <-  -params

Nothing unknown passes: a key that is neither a reserved key nor a constructor argument is an error
that names the allowed keys, and so is an unknown scale.
"""

from __future__ import annotations

import argparse
import copy
import pathlib
from collections.abc import Iterable, Mapping
from typing import Any

import yaml

SCALES = ("cpu", "paper")
DEFAULT_KEY = "default"
SCALE_OVERRIDE_KEY = "paper"
# Keys that train.py consumes itself; everything else goes to the algorithm's constructor.
RUN_KEYS = ("n_timesteps", "policy", "policy_kwargs", "env_kwargs", "eval_freq", "n_envs")


class ConfigError(ValueError):
    """A hyperparameter file, override or command-line value is wrong; the message says how."""


def read_hyperparams_file(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a hyperparameter file: a mapping from env ids (and ``default``) to mappings."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"Hyperparameter file {path} does not exist.")
    with path.open() as file:
        try:
            content = yaml.safe_load(file) or {}
        except yaml.YAMLError as error:
            raise ConfigError(f"{path} is not valid YAML: {error}") from error
    if not isinstance(content, dict):
        raise ConfigError(f"{path} must map env ids to hyperparameters, it holds a {type(content).__name__}.")
    for key, entry in content.items():
        if not isinstance(entry, dict):
            raise ConfigError(f"{path}: the entry {key!r} must be a mapping, got {entry!r}.")
    return content


def merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the keys of ``update`` replacing its own; mappings in both are merged key by key."""
    merged = copy.deepcopy(dict(base))
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def resolve_entry(content: Mapping[str, Any], env_id: str, scale: str, source: str = "hyperparameters") -> dict:
    """The env's hyperparameters at ``scale``: ``default`` and the env's entry, each with its scale layer.

    :raises ConfigError: for an unknown scale, or when the file has neither the env nor ``default``.
    """
    if scale not in SCALES:
        raise ConfigError(f"Unknown scale {scale!r}; allowed: {', '.join(SCALES)}.")
    if env_id not in content and DEFAULT_KEY not in content:
        known = ", ".join(key for key in content if key != DEFAULT_KEY) or "none"
        raise ConfigError(f"{source} has no entry for {env_id!r} and no 'default'; env ids in it: {known}.")
    resolved: dict[str, Any] = {}
    for key in (DEFAULT_KEY, env_id):
        entry = dict(content.get(key, {}))
        paper_layer = entry.pop(SCALE_OVERRIDE_KEY, {})
        if not isinstance(paper_layer, dict):
            raise ConfigError(f"{source}: {key}.{SCALE_OVERRIDE_KEY} must be a mapping, got {paper_layer!r}.")
        resolved = merge(resolved, entry)
        if scale == "paper":
            resolved = merge(resolved, paper_layer)
    return resolved


def add_overrides_argument(parser: argparse.ArgumentParser) -> None:
    """``-params KEY:VALUE ...``, the overrides option of train.py and sweep.py; it may be repeated (its items
    add up), and :func:`parse_overrides` refuses a key given twice."""
    parser.add_argument(
        "-params",
        "--hyperparams",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY:VALUE",
        help="overrides (the option may be repeated; each key once)",
    )


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``-params`` items ``key:value`` (value read as YAML) into a mapping; ``a.b:value`` sets a nested key.

    Example: ``kl_lambda:0.01 policy_kwargs.transform_units:12 'policy_kwargs:{net_arch: [64, 64]}'``.
    """
    overrides: dict[str, Any] = {}
    for item in items:
        set_dotted(overrides, *parse_item(item, "-params", "key:value"))
    return overrides


def parse_item(item: str, option: str, form: str) -> tuple[str, Any]:
    """``(key, value)`` of a command-line item ``key:value`` of ``option``, the value read as YAML."""
    key, separator, text = item.partition(":")
    if not separator or not key:
        raise ConfigError(f"A {option} item must look like {form}, got {item!r}.")
    try:
        return key, yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"The value of {option} {key!r} is not valid YAML ({text!r}): {error}.") from error


def set_dotted(overrides: dict[str, Any], key: str, value: Any) -> None:
    """``overrides[a][b] = value`` for ``key = "a.b"`` (the mappings on the way are created).

    :raises ConfigError: if the key is already set (``-params`` and ``--grid`` give each key once, so that
        no value is silently dropped for a later one).
    """
    *parents, leaf = key.split(".")
    target = overrides
    for parent in parents:
        target = target.setdefault(parent, {})
        if not isinstance(target, dict):
            raise ConfigError(f"-params sets {parent!r} both to a value and to a mapping.")
    if leaf in target:
        raise ConfigError(
            f"{key!r} is given twice in -params/--grid ({target[leaf]!r}, then {value!r}); give each key once."
        )
    target[leaf] = value


def parse_grid(items: Iterable[str]) -> list[tuple[str, list[Any]]]:
    """``--grid`` items ``key:[v1, v2, ...]`` (a YAML list of alternatives) into ``[(key, values), ...]``."""
    grid = []
    for item in items:
        key, values = parse_item(item, "--grid", "key:[v1, v2, ...]")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"--grid {key!r} needs a non-empty YAML list of values, got {item!r}.")
        grid.append((key, values))
    return grid


def check_keys(hyperparams: Mapping[str, Any], allowed: Iterable[str], source: str) -> None:
    """Raise a :class:`ConfigError` naming every key of ``hyperparams`` that is not in ``allowed``."""
    allowed = sorted(set(allowed))
    unknown = sorted(set(hyperparams) - set(allowed))
    if unknown:
        raise ConfigError(f"Unknown key(s) {', '.join(map(repr, unknown))} in {source}; allowed: {', '.join(allowed)}.")


def plain(value: Any) -> Any:
    """``value`` as plain YAML data (tuples become lists, numpy scalars Python numbers), for config.yml."""
    if isinstance(value, str):
        return str(value)  # str subclasses such as torch's version string
    if isinstance(value, Mapping):
        return {str(key): plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(item) for item in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    if isinstance(value, type):
        return value.__name__
    return value
