"""Run a grid of algorithms x envs x seeds with Ray, each run exactly as ``train.py`` would run it.

    python sweep.py --algos rbf_pearl mlp_pearl sac200 --envs SocialRL/Racer-v0 --seeds 0 1 2 3 4
    python sweep.py --algos rbf_pearl --envs SocialRL/Racer-v0 --seeds 0 1 --address ray://head:10001
    python sweep.py --algos rbf_pearl --envs SocialRL/Racer-v0 --seeds 0 1 2 \
        --grid "policy_kwargs.transform_units:[3, 5, 9]"

Without ``--address`` Ray starts local worker processes on this machine (``--num-cpus`` of them in
total, ``--cpus-per-run`` each); with ``--address`` the same command submits to a running Ray cluster,
whose nodes must see the same ``--log-folder`` (shared storage). Every configuration is resolved (and
every bad value reported) before anything starts; the runs land in the usual run folders
``LOGDIR/<algo>/<env slug>_<n>/``. Ray is an optional extra: ``pip install -e ".[sweep]"``.

A grid too long for one sitting is run again with ``--continue``: every cell whose exact configuration
already has a finished run folder is skipped, an unfinished one (killed, say, at the end of a session) is
resumed from its checkpoint, and only missing cells start. Do not continue a grid while another process
still trains some of its cells: their folders look unfinished and would be resumed twice.
``--status`` says where such a grid stands (each cell finished, unfinished or missing, with its
folder) and runs nothing; it needs no Ray.
"""

from __future__ import annotations

import argparse
import collections
import copy
import itertools
import pathlib
import sys
from typing import Any

from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR
from sb3_pearl_zoo.config import check_algo
from sb3_pearl_zoo.experiment import (
    ALGORITHMS,
    RunConfig,
    find_run,
    is_finished,
    resolve_config,
    run,
    run_or_continue,
)
from sb3_pearl_zoo.hyperparams import (
    SCALES,
    ConfigError,
    add_overrides_argument,
    parse_grid,
    parse_overrides,
    set_dotted,
)
from sb3_pearl_zoo.registry import PEARL_ALGORITHMS


def build_parser() -> argparse.ArgumentParser:
    """The command line of sweep.py."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", required=True, help=f"algorithms among {', '.join(ALGORITHMS)}")
    parser.add_argument("--envs", nargs="+", required=True, help="env ids")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    parser.add_argument("-f", "--log-folder", default="logs", help="folder of the run folders (default logs)")
    parser.add_argument("--scale", default="cpu", help=f"hyperparameter scale: {', '.join(SCALES)} (default cpu)")
    parser.add_argument("-n", "--n-timesteps", type=int, help="override n_timesteps of every run")
    add_overrides_argument(parser)
    parser.add_argument(
        "--grid",
        nargs="+",
        default=[],
        metavar="KEY:[V1, V2]",
        help="hyperparameters to vary: every combination of the listed values is a cell (with each algo, env, seed)",
    )
    parser.add_argument(
        "--eval-posterior",
        help=f"the PEARL cells' meta-test z estimate: mean, product, sample or online (default {DEFAULT_POSTERIOR})",
    )
    parser.add_argument(
        "--eval-also",
        nargs="+",
        default=[],
        metavar="ESTIMATE",
        help="the PEARL cells: further z estimates each meta-test scores",
    )
    parser.add_argument("--address", help="Ray cluster address (default: start Ray locally)")
    parser.add_argument("--num-cpus", type=int, help="local Ray: CPUs to use (default: all)")
    parser.add_argument("--cpus-per-run", type=int, default=1, help="CPUs (and torch threads) per run (default 1)")
    parser.add_argument(
        "--continue",
        dest="continue_grid",
        action="store_true",
        help="skip cells with a finished run folder, resume unfinished ones, start the rest",
    )
    parser.add_argument(
        "--status",
        action="store_true",
        help="run nothing: list every cell as finished, unfinished or missing in the log folder",
    )
    return parser


def grid_point(overrides: dict[str, Any], grid: list[tuple[str, list[Any]]], values: tuple[Any, ...]) -> dict:
    """The ``-params`` overrides with one combination of the ``--grid`` values set on top."""
    point = copy.deepcopy(overrides)
    for (key, _), value in zip(grid, values, strict=True):
        set_dotted(point, key, value)
    return point


def cell_state(config: RunConfig, log_folder: str) -> tuple[str, pathlib.Path | None]:
    """Where one cell stands in ``log_folder``: ``("finished" | "unfinished" | "missing", its run folder or
    None)``, by the same matching of configurations as ``--continue``."""
    run_dir = find_run(log_folder, config)
    if run_dir is None:
        return "missing", None
    return ("finished" if is_finished(run_dir, config) else "unfinished"), run_dir


def print_status(cells: list[tuple[RunConfig, str]], log_folder: str) -> None:
    """One line per cell (its state, algorithm, env, grid values, seed and folder), then the counts."""
    counts: collections.Counter[str] = collections.Counter()
    for config, grid_label in cells:
        state, run_dir = cell_state(config, log_folder)
        counts[state] += 1
        where = f" -> {run_dir}" if run_dir is not None else ""
        print(f"{state:<10} {config.algo} {config.env_id}{grid_label} seed {config.seed}{where}")
    absent = "" if pathlib.Path(log_folder).is_dir() else " (the folder does not exist yet)"
    print(
        f"{len(cells)} cells in {log_folder}{absent}: {counts['finished']} finished, "
        f"{counts['unfinished']} unfinished, {counts['missing']} missing."
    )


def train_one(config: RunConfig, log_folder: str, command: list[str], n_threads: int, continue_grid: bool) -> str:
    """One cell of the grid, in a Ray worker; returns its run folder and, with ``continue_grid``, what was
    done (started, resumed or skipped)."""
    import torch as th

    th.set_num_threads(n_threads)
    if not continue_grid:
        return str(run(config, log_folder, command=command, verbose=0))
    run_dir, action = run_or_continue(config, log_folder, command=command, verbose=0)
    return f"{run_dir} ({action})"


def run_grid(configs: list[RunConfig], log_folder: str, command: list[str], args: argparse.Namespace) -> list[Any]:
    """Submit every configuration to Ray and wait; returns each run's folder or the exception it raised."""
    import ray

    init_kwargs: dict[str, Any] = {"address": args.address, "include_dashboard": False, "log_to_driver": False}
    if args.address is None and args.num_cpus is not None:
        init_kwargs["num_cpus"] = args.num_cpus
    ray.init(**init_kwargs)
    try:
        remote = ray.remote(num_cpus=args.cpus_per_run, max_retries=0)(train_one)
        pending = {
            remote.remote(config, log_folder, command, args.cpus_per_run, args.continue_grid): config
            for config in configs
        }
        outcomes: dict[Any, Any] = {}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            config = pending.pop(done[0])
            try:
                outcomes[id(config)] = ray.get(done[0])
                print(f"done: {config.algo} {config.env_id} seed {config.seed} -> {outcomes[id(config)]}", flush=True)
            except Exception as error:  # a failed run must not stop the others; it is reported at the end
                outcomes[id(config)] = error
                print(f"FAILED: {config.algo} {config.env_id} seed {config.seed}: {error}", flush=True)
        return [outcomes[id(config)] for config in configs]
    finally:
        ray.shutdown()


