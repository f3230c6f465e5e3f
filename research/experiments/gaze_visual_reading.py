"""Two readings of the gaze visual reward's t_p, measured on the reference policies (linear gaze).

ENVIRONMENTS.md defines R_vis as the sum over faces in view of ``2 - exp(-t_p)``, "t_p the number of steps since
that person was last seen, taken before this frame". The env reads it literally: a face seen in the previous
frame has t_p = 1 and earns 2 - 1/e = 1.63 per frame while it stays in view. The paper says a face that stays in
view earns "close to 1", which is t_p = 0 for a face seen in the previous frame (one step fewer throughout). The
spec's scale lines (a static head about 100, a speaker tracker about 600) decide between them only through
returns, so this probe measures both: the static head and the speaker tracker of
``research/scripts/reference_policies.py`` on the 20 meta-test tasks and the visual, audio and movement sums of
their episodes, with the env's two readings: ``visual_reading="literal"`` (the default, on which every gaze
run is trained) and ``"one_step_lower"`` (nothing else changes).

    python -m research.experiments.gaze_visual_reading --out research/results/diagnostics/gaze_visual_reading.json

It takes about a minute on one core. The returns are those of ``reference_policies.evaluate`` (one episode per
task, ``reset(seed=i)``), and "over the simplex" is the components' mean, the return expected over
Dirichlet(1, 1, 1) weights, as docs/environments.md reports it.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SocialRL/*-v0)
from research.scripts.reference_policies import N_TEST_TASKS, evaluate, gaze_tracker, still_policy
from sb3_pearl.common.tasks import derive_task_seeds

ENV_ID = "SocialRL/GazeControl-v0"
POLICIES = {"static head": still_policy, "speaker tracker": gaze_tracker}
# The results' labels (kept from the first run of this probe) and the env's visual_reading for each.
READINGS = {"literal (the env)": "literal", "t_p one step lower (the paper's)": "one_step_lower"}


def measure() -> dict[str, dict[str, dict[str, float]]]:
    """``{reading: {policy: {"return": mean over tasks, "over the simplex": ..., component sums}}}``."""
    tasks = gym.make(ENV_ID).unwrapped.sample_tasks(N_TEST_TASKS, seed=derive_task_seeds(0)[1])
    results: dict[str, dict[str, dict[str, float]]] = {}
    for label, reading in READINGS.items():
        results[label] = {}
        for name, policy in POLICIES.items():
            returns, sums = evaluate(ENV_ID, policy, tasks, env_kwargs={"visual_reading": reading})
            components = {key: float(value) for key, value in sums.items()}
            results[label][name] = {
                "return": float(returns.mean()),
                "over the simplex": float(np.mean(list(components.values()))),
                **components,
            }
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, help="write the results as JSON")
    args = parser.parse_args()
    results = measure()
    for reading, policies in results.items():
        for name, values in policies.items():
            print(f"{reading:34s} {name:16s} " + ", ".join(f"{key} {value:.1f}" for key, value in values.items()))
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
