"""Two readings of the gaze visual reward's t_p, measured on the reference policies (linear gaze).

ENVIRONMENTS.md defines R_vis as the sum over faces in view of ``2 - exp(-t_p)``, "t_p the number of steps since
that person was last seen, taken before this frame". The env reads it literally: a face seen in the previous
frame has t_p = 1 and earns 2 - 1/e = 1.63 per frame while it stays in view. The paper says a face that stays in
view earns "close to 1", which is t_p = 0 for a face seen in the previous frame (one step fewer throughout). The
spec's scale lines (a static head about 100, a speaker tracker about 600) decide between them only through
returns, so this probe measures both: the static head and the speaker tracker of
``research/scripts/reference_policies.py`` on the 20 meta-test tasks and the visual, audio and movement sums of
their episodes, with the env as it is and with the visual term's t_p one step lower (the env's
``gaze_reward_components`` wrapped for the run; nothing else changes).

    python -m research.experiments.gaze_visual_reading --out research/results/diagnostics/gaze_visual_reading.json

It takes about a minute on one core. The returns are those of ``reference_policies.evaluate`` (one episode per
task, ``reset(seed=i)``), and "over the simplex" is the components' mean, the return expected over
Dirichlet(1, 1, 1) weights, as docs/environments.md reports it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import pathlib
from collections.abc import Iterator

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers SocialRL/*-v0)
from envs import gaze_control
from research.scripts.reference_policies import N_TEST_TASKS, evaluate, gaze_tracker, still_policy
from sb3_pearl.common.tasks import derive_task_seeds

ENV_ID = "SocialRL/GazeControl-v0"
POLICIES = {"static head": still_policy, "speaker tracker": gaze_tracker}


@contextlib.contextmanager
def visual_steps_one_lower() -> Iterator[None]:
    """While active, the env's visual term reads t_p one step lower: 0 for a face seen in the previous frame."""
    literal = gaze_control.gaze_reward_components

    def paper_reading(face_in_view, steps_since_seen, *args, **kwargs):
        return literal(face_in_view, np.asarray(steps_since_seen, dtype=np.float64) - 1.0, *args, **kwargs)

    gaze_control.gaze_reward_components = paper_reading
    try:
        yield
    finally:
        gaze_control.gaze_reward_components = literal


def measure() -> dict[str, dict[str, dict[str, float]]]:
    """``{reading: {policy: {"return": mean over tasks, "over the simplex": ..., component sums}}}``."""
    tasks = gym.make(ENV_ID).unwrapped.sample_tasks(N_TEST_TASKS, seed=derive_task_seeds(0)[1])
    readings = {"literal (the env)": contextlib.nullcontext, "t_p one step lower (the paper's)": visual_steps_one_lower}
    results: dict[str, dict[str, dict[str, float]]] = {}
    for reading, context in readings.items():
        results[reading] = {}
        with context():
            for name, policy in POLICIES.items():
                returns, sums = evaluate(ENV_ID, policy, tasks)
                components = {key: float(value) for key, value in sums.items()}
                results[reading][name] = {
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
