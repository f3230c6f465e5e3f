"""Meta-test finished runs with both z estimates: the paper's mean of per-transition means and PEARL's product.

Each run folder's final ``model.zip`` is adapted on its meta-test tasks (200 exploration steps with z
from the prior, the same seeds as the run's own meta-tests) and evaluated for one episode with each
estimate; the same protocol on the first 20 training tasks (product estimate) measures how much of the
return carries over from the training tasks to held-out ones. Writes a JSON file with the per-run
returns and prints a Markdown table.

    python -m research.experiments.posterior_estimates RUN_DIR [RUN_DIR ...] --out research/results/posteriors.json
"""

from __future__ import annotations

import argparse
import json
import pathlib

from sb3_pearl import PEARL, evaluate_meta
from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES
from sb3_pearl_zoo.experiment import EVAL_SEED, read_config


def evaluate_run(run_dir: pathlib.Path) -> dict:
    """Mean meta-test return of a run's final model for each posterior estimate."""
    config = read_config(run_dir)
    env = config.make_env()
    model = PEARL.load(run_dir / "model.zip", env=env, device="cpu")
    returns = {}
    for posterior in POSTERIOR_ESTIMATES:
        task_returns, _ = evaluate_meta(
            model, config.make_env(), model.test_tasks, config.n_explore_steps, posterior=posterior, seed=EVAL_SEED
        )
        returns[posterior] = float(task_returns.mean())
    train_returns, _ = evaluate_meta(
        model, config.make_env(), model.train_tasks[:20], config.n_explore_steps, posterior="product", seed=EVAL_SEED
    )
    returns["train_tasks_product"] = float(train_returns.mean())
    return {"algo": config.algo, "env_id": config.env_id, "seed": config.seed, "steps": model.num_timesteps, **returns}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="JSON file to write")
    args = parser.parse_args()
    results = {str(run_dir): evaluate_run(run_dir) for run_dir in args.run_dirs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print("| run | algo | steps | test, z = mean of means (paper) | test, z = product mean | train, product |")
    print("|---|---|---|---|---|---|")
    for run_dir, result in results.items():
        print(
            f"| {run_dir} | {result['algo']} | {result['steps']} | {result['mean']:.2f} | {result['product']:.2f} "
            f"| {result['train_tasks_product']:.2f} |"
        )


if __name__ == "__main__":
    main()
