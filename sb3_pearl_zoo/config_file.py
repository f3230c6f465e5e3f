"""``config.yml``: a run's resolved configuration, command line and package versions, written atomically
and read back with ``yaml.safe_load``."""

from __future__ import annotations

import dataclasses
import pathlib
import platform
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch as th
import yaml

import sb3_pearl
from sb3_pearl.pearl.precision import cpu_model_name
from sb3_pearl_zoo.hyperparams import ConfigError, plain
from sb3_pearl_zoo.run_config import RunConfig

CONFIG_FILE = "config.yml"


def package_versions() -> dict[str, str]:
    """Versions of what the results depend on."""
    return {
        "sb3_pearl": sb3_pearl.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": th.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def this_cpu() -> str:
    """The name of the CPU this process runs on, as run records give it."""
    return cpu_model_name() or platform.processor() or platform.machine()


def write_config(run_dir: pathlib.Path, config: RunConfig, command: Sequence[str]) -> None:
    """``config.yml``: the resolved configuration, the command line, the package versions and the CPU.

    Every run records its CPU under ``resolved.cpu``: a run repeats bitwise on the same kind of CPU only
    (other kinds sum the matrix products in another order), so a result's provenance names it.
    """
    content = {**dataclasses.asdict(config), "command": list(command), "versions": package_versions()}
    # The plots read these two under "eval".
    content["eval"] = {
        "n_explore_steps": config.n_explore_steps,
        "posterior": config.eval_posterior,
        "also": list(config.eval_also),
    }
    content["resolved"] = {"cpu": this_cpu()}
    write_config_content(run_dir, content)


def write_config_content(run_dir: pathlib.Path, content: dict[str, Any]) -> None:
    """Write ``config.yml`` beside and rename it into place, so that a parallel sweep run that looks for
    its cell in this log folder (find_run) never reads a half-written one."""
    partial = run_dir / f".{CONFIG_FILE}.partial"
    with partial.open("w") as file:
        yaml.safe_dump(plain(content), file, sort_keys=False)
    partial.replace(run_dir / CONFIG_FILE)


def record_resolved(run_dir: pathlib.Path, model: Any) -> None:
    """Add what the model decided at setup to ``config.yml`` under ``resolved``: PEARL's precision (what
    ``precision: auto`` became, and why) and the CPU it was decided on (a fresh start's: a resume
    loads the checkpoint's precision). The hyperparameters keep the requested value, so a sweep still finds the
    cell it asked for."""
    path = run_dir / CONFIG_FILE
    with path.open() as file:
        content = yaml.safe_load(file)
    content["resolved"] = {
        **(content.get("resolved") or {}),
        "precision": model.precision,
        "precision_reason": model.precision_reason,
        "cpu": this_cpu(),
    }
    write_config_content(run_dir, content)


def record_restart_cpu(run_dir: pathlib.Path, continued: bool) -> None:
    """Note in ``config.yml`` where a resumed run goes on: with ``continued`` (it goes on from what an earlier
    attempt left, a checkpoint or finished tasks), the CPU model it now runs on under ``resolved.resumed_on``
    when that is not the one it started on, since from there the run is no longer the one its seed gives on
    either; without (nothing was left, so it starts again from the beginning), this CPU as the run's own
    ``resolved.cpu``, and no ``resumed_on``. CPU models compare by their exact names (``this_cpu``)."""
    path = run_dir / CONFIG_FILE
    with path.open() as file:
        content = yaml.safe_load(file)
    resolved = content.setdefault("resolved", {})
    cpu, resumed_on = this_cpu(), list(resolved.get("resumed_on") or [])
    if not continued:
        resolved["cpu"] = cpu
        resolved.pop("resumed_on", None)
    elif cpu == resolved.get("cpu") or cpu in resumed_on:
        return
    else:
        resolved["resumed_on"] = [*resumed_on, cpu]
    write_config_content(run_dir, content)


def read_config(run_dir: str | pathlib.Path) -> RunConfig:
    """The :class:`RunConfig` stored in a run folder's ``config.yml``."""
    path = pathlib.Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run folder: it has no {CONFIG_FILE}.")
    with path.open() as file:
        content = yaml.safe_load(file)
    if not isinstance(content, dict):
        raise ConfigError(f"{path} does not hold a run configuration (a YAML mapping); it holds {content!r}.")
    fields = {field.name for field in dataclasses.fields(RunConfig)}
    return RunConfig(**{key: value for key, value in content.items() if key in fields})
