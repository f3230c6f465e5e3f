"""Storing what a model and a checkpoint need as data, so that loading them runs no pickled code.

SB3 stores every attribute that JSON cannot hold (spaces, schedules, the policy class, here also the task
lists) cloudpickled inside the zip's ``data`` entry, and unpickles it on ``load``: a zip from someone else
can run any code on the loading machine (SB3's documentation says so). This module holds the pieces of
the safe path: tasks and spaces as tagged JSON (:func:`to_plain` / :func:`from_plain`), random states as
JSON, replay buffers as ``.npz`` read with ``allow_pickle=False``, and :func:`pickled_entries`, which
lists the entries of a zip that only unpickling could restore.
"""

from __future__ import annotations

import json
import pathlib
import zipfile
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file, recursive_setattr

from sb3_pearl.common.atomic_files import replaced_on_success


class NotPlainData(TypeError):
    """A value that is not made of numbers, strings, lists, tuples, dicts with string keys and arrays."""


# -- tagged JSON for tasks and spaces --------------------------------------------------------------------
def to_plain(value: Any) -> Any:
    """``value`` as JSON-able data: arrays and tuples tagged so that :func:`from_plain` restores them exactly.

    :raises NotPlainData: for anything else (an object of a class of its own, say).
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, np.bool_):
        return value.item() if isinstance(value, np.generic) else value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise NotPlainData(f"an array of dtype {value.dtype} is not plain numbers")
        return {"__ndarray__": value.tolist(), "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, tuple):
        return {"__tuple__": [to_plain(item) for item in value]}
    if isinstance(value, list):
        return [to_plain(item) for item in value]
    if isinstance(value, dict) and all(isinstance(key, str) for key in value):
        if any(key.startswith("__") for key in value):
            raise NotPlainData("dict keys starting with '__' are reserved for the tags")
        return {key: to_plain(item) for key, item in value.items()}
    raise NotPlainData(f"a {type(value).__name__} is not plain data")


def from_plain(value: Any) -> Any:
    """The value :func:`to_plain` encoded."""
    if isinstance(value, list):
        return [from_plain(item) for item in value]
    if isinstance(value, dict):
        if "__ndarray__" in value:
            return np.array(value["__ndarray__"], dtype=np.dtype(value["dtype"])).reshape(value["shape"])
        if "__tuple__" in value:
            return tuple(from_plain(item) for item in value["__tuple__"])
        return {key: from_plain(item) for key, item in value.items()}
    return value


TORCH_CLASS_MODULES = ("torch.nn", "torch.optim")


def class_to_plain(cls: type) -> dict[str, str]:
    """A class of ``torch.nn`` or ``torch.optim`` (an activation, an optimizer) by its public name."""
    for module_name, module in (("torch.nn", th.nn), ("torch.optim", th.optim)):
        if getattr(module, cls.__name__, None) is cls:
            return {"__class__": f"{module_name}.{cls.__name__}"}
    raise NotPlainData(f"the class {cls.__module__}.{cls.__qualname__} is not one of torch.nn or torch.optim")


def class_from_plain(data: dict[str, str]) -> type:
    """The ``torch.nn`` or ``torch.optim`` class :func:`class_to_plain` names (nothing else is imported)."""
    module_name, _, name = data["__class__"].rpartition(".")
    module = {"torch.nn": th.nn, "torch.optim": th.optim}.get(module_name)
    cls = getattr(module, name, None) if module is not None else None
    if not isinstance(cls, type):
        raise ValueError(f"{data['__class__']!r} is not a class of {' or '.join(TORCH_CLASS_MODULES)}")
    return cls


def kwargs_to_plain(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments (``policy_kwargs``) as data, torch classes by name."""
    return {key: class_to_plain(value) if isinstance(value, type) else to_plain(value) for key, value in kwargs.items()}


