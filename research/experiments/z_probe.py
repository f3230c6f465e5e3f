"""Does the encoder's z describe held-out tasks as well as it describes training tasks it was not fitted on?

``task_inference.py`` shows whether the *policy* gains from the adapted z. This probe asks the question one
step earlier, of the *encoder* alone: how much of the task can be read back from z. For each run folder the
final model adapts z on ``--n-train-tasks`` training tasks and on all test tasks (the run's exploration
length, the chosen estimate, the meta-test's seeds), and a probe regression from z to a standardised task
description is fitted on training tasks only:

- ``train_cv``: R^2 on training tasks held out of the probe's fit (``--folds``-fold cross-validation). The
  encoder was trained on these tasks' contexts; only the probe has not seen them.
- ``test``: R^2 on the test tasks, with the probe fitted on all the training tasks. Neither the encoder
  nor the probe has seen them.

Both scores are out of the probe's sample, so ``test`` below ``train_cv`` is what the encoder loses on tasks
it was not trained on. Two probes: ridge regression (linear in z) and k-nearest-neighbour regression
(``--k`` neighbours in z, any shape). R^2 is averaged over the description's dimensions that vary across the
training tasks; with no signal, ridge scores slightly below 0 and k-NN about ``-1/k``.

Task descriptions (``--target``):

- ``encoding``: the env's ``encode_task`` vector, what the oracle SAC is told (any env with it);
- ``racer_reward_curves``: for the racer, each marker's reward as a function of the distance to it,
  ``max_j exp(-(d - mu_kj)^2 / sigma_kj)`` on ``N_CURVE_POINTS`` distances from 0 to the torus's largest: a
  description without the encoding's component slots, which jump where the reward does not.

Also reported, whatever the target: ``reidentification``, how often a task adapted a second time (other
exploration seeds) has its own first z as the nearest first z among ``REID_GROUP`` tasks (chance
``1/REID_GROUP``), on training and on test tasks. A z that labels each training task without describing the
task space re-identifies training tasks and not test tasks; a z that is a function of the task does both.

    python -m research.experiments.z_probe RUN_DIR [RUN_DIR ...] --out FILE [--n-train-tasks 200] \
        [--target encoding] [--posterior product] [--trusted]
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from envs.racer import MAX_TORUS_DISTANCE
from research.experiments.run_arguments import add_run_folder_arguments, load_final_model, run_header
from sb3_pearl import PEARL
from sb3_pearl_zoo.experiment import EVAL_SEED

PROBES = ("ridge", "knn")
TARGETS = ("encoding", "racer_reward_curves")
N_CURVE_POINTS = 50  # 0.014 apart: finer than the narrowest bump (sqrt(0.001) = 0.03)
# Tasks per re-identification group (the test set's size), and the seed offset of the second adaptation.
REID_GROUP = 20
SECOND_SEED_OFFSET = 100_000


def racer_reward_curves(task: dict) -> np.ndarray:
    """Each marker's reward against the distance to it, on ``N_CURVE_POINTS`` distances: ``(K * points,)``."""
    distances = np.linspace(0.0, MAX_TORUS_DISTANCE, N_CURVE_POINTS)
    curves = []
    for mu, sigma, count in zip(task["mu"], task["sigma"], task["n_components"], strict=True):
        bumps = np.exp(-((distances[:, None] - mu[None, :count]) ** 2) / sigma[None, :count])
        curves.append(bumps.max(axis=1))
    return np.concatenate(curves)


def describe(env, tasks: list, target: str) -> np.ndarray:
    """The tasks' descriptions for ``target``, ``(len(tasks), dims)``."""
    unwrapped = env.unwrapped
    if target == "encoding":
        if not callable(getattr(unwrapped, "encode_task", None)):
            raise SystemExit(f"{unwrapped.spec.id if unwrapped.spec else unwrapped} has no encode_task(task).")
        return np.stack([unwrapped.encode_task(task) for task in tasks]).astype(np.float64)
    if not isinstance(tasks[0], dict) or set(tasks[0]) != {"mu", "sigma", "n_components"}:
        raise SystemExit("--target racer_reward_curves needs racer tasks (dicts of mu, sigma, n_components).")
    return np.stack([racer_reward_curves(task) for task in tasks])


