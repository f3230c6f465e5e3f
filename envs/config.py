"""Validated, frozen env configs: the checkers their ``__post_init__`` use and the glue to the constructors.

An env's constants live in one frozen :mod:`dataclasses` config (say ``SocialNavigationConfig``), whose
``__post_init__`` checks every value with the functions below and stores it normalised (numbers as
``float`` or ``int``, pairs as tuples), so two configs of the same values compare and hash equal. The
env's constructor takes either ``config=`` or the config's fields as keywords (:func:`build_config`), and
:func:`config_keywords` lists those fields in the constructor's signature, so ``gymnasium.make(id,
**kwargs)``, the YAML ``env_kwargs`` and the signature inspection of the training scripts see the same
keyword arguments, with the same defaults, as the config.

Every checker raises a :class:`ValueError` that names the argument, says what is allowed and shows the
value it got; it returns the value normalised. The envs are a package of their own, so this module needs
only the standard library and numpy.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

ConfigT = TypeVar("ConfigT")
InitT = TypeVar("InitT", bound=Callable[..., None])


# -- checkers -------------------------------------------------------------------------------------------
def _format(number: float) -> str:
    """A bound as people write it: 15 rather than 15.0, 0.6, 1e-06."""
    return f"{number:g}"


def config_error(name: str, requirement: str, value: Any, why: str = "", none_means: str | None = None) -> ValueError:
    """The error of every check: ``<name> must be <requirement>[ (<why>)][ or None (<none_means>)], got <value>.``

    For the checks a config writes itself (those that relate several fields), so their messages read alike.
    """
    alternative = f" or None ({none_means})" if none_means is not None else ""
    reason = f" ({why})" if why else ""
    return ValueError(f"{name} must be {requirement}{reason}{alternative}, got {value!r}.")


def _is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (Python or numpy), booleans excluded: ``True`` is no distance."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def range_text(
    low: float | None = None, high: float | None = None, *, low_open: bool = False, high_open: bool = False
) -> str:
    """The allowed range in words: ``"> 0"``, ``">= 0"``, ``"<= 1"``, ``"in (0, 180]"`` or ``""`` (no bound)."""
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{_format(low)}, {_format(high)}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {_format(low)}"
    if high is not None:
        return f"{'<' if high_open else '<='} {_format(high)}"
    return ""


def _in_range(number: float, low: float | None, high: float | None, low_open: bool, high_open: bool) -> bool:
    above = low is None or (number > low if low_open else number >= low)
    below = high is None or (number < high if high_open else number <= high)
    return above and below


def finite_number(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    why: str = "",
    none_means: str | None = None,
) -> float | None:
    """A finite real number in the range ``low``-``high`` (open ends where asked), as a ``float``.

    :param unit: appended to the range in the message (``"degrees"``).
    :param why: the reason for the bounds, shown in parentheses.
    :param none_means: if given, ``None`` is allowed (and returned) and this says what it stands for.
    """
    if value is None and none_means is not None:
        return None
    bounds = range_text(low, high, low_open=low_open, high_open=high_open)
    requirement = "a finite number" + (f" {bounds}" if bounds else "") + (f" {unit}" if unit else "")
    if not _is_real(value) or not math.isfinite(value) or not _in_range(value, low, high, low_open, high_open):
        raise config_error(name, requirement, value, why, none_means)
    return float(value)


def probability(name: str, value: Any) -> float:
    """A probability: a finite number in [0, 1], as a ``float``."""
    if not _is_real(value) or not 0 <= value <= 1:
        raise config_error(name, "a probability in [0, 1]", value)
    return float(value)


def integer(name: str, value: Any, low: int = 1, *, why: str = "") -> int:
    """A whole number ``>= low`` (``5`` or ``5.0``, as YAML may write it), as an ``int``."""
    if not _is_real(value) or not math.isfinite(value) or float(value) != int(value) or value < low:
        raise config_error(name, f"an integer >= {low}", value, why)
    return int(value)


def _pair(value: Any) -> tuple[Any, Any] | None:
    """The two entries of a sequence or array of length 2 (a list from YAML, a tuple, an array), else None."""
    if isinstance(value, np.ndarray):
        return tuple(value.tolist()) if value.shape == (2,) else None
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        return None
    return value[0], value[1]


def number_pair(
    name: str, value: Any, low: float | None = None, *, low_open: bool = False, why: str = ""
) -> tuple[float, float]:
    """Two finite numbers, each ``>= low`` (``> low`` if ``low_open``), as a tuple of floats."""
    entries = _pair(value)
    bounds = range_text(low, low_open=low_open)
    requirement = "two finite numbers" + (f" {bounds}" if bounds else "")
    if entries is None or not all(
        _is_real(v) and math.isfinite(v) and _in_range(v, low, None, low_open, False) for v in entries
    ):
        raise config_error(name, requirement, value, why)
    return float(entries[0]), float(entries[1])


def integer_pair(name: str, value: Any, low: int = 1) -> tuple[int, int]:
    """Two whole numbers ``>= low`` (grid sizes, say), as a tuple of ints."""
    entries = _pair(value)
    if entries is None or not all(_is_real(v) and math.isfinite(v) and float(v) == int(v) >= low for v in entries):
        raise config_error(name, f"two integers >= {low}", value)
    return int(entries[0]), int(entries[1])


def interval(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    integers: bool = False,
    why: str = "",
) -> tuple[Any, Any]:
    """An interval ``(a, b)`` with ``low <= a <= b <= high`` (``low < a`` if ``low_open``; no bound if None).

    :param integers: the ends must be whole numbers (returned as ints; else as floats).
    :return: ``(a, b)``.
    """
    entries = _pair(value)
    kind = "integers" if integers else "finite numbers"
    chain = "low <= high"
    if low is not None:
        chain = f"{_format(low)} {'<' if low_open else '<='} {chain}"
    if high is not None:
        chain = f"{chain} <= {_format(high)}"
    requirement = f"{kind} (low, high) with {chain}"
    if entries is None or not all(
        _is_real(v) and math.isfinite(v) and (not integers or float(v) == int(v)) for v in entries
    ):
        raise config_error(name, requirement, value, why)
    start, end = entries
    if not (start <= end and _in_range(start, low, None, low_open, False) and _in_range(end, None, high, False, False)):
        raise config_error(name, requirement, value, why)
    convert = int if integers else float
    return convert(start), convert(end)


def point_in_box(
    name: str, value: Any, low: Sequence[float], high: Sequence[float], *, why: str = "", none_means: str | None = None
) -> tuple[float, float] | None:
    """A 2-D point inside the box ``low``-``high`` (bounds included), as a tuple of floats."""
    if value is None and none_means is not None:
        return None
    entries = _pair(value)
    requirement = f"a point (x, y) in [{_format(low[0])}, {_format(high[0])}] x [{_format(low[1])}, {_format(high[1])}]"
    if entries is None or not all(
        _is_real(v) and math.isfinite(v) and lo <= v <= hi for v, lo, hi in zip(entries, low, high, strict=True)
    ):
        raise config_error(name, requirement, value, why, none_means)
    return float(entries[0]), float(entries[1])


def one_of(name: str, value: Any, options: Iterable[str]) -> str:
    """One of the named ``options`` (a string)."""
    options = tuple(options)
    if not isinstance(value, str) or value not in options:
        raise config_error(name, f"one of {', '.join(options)}", value)
    return value


def boolean(name: str, value: Any) -> bool:
    """``True`` or ``False`` (numpy booleans too), as a ``bool``: a string like ``"false"`` would be truthy."""
    if not isinstance(value, (bool, np.bool_)):
        raise config_error(name, "True or False", value)
    return bool(value)


# -- configs and constructors ---------------------------------------------------------------------------
def store(config: Any, **values: Any) -> None:
    """Set normalised field values on a frozen dataclass from its ``__post_init__``."""
    for name, value in values.items():
        object.__setattr__(config, name, value)


def build_config(
    config_class: type[ConfigT], config: ConfigT | None, overrides: Mapping[str, Any], owner: str
) -> ConfigT:
    """The config an env constructor runs with: ``config`` (default: the defaults) with ``overrides`` applied.

    :param config_class: the env's config class; ``config`` must be exactly of it.
    :param config: the config passed as ``config=``, or None.
    :param overrides: the other keyword arguments, each a field of ``config_class``.
    :param owner: the env's name, for the errors.
    :raise TypeError: for a ``config`` of another type or a keyword that is not a field (as Python does for
        an unknown keyword); the fields' own checks raise :class:`ValueError`.
    """
    if config is not None and type(config) is not config_class:
        raise TypeError(f"{owner}: config must be a {config_class.__name__}, got {type(config).__name__}.")
    names = [field.name for field in dataclasses.fields(config_class)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise TypeError(
            f"{owner} got unexpected keyword arguments {unknown}; besides its own (render_mode, config) it takes "
            f"the fields of {config_class.__name__}: {', '.join(names)}."
        )
    if config is None:
        return config_class(**overrides)
    return dataclasses.replace(config, **overrides) if overrides else config


def config_keywords(config_class: type) -> Callable[[InitT], InitT]:
    """Decorator: list ``config_class``'s fields, with their defaults, in the signature of ``__init__``.

    The decorated ``__init__(self, *, ..., **overrides)`` takes the fields through ``**overrides``; its
    reported signature (:func:`inspect.signature`, ``help``) shows them as keyword-only parameters in the
    config's order, followed by the constructor's own keywords, and no ``**overrides``. Code that checks
    keyword arguments against the signature therefore sees the config's fields and the constructor's own
    keywords, and only those.
    """
    fields = dataclasses.fields(config_class)
    missing = [field.name for field in fields if field.default is dataclasses.MISSING]
    if missing:
        raise TypeError(f"{config_class.__name__} fields {missing} need plain defaults to be constructor keywords.")

    def decorate(init: InitT) -> InitT:
        parameters = list(inspect.signature(init).parameters.values())
        own = [p for p in parameters[1:] if p.kind is not inspect.Parameter.VAR_KEYWORD]
        keywords = [
            inspect.Parameter(field.name, inspect.Parameter.KEYWORD_ONLY, default=field.default, annotation=field.type)
            for field in fields
        ]
        init.__signature__ = inspect.Signature([parameters[0], *keywords, *own])
        return init

    return decorate