def kwargs_from_plain(data: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments :func:`kwargs_to_plain` encoded."""
    return {
        key: class_from_plain(value) if isinstance(value, dict) and "__class__" in value else from_plain(value)
        for key, value in data.items()
    }


def box_to_plain(space: spaces.Box) -> dict[str, Any]:
    """A Box space as data (bounds, shape, dtype)."""
    return {"low": to_plain(space.low), "high": to_plain(space.high), "dtype": np.dtype(space.dtype).str}


def box_from_plain(data: dict[str, Any]) -> spaces.Box:
    """The Box space :func:`box_to_plain` describes."""
    low, high = from_plain(data["low"]), from_plain(data["high"])
    return spaces.Box(low=low, high=high, shape=low.shape, dtype=np.dtype(data["dtype"]))


def pickled_entries(path: str | pathlib.Path) -> tuple[dict[str, Any], list[str]]:
    """The parsed ``data`` entry of an SB3 zip and the names of its entries that SB3 stored pickled."""
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
    pickled = [key for key, value in data.items() if isinstance(value, dict) and ":serialized:" in value]
    return data, pickled


# -- random states as JSON ---------------------------------------------------------------------------------
def rng_states_to_plain(states: dict[str, Any]) -> dict[str, Any]:
    """The generator states of :func:`sb3_pearl_zoo.checkpoints.capture_rng_states` as JSON-able data."""
    torch_state = states["torch"].tolist()
    cuda = None if states["cuda"] is None else [state.tolist() for state in states["cuda"]]
    return {
        "python": to_plain(states["python"]),
        "numpy": to_plain(states["numpy"]),
        "torch": torch_state,
        "cuda": cuda,
        "envs": to_plain(states["envs"]),
        "wrappers": to_plain(states.get("wrappers", {})),
    }


def rng_states_from_plain(data: dict[str, Any]) -> dict[str, Any]:
    """The states :func:`rng_states_to_plain` encoded, in the types the generators take back."""
    python = from_plain(data["python"])
    numpy_state = from_plain(data["numpy"])
    return {
        "python": (python[0], tuple(python[1]), python[2]),
        "numpy": numpy_state,
        "torch": th.tensor(data["torch"], dtype=th.uint8),
        "cuda": None if data["cuda"] is None else [th.tensor(state, dtype=th.uint8) for state in data["cuda"]],
        "envs": from_plain(data["envs"]),
        "wrappers": from_plain(data.get("wrappers", {})),  # absent from checkpoints before RL2's task draws
    }


def write_json(path: pathlib.Path, data: Any) -> None:
    """``data`` as JSON, written beside and renamed into place."""
    with replaced_on_success(path) as partial:
        partial.write_text(json.dumps(data))


# -- replay buffers as .npz ----------------------------------------------------------------------------------
def buffer_arrays(buffer: Any) -> dict[str, np.ndarray]:
    """What a replay buffer holds, as arrays: a :class:`~sb3_pearl.pearl.buffers.MultiTaskReplayBuffer`'s
    ``state_arrays()``, or an SB3 buffer's array attributes and its ``pos`` and ``full``."""
    if hasattr(buffer, "state_arrays"):
        return buffer.state_arrays()
    arrays = {name: value for name, value in vars(buffer).items() if isinstance(value, np.ndarray)}
    return {**arrays, "pos": np.array(buffer.pos), "full": np.array(buffer.full)}


def save_buffer(buffer: Any, path: pathlib.Path) -> None:
    """The buffer's arrays (:func:`buffer_arrays`) as an ``.npz``, written beside and renamed into place."""
    with replaced_on_success(path) as partial:
        np.savez(partial, **buffer_arrays(buffer))


def load_buffer(buffer: Any, path: pathlib.Path) -> None:
    """Fill a freshly built buffer of the same shape from :func:`save_buffer`'s file (no unpickling).

    :raises ValueError: if the file holds other arrays, shapes or dtypes than the buffer.
    """
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    if hasattr(buffer, "load_state_arrays"):
        buffer.load_state_arrays(arrays)
        return
    expected = {name: value for name, value in vars(buffer).items() if isinstance(value, np.ndarray)}
    if set(arrays) != {*expected, "pos", "full"}:
        raise ValueError(f"{path} holds the arrays {sorted(arrays)}; the buffer has {sorted(expected)}, pos, full.")
    for name, value in expected.items():
        if arrays[name].shape != value.shape or arrays[name].dtype != value.dtype:
            raise ValueError(
                f"{path}: {name} has shape {arrays[name].shape} and dtype {arrays[name].dtype}; the buffer's has "
                f"{value.shape} and {value.dtype}."
            )
        setattr(buffer, name, arrays[name])
    buffer.pos, buffer.full = int(arrays["pos"]), bool(arrays["full"])


def restore_from_zip(model: BaseAlgorithm, path: str | pathlib.Path) -> BaseAlgorithm:
    """Restore a freshly built ``model`` (same algorithm and configuration) from a zip it saved, without
    unpickling: the counters and settings that the zip's ``data`` holds as JSON replace the model's, the
    weights, optimizer states and torch variables are read with ``torch.load(weights_only=True)``, and
    every entry SB3 stored pickled (spaces, schedules, episode statistics, task lists) keeps the fresh
    model's own value, rebuilt from the same configuration. This is how a checkpoint of an SB3 algorithm
    (the SAC baselines, RL2, MAML-PPO) resumes."""
    data, pickled = pickled_entries(path)
    model.__dict__.update({key: value for key, value in data.items() if key not in pickled})
    _, params, variables = load_from_zip_file(path, device=model.device, load_data=False)
    model.set_parameters(params, exact_match=True, device=model.device)
    for name, value in (variables or {}).items():
        recursive_setattr(model, f"{name}.data", value.data)
    return model