def adapted_z(
    model: PEARL,
    make_env,
    tasks: list,
    n_explore_steps: int,
    posterior: str,
    width: int = 20,
    first_seed: int = EVAL_SEED,
) -> np.ndarray:
    """z adapted to each task, ``(len(tasks), latent_dim)``; task ``i`` explores from seed ``first_seed + i``."""
    vec_env = DummyVecEnv([make_env for _ in range(min(width, len(tasks)))])
    zs = []
    for start in range(0, len(tasks), vec_env.num_envs):
        chunk = tasks[start : start + vec_env.num_envs]
        for index, task in enumerate(chunk):
            vec_env.env_method("set_task", task, indices=[index])
        # infer_z seeds sub-env j with seed + j: the same z as adapt(..., seed=first_seed + start + j).
        z = model.infer_z(vec_env, n_explore_steps, posterior, seed=first_seed + start)
        zs.append(z.detach().cpu().numpy()[: len(chunk)])
    vec_env.close()
    return np.concatenate(zs)


def fit_predict(probe: str, train_z: np.ndarray, train_y: np.ndarray, query_z: np.ndarray, k: int) -> np.ndarray:
    """The probe's prediction of the (standardised) task encoding at ``query_z``, fitted on the training pairs."""
    if probe == "ridge":
        design = np.hstack([train_z, np.ones((len(train_z), 1))])
        penalty = 1e-3 * np.eye(design.shape[1])
        penalty[-1, -1] = 0.0  # the intercept is not shrunk
        weights = np.linalg.solve(design.T @ design + penalty, design.T @ train_y)
        return np.hstack([query_z, np.ones((len(query_z), 1))]) @ weights
    distances = np.linalg.norm(query_z[:, None] - train_z[None], axis=-1)
    nearest = np.argsort(distances, axis=1)[:, :k]
    return train_y[nearest].mean(axis=1)


def r_squared(target: np.ndarray, prediction: np.ndarray) -> np.ndarray:
    """Per dimension 1 - SSE / SST of targets standardised on the training tasks: SST is taken about the
    training tasks' mean (0), so predicting that mean scores 0 on either task set."""
    sse = ((target - prediction) ** 2).sum(axis=0)
    sst = (target**2).sum(axis=0)
    return 1.0 - sse / np.maximum(sst, 1e-12)


def probe_scores(
    train_z: np.ndarray, train_y: np.ndarray, test_z: np.ndarray, test_y: np.ndarray, folds: int, k: int
) -> dict[str, dict[str, Any]]:
    """``{probe: {"train_cv": R^2, "test": R^2, "best_dimension": .., ...}}`` over the varying dimensions.

    ``train_cv`` and ``test`` are means over the encoding's varying dimensions; ``best_dimension`` is the one
    the probe reads best from z on held-out training tasks, with its two scores, since a small z may carry a
    few of the task's numbers rather than all of them.
    """
    varying = train_y.std(axis=0) > 1e-8
    mean, std = train_y[:, varying].mean(axis=0), train_y[:, varying].std(axis=0)
    train_y, test_y = (train_y[:, varying] - mean) / std, (test_y[:, varying] - mean) / std
    # z standardised too, on the training tasks: the ridge penalty and the k-NN distances then weigh every
    # latent dimension alike, whatever its scale.
    z_mean, z_std = train_z.mean(axis=0), np.maximum(train_z.std(axis=0), 1e-8)
    train_z, test_z = (train_z - z_mean) / z_std, (test_z - z_mean) / z_std
    fold_of = np.arange(len(train_z)) % folds
    scores = {}
    for probe in PROBES:
        held_out = np.empty_like(train_y)
        for fold in range(folds):
            inside = fold_of != fold
            held_out[~inside] = fit_predict(probe, train_z[inside], train_y[inside], train_z[~inside], k)
        test_prediction = fit_predict(probe, train_z, train_y, test_z, k)
        train_cv, test = r_squared(train_y, held_out), r_squared(test_y, test_prediction)
        best = int(np.argmax(train_cv))
        scores[probe] = {
            "train_cv": float(train_cv.mean()),
            "test": float(test.mean()),
            "best_dimension": int(np.flatnonzero(varying)[best]),
            "best_train_cv": float(train_cv[best]),
            "best_test": float(test[best]),
            "per_dimension": {
                "dimension": np.flatnonzero(varying).tolist(),
                "train_cv": train_cv.tolist(),
                "test": test.tolist(),
            },
        }
    return scores