def main(argv: list[str] | None = None) -> int:
    """Resolve the grid, run it, and return 0 if every run succeeded (1 otherwise, 2 for bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.cpus_per_run < 1:
        parser.exit(2, f"sweep.py: error: --cpus-per-run must be >= 1, got {args.cpus_per_run}.\n")
    if args.num_cpus is not None and args.num_cpus < 1:
        parser.exit(2, f"sweep.py: error: --num-cpus must be >= 1, got {args.num_cpus}.\n")
    if args.num_cpus is not None and args.address is not None:
        parser.exit(2, "sweep.py: error: --num-cpus sizes a local Ray; a cluster (--address) has its own CPUs.\n")
    try:
        overrides = parse_overrides(args.hyperparams)
        grid = parse_grid(args.grid)
        # The meta-test z options are PEARL's: a grid that mixes in other algorithms gives them to its PEARL cells.
        pearl_options = {"eval_posterior": args.eval_posterior, "eval_also": args.eval_also}
        if (args.eval_posterior is not None or args.eval_also) and not any(
            check_algo(algo).is_pearl for algo in args.algos
        ):
            raise ConfigError(
                "--eval-posterior and --eval-also choose the z estimates of PEARL's meta-test; none of "
                f"{', '.join(args.algos)} is a PEARL variant ({', '.join(PEARL_ALGORITHMS)})."
            )
        cells = [
            (
                resolve_config(
                    algo,
                    env_id,
                    seed=seed,
                    scale=args.scale,
                    overrides=grid_point(overrides, grid, values),
                    n_timesteps=args.n_timesteps,
                    **(pearl_options if check_algo(algo).is_pearl else {}),
                    device="cpu",
                ),
                "".join(f" {key}={value}" for (key, _), value in zip(grid, values, strict=True)),
            )
            for algo, env_id, values, seed in itertools.product(
                args.algos, args.envs, itertools.product(*(values for _, values in grid)), args.seeds
            )
        ]
    except ConfigError as error:
        parser.exit(2, f"sweep.py: error: {error}\n")
    labels = [f"{config.algo} {config.env_id}{grid_label} seed {config.seed}" for config, grid_label in cells]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        parser.exit(2, f"sweep.py: error: the grid names these cells more than once: {'; '.join(repeated)}.\n")
    if args.status:
        print_status(cells, args.log_folder)
        return 0
    configs = [config for config, _ in cells]
    try:
        import ray  # noqa: F401
    except ImportError:
        parser.exit(2, 'sweep.py: error: Ray is not installed; pip install -e ".[sweep]" (or pip install ray).\n')
    command = [sys.argv[0], *(sys.argv[1:] if argv is None else argv)]
    outcomes = run_grid(configs, args.log_folder, command, args)
    failures = [outcome for outcome in outcomes if isinstance(outcome, Exception)]
    print(f"{len(outcomes) - len(failures)} of {len(outcomes)} runs finished in {args.log_folder}.")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
