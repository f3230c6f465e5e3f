"""The ``python -m sb3_pearl_zoo.plots`` command line: one subcommand per figure or table."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from sb3_pearl.pearl.estimates import POSTERIOR_ESTIMATES
from sb3_pearl_zoo.plots.ablation import DEFAULT_REFERENCES, ablation_scores, ablation_table, draw_ablation
from sb3_pearl_zoo.plots.collapse import collapse_figure
from sb3_pearl_zoo.plots.compare import comparison_report
from sb3_pearl_zoo.plots.compute import compute_table
from sb3_pearl_zoo.plots.curves import curves_figure, frozen_encoder_figure, sac_figure
from sb3_pearl_zoo.plots.latents import TASK_SETS, latents_figure, rbf_figure
from sb3_pearl_zoo.plots.runs import SCORES, PlotError
from sb3_pearl_zoo.plots.table import DEFAULT_BOOTSTRAP_REPS, final_table
from sb3_pearl_zoo.plots.trajectories import trajectories_figure

SCORE_HELP = "return (default) or success: the success rate, for runs on envs that report info['success']"
POSTERIOR_HELP = (
    "PEARL runs: the meta-test z estimate to score (default: each run's own; others if train.py --eval-also "
    "scored them)"
)


ALLOW_MIXED_HELP = (
    "average a cell's runs even if seeds repeat, runs are unfinished, settings differ or scores are "
    "non-finite (a warning names them; by default such a cell is an error)"
)


def add_scored_cells_arguments(command: argparse.ArgumentParser, envs_help: str, reps_help: str) -> None:
    """The arguments of the commands that score each run of a log folder (``table``, ``compare``): which envs,
    how runs are scored (``--last``, ``--posterior``, ``--score``), ``--allow-mixed`` and the bootstrap."""
    command.add_argument("logdir")
    command.add_argument("--envs", nargs="+", help=f"{envs_help} (default: every env with runs)")
    command.add_argument("--reps", type=int, default=DEFAULT_BOOTSTRAP_REPS, help=reps_help)
    command.add_argument("--allow-mixed", action="store_true", help=ALLOW_MIXED_HELP)
    command.add_argument(
        "--last",
        type=int,
        default=1,
        help="score a run by its mean over its last N meta-tests (default 1: the final one)",
    )
    command.add_argument("--posterior", choices=POSTERIOR_ESTIMATES, help=POSTERIOR_HELP)
    command.add_argument("--score", choices=SCORES, default="return", help=SCORE_HELP)


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sb3_pearl_zoo.plots`` command line, one subcommand per figure or table."""
    description = (
        "The paper's figures and final-performance table from train.py's run folders (LOGDIR/<algo>/<env>_<n>/)."
    )
    parser = argparse.ArgumentParser(prog="python -m sb3_pearl_zoo.plots", description=description)
    commands = parser.add_subparsers(dest="command", required=True)

    def add(name: str, help_text: str, output_required: bool = True) -> argparse.ArgumentParser:
        command = commands.add_parser(name, help=help_text, description=help_text)
        command.add_argument(
            "-o", "--output", required=output_required, help="file to write (a figure: .png, .pdf, .svg)"
        )
        return command

    curves = add("curves", "meta-test return vs meta-training steps, one line per algorithm")
    curves.add_argument("logdir")
    curves.add_argument("--env", required=True, help="env id, e.g. SocialRL/Racer-v0")
    curves.add_argument("--algos", nargs="+", help="algorithm folders to draw (default: all but sac)")
    curves.add_argument("--posterior", choices=POSTERIOR_ESTIMATES, help=POSTERIOR_HELP)
    curves.add_argument("--score", choices=SCORES, default="return", help=SCORE_HELP)
    curves.add_argument("--allow-mixed", action="store_true", help=ALLOW_MIXED_HELP)
    sac = add("sac", "per-task SAC learning curve vs the PEARL variants' final returns")
    sac.add_argument("logdir")
    sac.add_argument("--env", required=True, help="env id, e.g. SocialRL/Racer-v0")
    table = add("table", "final-performance table in Markdown (printed; also written to -o)", output_required=False)
    add_scored_cells_arguments(table, "env ids of the columns", "bootstrap resamples of the IQM CI")
    table.add_argument("--paper", action="store_true", help="add the paper's number to each cell that has one")
    table.add_argument(
        "--json", metavar="FILE", help="also write the cells as JSON: {algorithm: {env id: {mean, ...}}}"
    )
    table.add_argument(
        "--also-posterior",
        metavar="ESTIMATE",
        choices=POSTERIOR_ESTIMATES,
        help="add a row per PEARL variant scored with this further z estimate (runs made with --eval-also it), "
        "e.g. mean: the paper's",
    )
    compare = add(
        "compare",
        "pairwise comparisons in Markdown (X - Y with Welch's 95 %% interval over seeds, P(X > Y) with its "
        "95 %% bootstrap interval; printed, also written to -o)",
        output_required=False,
    )
    add_scored_cells_arguments(compare, "env ids", "bootstrap resamples of the P(X > Y) interval")
    compare.add_argument(
        "--pairs",
        nargs="+",
        metavar="X:Y",
        help="algorithm pairs, e.g. rbf_pearl:mlp_pearl (default: RBF-PEARL vs PEARL and every meta-RL "
        "algorithm vs SAC-200 and the task-blind SAC, where both have runs)",
    )
    compare.add_argument("--json", metavar="FILE", help='also write the numbers as JSON: {"X vs Y": {env id: ...}}')
    compute = add("compute", "CPU minutes per run of each cell in Markdown (printed; also written to -o)", False)
    compute.add_argument("logdir")
    compute.add_argument("--envs", nargs="+", help="env ids of the columns (default: every env with runs)")
    collapse = add("collapse", "per-dimension KL and posterior variance over training, one column per run")
    collapse.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    latents = add("latents", "adapted z of the tasks, coloured by task type")
    latents.add_argument("run_dir", metavar="RUN_DIR")
    latents.add_argument("--dims", nargs=2, type=int, default=[0, 1], help="two latent dimensions (0-based)")
    latents.add_argument("--tasks", choices=TASK_SETS, default="train", help="task set (default: train)")
    latents.add_argument("--seed", type=int, default=0, help="task i explores with seed SEED + i")
    rbf = add("rbf", "the RBF Gaussians of one latent dimension with the tasks' z")
    rbf.add_argument("run_dir", metavar="RUN_DIR")
    rbf.add_argument("--dim", type=int, default=0, help="latent dimension (0-based)")
    rbf.add_argument("--tasks", choices=TASK_SETS, default="train", help="task set (default: train)")
    rbf.add_argument("--seed", type=int, default=0, help="task i explores with seed SEED + i")
    frozen = add("frozen", "runs on a frozen encoder (train.py --frozen-encoder) next to ordinary runs")
    frozen.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="log folders of the frozen and ordinary runs")
    frozen.add_argument("--env", required=True, help="env id, e.g. SocialRL/GazeControl-v0")
    ablation = add(
        "ablation",
        "final meta-test return against the values of one hyperparameter (RBF units k); "
        "prints the points, seed by seed, in Markdown",
    )
    ablation.add_argument("logdirs", nargs="+", metavar="LOGDIR", help="log folders of the runs (e.g. grid and main)")
    ablation.add_argument("--env", required=True, help="env id, e.g. SocialRL/Racer-v0")
    ablation.add_argument("--key", default="policy_kwargs.transform_units", help="dotted hyperparameter (default: k)")
    ablation.add_argument("--algo", default="rbf_pearl", help="algorithm folder (default rbf_pearl)")
    ablation.add_argument(
        "--last", type=int, default=1, help="score each run by its mean over its last N meta-tests (default 1)"
    )
    ablation.add_argument(
        "--references",
        nargs="*",
        default=list(DEFAULT_REFERENCES),
        metavar="ALGO",
        help="algorithms drawn as horizontal levels, from the same log folders "
        f"(default: {' '.join(DEFAULT_REFERENCES)}; none: --references with no value)",
    )
    trajectories = add("trajectories", "social navigation: adapted episodes for the paper's four reward weightings")
    trajectories.add_argument("run_dir", metavar="RUN_DIR")
    trajectories.add_argument("--seed", type=int, default=0, help="seed of the adaptation and the start state")
    return parser