def reidentification(first_z: np.ndarray, second_z: np.ndarray, group: int = REID_GROUP) -> float:
    """Share of tasks whose second z is nearest to their own first z, within consecutive groups of ``group``."""
    hits = []
    for start in range(0, len(first_z) - group + 1, group):
        first, second = first_z[start : start + group], second_z[start : start + group]
        nearest = np.linalg.norm(second[:, None] - first[None], axis=-1).argmin(axis=1)
        hits.extend(nearest == np.arange(group))
    return float(np.mean(hits))


def evaluate_run(
    run_dir: pathlib.Path,
    n_train_tasks: int,
    posterior: str,
    folds: int,
    k: int,
    trusted: bool,
    target: str = "encoding",
) -> dict[str, Any]:
    """z on training and test tasks, the probes' held-out R^2 on each and the re-identification rates."""
    config, env, model = load_final_model(run_dir, trusted)
    train_tasks, test_tasks = list(model.train_tasks[:n_train_tasks]), list(model.test_tasks)
    if len(train_tasks) <= folds:
        raise SystemExit(f"--n-train-tasks must exceed --folds ({folds}); the run has {len(train_tasks)} to use.")
    train_y, test_y = describe(env, train_tasks, target), describe(env, test_tasks, target)

    def adapt(tasks: list, first_seed: int) -> np.ndarray:
        return adapted_z(model, config.make_env, tasks, config.n_explore_steps, posterior, first_seed=first_seed)

    train_z, test_z = adapt(train_tasks, EVAL_SEED), adapt(test_tasks, EVAL_SEED)
    group = min(REID_GROUP, len(test_tasks))
    again_train = adapt(train_tasks, EVAL_SEED + SECOND_SEED_OFFSET)
    again_test = adapt(test_tasks, EVAL_SEED + SECOND_SEED_OFFSET)
    return {
        **run_header(config, posterior),
        "target": target,
        "n_train_tasks": len(train_tasks),
        "n_test_tasks": len(test_tasks),
        "probes": probe_scores(train_z, train_y, test_z, test_y, folds, k),
        "reidentification": {
            "group": group,
            "train": reidentification(train_z, again_train, group),
            "test": reidentification(test_z, again_test, group),
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_folder_arguments(parser)
    parser.add_argument("--n-train-tasks", type=int, default=200, help="training tasks to adapt to (default 200)")
    parser.add_argument("--target", choices=TARGETS, default="encoding", help="the task description to probe for")
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds over training tasks")
    parser.add_argument("--k", type=int, default=5, help="neighbours of the k-NN probe")
    args = parser.parse_args()
    results = {
        str(run_dir): evaluate_run(
            run_dir, args.n_train_tasks, args.posterior, args.folds, args.k, args.trusted, args.target
        )
        for run_dir in args.run_dirs
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(
        "| run | ridge: train (held out) | ridge: test | ridge, best dimension: train / test "
        "| k-NN: train (held out) | k-NN: test | k-NN, best dimension: train / test "
        "| re-identified: train / test |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for run_dir, result in results.items():
        cells = []
        for probe in PROBES:
            scores = result["probes"][probe]
            best = f"{scores['best_train_cv']:.2f} / {scores['best_test']:.2f}"
            cells.append(f"{scores['train_cv']:.2f} | {scores['test']:.2f} | {best}")
        again = result["reidentification"]
        cells.append(f"{again['train']:.2f} / {again['test']:.2f} (of {again['group']})")
        print(f"| {run_dir} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
