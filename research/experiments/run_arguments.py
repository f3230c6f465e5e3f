"""The command-line arguments shared by the experiments that load finished PEARL run folders."""

from __future__ import annotations

import argparse
import pathlib

from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES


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