def run_command(args: argparse.Namespace) -> Figure | str:
    """The figure or table that the parsed command line asks for (``ablation`` also prints its points)."""
    if getattr(args, "last", 1) < 1:
        raise PlotError(f"--last must be >= 1 meta-tests, got {args.last}.")
    if getattr(args, "reps", 1) < 1:
        raise PlotError(f"--reps must be >= 1, got {args.reps}.")
    if args.command == "curves":
        return curves_figure(args.logdir, args.env, args.algos, args.posterior, args.allow_mixed, args.score)
    if args.command == "sac":
        return sac_figure(args.logdir, args.env)
    if args.command == "table":
        return final_table(
            args.logdir,
            args.envs,
            args.reps,
            with_paper=args.paper,
            last=args.last,
            posterior=args.posterior,
            json_path=args.json,
            allow_mixed=args.allow_mixed,
            score=args.score,
            also_posterior=args.also_posterior,
        )
    if args.command == "compare":
        return comparison_report(
            args.logdir,
            args.envs,
            args.pairs,
            args.reps,
            last=args.last,
            posterior=args.posterior,
            json_path=args.json,
            allow_mixed=args.allow_mixed,
            score=args.score,
        )
    if args.command == "compute":
        return compute_table(args.logdir, args.envs)
    if args.command == "collapse":
        return collapse_figure(args.run_dirs)
    if args.command == "latents":
        return latents_figure(args.run_dir, args.dims, args.tasks, args.seed)
    if args.command == "frozen":
        return frozen_encoder_figure(args.logdirs, args.env)
    if args.command == "ablation":
        points, levels = ablation_scores(args.logdirs, args.env, args.key, args.algo, args.last, args.references)
        print(ablation_table(points, levels, args.key, args.algo))
        return draw_ablation(points, levels, args.env, args.key, args.algo, args.last)
    if args.command == "trajectories":
        return trajectories_figure(args.run_dir, seed=args.seed)
    return rbf_figure(args.run_dir, args.dim, args.tasks, args.seed)


def write_output(result: Figure | str, output: str | None) -> None:
    """Save a figure (format from the file name) or print a table and optionally write it."""
    if isinstance(result, str):
        print(result)
        if output is None:
            return
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        Path(output).write_text(result + "\n")
    else:
        assert output is not None
        formats = result.canvas.get_supported_filetypes()
        suffix = Path(output).suffix.lstrip(".").lower()
        if suffix not in formats:
            raise PlotError(
                f"{output}: a figure's format comes from its file name, and {suffix or 'no suffix'!r} is not one "
                f"matplotlib writes; use one of .{', .'.join(sorted(formats))}."
            )
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        result.savefig(output, dpi=150)
    print(f"Wrote {output}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point: bad input exits with status 2 and a message that names the problem."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        write_output(run_command(args), args.output)
    except PlotError as error:
        parser.error(str(error))
