"""Train one algorithm on one env from its YAML hyperparameters into a run folder (RL Zoo's interface).

    python train.py --algo rbf_pearl --env SocialRL/Racer-v0 --seed 0
    python train.py --algo sac200 --env SocialRL/Racer-v0 --scale paper -params gradient_steps:20
    python train.py --resume logs/rbf_pearl/SocialRL-Racer-v0_1

Hyperparameters come from ``hyperparams/<algo>.yml`` (the env's entry over ``default``, at the CPU scale
unless ``--scale paper``), then ``-params key:value`` overrides (values read as YAML; ``a.b:value`` sets
one key of a mapping such as ``policy_kwargs``). The run folder is ``LOGDIR/<algo>/<env slug>_<n>/``.
Bad input exits with status 2 and a message that names the bad value and the allowed ones.
"""

from __future__ import annotations

import argparse
import sys

import torch as th

from sb3_pearl.common.tasks import TaskProtocolError
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR, POSTERIOR_ESTIMATES
from sb3_pearl.pearl.precision import PRECISIONS
from sb3_pearl_zoo.experiment import ALGORITHMS, DEVICES, read_config, resolve_config, resume, run
from sb3_pearl_zoo.hyperparams import SCALES, ConfigError, add_overrides_argument, parse_overrides
from sb3_pearl_zoo.registry import ALGOS, ALIASES


def algorithm_list() -> str:
    """The registry's algorithms, one line each, and the old names they keep (the ``--help`` epilog)."""
    lines = [f"  {name:<14} {spec.description}" for name, spec in ALGOS.items()]
    lines += [f"  {alias:<14} old name of {target}" for alias, target in ALIASES.items()]
    return "algorithms (--algo):\n" + "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line of train.py."""
    parser = argparse.ArgumentParser(
        description=__doc__, epilog=algorithm_list(), formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", help=f"algorithm: {', '.join(ALGORITHMS)}")
    parser.add_argument("--env", help="env id, e.g. SocialRL/Racer-v0")
    parser.add_argument("--seed", type=int, help="seed of the run (default 0)")
    parser.add_argument("-n", "--n-timesteps", type=int, help="override n_timesteps of the hyperparameters")
    parser.add_argument("-f", "--log-folder", help="folder of the run folders (default logs)")
    parser.add_argument("--scale", help=f"hyperparameter scale: {', '.join(SCALES)} (default cpu)")
    parser.add_argument(
        "--eval-freq", type=int, help="meta-test every K iterations (PEARL) or evaluate every K steps (sac)"
    )
    parser.add_argument(
        "--save-freq", type=int, help="PEARL: checkpoint every K iterations (default: --eval-freq; 0: never)"
    )
    parser.add_argument("--n-explore-steps", type=int, help="meta-test exploration steps (default 200)")
    parser.add_argument(
        "--eval-posterior",
        help=f"meta-test z: {', '.join(POSTERIOR_ESTIMATES)} (default {DEFAULT_POSTERIOR}, PEARL's posterior mean; "
        "mean: the paper's mean of the per-transition means)",
    )
    parser.add_argument(
        "--eval-also",
        nargs="+",
        default=[],
        metavar="ESTIMATE",
        help="PEARL: further meta-test z estimates scored on the same exploration (saved as task_returns_<estimate>)",
    )
    add_overrides_argument(parser)
    parser.add_argument("-c", "--conf-file", help="hyperparameter file instead of hyperparams/<algo>.yml")
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        help="PEARL: precision of the gradient steps (the YAML key precision; auto: bf16 only where it is faster)",
    )
    parser.add_argument("--device", choices=DEVICES, help="torch device (default auto)")
    parser.add_argument("--progress", action="store_true", help="show a progress bar (tqdm and rich)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a killed run from its folder")
    parser.add_argument(
        "--frozen-encoder",
        metavar="RUN_DIR",
        help="PEARL: train fresh actor and critics on the (frozen) context encoder of a finished PEARL run",
    )
    parser.add_argument("--n-threads", type=int, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: logs (default)")
    return parser


# The defaults of the options that describe a run (None on the command line means "not given", so that
# --resume can tell a given option from a default one).
DEFAULTS = {
    "seed": 0,
    "scale": "cpu",
    "device": "auto",
    "log_folder": "logs",
}
# Options that only say how to train, not what: --resume takes them as given.
HOW_TO_TRAIN = ("resume", "progress", "n_threads", "verbose")


def check_resume_arguments(args: argparse.Namespace) -> None:
    """Raise a :class:`ConfigError` listing every option given with ``--resume`` that sets something other
    than what the run's ``config.yml`` holds (the run resumes as it was started; options equal to it pass)."""
    config = read_config(args.resume)
    recorded = {
        "algo": config.algo,
        "env": config.env_id,
        "seed": config.seed,
        "scale": config.scale,
        "n_timesteps": config.n_timesteps,
        "eval_freq": config.eval_freq,
        "save_freq": config.save_freq,
        "n_explore_steps": config.n_explore_steps,
        "eval_posterior": config.eval_posterior,
        "eval_also": config.eval_also,
        "device": config.device,
        "precision": config.hyperparams.get("precision"),
        "frozen_encoder": config.frozen_encoder,
    }
    differing = []
    for name, value in vars(args).items():
        if name in HOW_TO_TRAIN or value is None or value == []:
            continue
        if name in recorded and value == recorded[name]:
            continue
        option = "-params" if name == "hyperparams" else "--" + name.replace("_", "-")
        shown = " ".join(value) if isinstance(value, list) else value
        differing.append(f"{option} {shown}" + (f" (the run has {recorded[name]!r})" if name in recorded else ""))
    if differing:
        raise ConfigError(
            f"--resume continues {args.resume} with the settings of its config.yml; these options differ or "
            f"cannot change on resume: {'; '.join(differing)}. Drop them, or start a new run."
        )


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, train, and return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    command = [sys.argv[0], *(sys.argv[1:] if argv is None else argv)]
    if args.n_threads is not None:
        if args.n_threads < 1:
            parser.exit(2, f"train.py: error: --n-threads must be >= 1, got {args.n_threads}.\n")
        th.set_num_threads(args.n_threads)
    try:
        if args.resume is not None:
            check_resume_arguments(args)
            resume(args.resume, progress=args.progress, verbose=args.verbose)
            return 0
        if args.algo is None or args.env is None:
            raise ConfigError("--algo and --env are required (or --resume RUN_DIR).")
        overrides = parse_overrides(args.hyperparams)
        if args.precision is not None:
            if "precision" in overrides:
                raise ConfigError(
                    f"precision is given twice, as --precision {args.precision} and in -params "
                    f"({overrides['precision']!r}); give it once."
                )
            overrides["precision"] = args.precision
        config = resolve_config(
            args.algo,
            args.env,
            seed=DEFAULTS["seed"] if args.seed is None else args.seed,
            scale=args.scale or DEFAULTS["scale"],
            overrides=overrides,
            conf_file=args.conf_file,
            n_timesteps=args.n_timesteps,
            eval_freq=args.eval_freq,
            save_freq=args.save_freq,
            n_explore_steps=args.n_explore_steps,
            eval_posterior=args.eval_posterior,
            eval_also=args.eval_also,
            device=args.device or DEFAULTS["device"],
            frozen_encoder=args.frozen_encoder,
        )
        run(
            config,
            args.log_folder or DEFAULTS["log_folder"],
            command=command,
            progress=args.progress,
            verbose=args.verbose,
        )
    except (ConfigError, TaskProtocolError) as error:
        parser.exit(2, f"train.py: error: {error}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
