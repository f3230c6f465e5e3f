"""What the experiments that load finished PEARL run folders share: their command-line arguments, the
loading of a run's final model, and the header of each run's result."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import gymnasium as gym

from sb3_pearl import PEARL
from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES
from sb3_pearl_zoo.experiment import read_config
from sb3_pearl_zoo.run_config import RunConfig


def add_run_folder_arguments(parser: argparse.ArgumentParser) -> None:
    """RUN_DIR ..., ``--out`` (the JSON to write), ``--posterior`` (the z estimate) and ``--trusted``."""
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="JSON file to write")
    parser.add_argument("--posterior", choices=POSTERIOR_ESTIMATES, default="product", help="z estimate")
    parser.add_argument(
        "--trusted",
        action="store_true",
        help="the run folders are your own: load zips saved before models kept a plain copy (unpickles them)",
    )


def load_final_model(run_dir: pathlib.Path, trusted: bool) -> tuple[RunConfig, gym.Env, PEARL]:
    """``(config, an env of the run, its final model)`` of a finished PEARL run folder, on the CPU."""
    config = read_config(run_dir)
    env = config.make_env()
    return config, env, PEARL.load(run_dir / "model.zip", env=env, device="cpu", safe=not trusted)


def run_header(config: RunConfig, posterior: str) -> dict[str, Any]:
    """The keys every result of these experiments starts with: which run, and which z estimate."""
    return {"algo": config.algo, "env_id": config.env_id, "seed": config.seed, "posterior": posterior}
