"""Reference returns of simple policies on the 20 meta-test tasks of every env, and docs/environments.md.

    python -m research.scripts.reference_policies

For each env: a random policy and hand-written ones (some read the env's internal state, which a learner
cannot: they bound what the observation makes possible, they are not baselines a learner must beat). Each
policy runs one episode on each of the 20 meta-test tasks, ``sample_tasks(20, seed=derive_task_seeds(0)[1])``
(task_seed 0 is PEARL's default), with ``reset(seed=i)`` for task ``i``. The script also draws one picture of
each env (docs/img/<name>.png), times the envs with benchmarks/env_speed.py and writes docs/environments.md.
It runs in about a minute, from the repository root as a module (it imports ``benchmarks.env_speed``).
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import envs
from benchmarks.env_speed import env_steps_per_second, pysocialforce_steps_per_second
from envs.racer import RacerEnv
from sb3_pearl.common.tasks import derive_task_seeds
from sb3_pearl.pearl.precision import cpu_model_name

ROOT = Path(__file__).resolve().parents[2]  # the repository root: docs/environments.md is written there

N_TEST_TASKS = 20
# Tasks that weight the components with Dirichlet(1) weights: the expected return is the components' mean.
CONVEX_WEIGHT_TASKS = ("SocialRL/GazeControl-v0", "SocialRL/SocialNavigation-v0")
TASK_SEED = 0
Policy = Callable[[gym.Env, np.ndarray, np.random.Generator], np.ndarray]


# -- policies -----------------------------------------------------------------------------------------
def random_policy(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)


def still_policy(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.zeros(env.action_space.shape, dtype=np.float32)


def point_robot_oracle(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Straight to the true goal at full speed (it reads the task)."""
    unwrapped = env.unwrapped
    return np.clip((unwrapped.get_task() - observation) / unwrapped.max_step, -1, 1).astype(np.float32)


def point_robot_task_blind(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Go to the origin, the point nearest on average to a goal drawn uniformly in the square."""
    return np.clip(-observation / env.unwrapped.max_step, -1, 1).astype(np.float32)


def racer_planner(
    turns: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0), segment: int = 5, segments: int = 2
) -> Policy:
    """Receding-horizon search: try every sequence of ``segments`` constant turns held ``segment`` steps,
    simulated with the task's reward, and take the first turn of the best (it reads the task)."""
    grids = np.meshgrid(*[np.array(turns)] * segments, indexing="ij")
    plans = np.repeat(np.stack([g.ravel() for g in grids], axis=1), segment, axis=1)  # (candidates, horizon)

    def policy(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        racer: RacerEnv = env.unwrapped
        heading = np.full(len(plans), racer._heading)
        position = np.tile(racer._position, (len(plans), 1))
        value = np.zeros(len(plans))
        for step in range(plans.shape[1]):
            heading = heading + racer.turn_rate * plans[:, step]
            position = (position + racer.speed * np.stack([np.cos(heading), np.sin(heading)], axis=1)) % 1.0
            delta = np.abs(position[:, None, :] - racer.markers[None])
            delta = np.minimum(delta, 1.0 - delta)
            distances = np.hypot(delta[..., 0], delta[..., 1])
            value += np.exp(np.square(distances[..., None] - racer._mu) * racer._neg_inv_sigma).max(-1).mean(-1)
        return np.array([plans[np.argmax(value), 0]], dtype=np.float32)

    return policy


def gaze_tracker(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Move the head toward the nearest speaking face, else the nearest face (it reads the scene state)."""
    gaze = env.unwrapped
    faces = gaze._faces[gaze._speaking] if gaze._speaking.any() else gaze._faces
    target = faces[np.argmin(np.linalg.norm(faces - gaze._head, axis=1))]
    return np.clip((target - gaze._head) / gaze.head_step, -1, 1).astype(np.float32)


def social_goal_seeker(avoid_distance: float = 2.0, slow_distance: float = 1.0, cruise: float = 0.5) -> Policy:
    """Steer toward the goal, bent away from humans within ``avoid_distance``; slow down near them.

    It cruises at ``cruise`` times the top speed (1 m/s): the velocity component costs ``exp(|v|)``, so full
    speed (2 m/s) loses more to it than it gains in goal progress on average over the tasks.
    """

    def policy(env: gym.Env, observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        nav = env.unwrapped
        to_goal = nav._goal - nav._robot_position
        desired = to_goal / (np.linalg.norm(to_goal) + 1e-9)
        away = nav._robot_position - nav._human_positions
        distances = np.linalg.norm(away, axis=1)
        near = distances < avoid_distance
        if near.any():
            push = away[near] / distances[near, None] * (avoid_distance / distances[near] - 1.0)[:, None]
            desired = desired + push.sum(axis=0)
        error = (math.atan2(desired[1], desired[0]) - nav._robot_heading + math.pi) % (2 * math.pi) - math.pi
        angular = np.clip(error / (nav.max_velocities[0] * nav.time_step), -1, 1)
        speed = cruise * np.clip((distances.min() - slow_distance) / slow_distance, 0.2, 1.0) * max(math.cos(error), 0)
        return np.array([angular, speed], dtype=np.float32)

    return policy


# env id -> (picture name, {policy name: policy}); the last policy also draws the picture.
REFERENCE_POLICIES: dict[str, tuple[str, dict[str, Policy]]] = {
    "SocialRL/PointRobot-v0": (
        "point_robot",
        {"random": random_policy, "task-blind (to the origin)": point_robot_task_blind, "oracle": point_robot_oracle},
    ),
    "SocialRL/Racer-v0": ("racer", {"random": random_policy, "planner (knows the task)": racer_planner()}),
    "SocialRL/GazeControl-v0": (
        "gaze_control",
        {"random": random_policy, "static head": still_policy, "speaker tracker": gaze_tracker},
    ),
    "SocialRL/GazeControlNonLinear-v0": (
        "gaze_control_nonlinear",
        {"random": random_policy, "static head": still_policy, "speaker tracker": gaze_tracker},
    ),
    "SocialRL/SocialNavigation-v0": (
        "social_navigation",
        {"random": random_policy, "static robot": still_policy, "goal seeker with avoidance": social_goal_seeker()},
    ),
}


# Envs whose hand-written policies do not read the task: the better of them on each task is what a policy that
# knows the task earns by choosing between them, a floor for what task inference is worth there.
TASK_AWARE_CHOICES = {
    "SocialRL/GazeControl-v0": ("static head", "speaker tracker"),
    "SocialRL/GazeControlNonLinear-v0": ("static head", "speaker tracker"),
    "SocialRL/SocialNavigation-v0": ("static robot", "goal seeker with avoidance"),
}


def task_aware_choice(returns: dict[str, np.ndarray]) -> np.ndarray:
    """Per task, the highest of the policies' returns on it (all arrays over the same tasks)."""
    if len({len(values) for values in returns.values()}) != 1:
        raise ValueError(
            f"the policies' returns cover different numbers of tasks: { {k: len(v) for k, v in returns.items()} }"
        )
    return np.max(np.stack(list(returns.values())), axis=0)


def evaluate(
    env_id: str, policy: Policy, tasks: list, env_kwargs: dict | None = None
) -> tuple[np.ndarray, dict[str, float]]:
    """One episode per task; returns the episode returns and the mean per-episode sum of each component.

    ``env_kwargs`` go to ``gym.make`` (the env's constructor arguments, e.g. gaze's ``visual_reading``).
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    rng = np.random.default_rng(0)
    returns, component_sums = [], {}
    for index, task in enumerate(tasks):
        env.unwrapped.set_task(task)
        observation, _ = env.reset(seed=index)
        episode_return, done = 0.0, False
        while not done:
            observation, reward, terminated, truncated, info = env.step(policy(env, observation, rng))
            episode_return += reward
            for name, value in info["reward_components"].items():
                component_sums[name] = component_sums.get(name, 0.0) + np.asarray(value, dtype=float) / len(tasks)
            done = terminated or truncated
        returns.append(episode_return)
    return np.array(returns), component_sums


def format_components(sums: dict[str, np.ndarray], convex_weights: bool) -> str:
    """Component sums as text; for convex-weight tasks also their mean, the return expected over the simplex."""
    text = ", ".join(f"{name} {np.round(value, 1).tolist()}" for name, value in sums.items())
    if convex_weights:
        text += f"; mean over simplex weights {np.mean([float(v) for v in sums.values()]):.1f}"
    return text


def draw(env_id: str, policy: Policy, task, path: Path, steps: int = 60) -> None:
    """Save the scene after ``steps`` steps of ``policy`` on ``task``."""
    import matplotlib.pyplot as plt

    env = gym.make(env_id, render_mode="rgb_array")
    env.unwrapped.set_task(task)
    observation, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        observation, *_ = env.step(policy(env, observation, rng))
    plt.imsave(path, env.render())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", type=Path, default=ROOT / "docs" / "environments.md")
    parser.add_argument("--benchmark-steps", type=int, default=20_000)
    args = parser.parse_args()
    image_dir = args.output.parent / "img"
    image_dir.mkdir(parents=True, exist_ok=True)
    test_seed = derive_task_seeds(TASK_SEED)[1]

    rows, components = [], []
    for env_id, (picture, policies) in REFERENCE_POLICIES.items():
        tasks = gym.make(env_id).unwrapped.sample_tasks(N_TEST_TASKS, seed=test_seed)
        per_task = {}
        for name, policy in policies.items():
            start = time.perf_counter()
            returns, sums = evaluate(env_id, policy, tasks)
            per_task[name] = returns
            rows.append(f"| `{env_id}` | {name} | {returns.mean():.1f} ± {returns.std():.1f} |")
            convex = env_id in CONVEX_WEIGHT_TASKS
            components.append(f"| `{env_id}` | {name} | {format_components(sums, convex)} |")
            elapsed = time.perf_counter() - start
            print(f"{env_id:34s} {name:28s} {returns.mean():9.1f} ± {returns.std():7.1f}  ({elapsed:.1f} s)")
        if env_id in TASK_AWARE_CHOICES:
            names = TASK_AWARE_CHOICES[env_id]
            best = task_aware_choice({name: per_task[name] for name in names})
            rows.append(
                f"| `{env_id}` | the better of {' and '.join(names)} per task | {best.mean():.1f} ± {best.std():.1f} |"
            )
        draw(env_id, list(policies.values())[-1], tasks[0], image_dir / f"{picture}.png")

    speeds = [
        f"| `{env_id}` | {env_steps_per_second(env_id, args.benchmark_steps):,.0f} |"
        for env_id in sorted(envs._ENVIRONMENTS)
    ]
    try:
        comparison = pysocialforce_steps_per_second(5_000)
        speeds += [f"| {label} | {rate:,.0f} |" for label, rate in comparison.items()]
    except ImportError:
        speeds.append("| pysocialforce | not installed |")
    cpu = cpu_model_name() or platform.machine()  # speeds differ several-fold between CPU kinds
    machine = f"{cpu}, {platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}"
    text = TEMPLATE.format(
        returns="\n".join(rows),
        components="\n".join(components),
        speeds="\n".join(speeds),
        machine=machine,
        pictures="\n".join(f"![{env_id}](img/{picture}.png)" for env_id, (picture, _) in REFERENCE_POLICIES.items()),
    )
    args.output.write_text(text)
    print(f"wrote {args.output}")


TEMPLATE = """# Environments

Generated by `python -m research.scripts.reference_policies` (do not edit by hand; edit the template in that script).
The specification, with every constant, is `ENVIRONMENTS.md`; each env's class docstring documents its
observation, action, reward, episode end and arguments. All envs register on `import envs`:

| id | class | episode steps |
|---|---|---|
| `SocialRL/PointRobot-v0` | `envs.point_robot.PointRobotEnv` | 20 |
| `SocialRL/Racer-v0` | `envs.racer.RacerEnv` | 200 |
| `SocialRL/GazeControl-v0` | `envs.gaze_control.GazeControlEnv` (linear tasks) | 1000 |
| `SocialRL/GazeControlNonLinear-v0` | `envs.gaze_control.GazeControlNonLinearEnv` (MLP tasks) | 1000 |
| `SocialRL/SocialNavigation-v0` | `envs.social_navigation.SocialNavigationEnv` | 500 |

## Reference returns

One episode on each of the 20 meta-test tasks (`sample_tasks(20, seed=derive_task_seeds(0)[1])`),
`reset(seed=i)` for task `i`; mean ± standard deviation over the tasks. The hand-written policies other
than "random", "static" and "task-blind" read the env's internal state (the task or the people), so they
show what the scene allows rather than what a learner observes. "The better of A and B per task" picks, on
each task, whichever of the two policies returns more there: what knowing the task is worth to a policy that
only chooses between them (neither reads the task).

| env | policy | return |
|---|---|---|
{returns}

Mean per-episode sums of the raw reward components (`info["reward_components"]`; vectors per marker for
the racer), same episodes. For the convex-weight task families the mean of the component sums is the
return expected over the whole task distribution, a steadier number than the 20-task mean:

| env | policy | components |
|---|---|---|
{components}

### Against the expected scales (ENVIRONMENTS.md "Scale" lines)

- **Racer**: random about 45-50 and a task-aware planner about 110 are expected; see the table. The
  planner is a receding-horizon search over two segments of five steps of constant turn.
- **Gaze control**: a static head about 100 and speaker tracking about 600 are expected. Our static head
  earns about 130 on the 20 tasks (about 150 expected over the task distribution), close to 100; the
  tracker earns about 900, well above 600. Every component matches the specification on hand-built
  states (tests/test_envs_gaze.py). The gap is the visual term's t_p, read literally ("steps since that
  person was last seen, taken before this frame"): a face seen in the previous frame has t_p = 1 and earns
  2 - 1/e = 1.63 per frame in view, where the paper says a face that stays in view earns "close to 1". With
  t_p one step lower the same policies score 69 and 604 on the 20 tasks (79 and 617 over the task
  distribution), near the spec's 100 and 600 (`python -m research.experiments.gaze_visual_reading --out
  research/results/diagnostics/gaze_visual_reading.json`). The env keeps the literal reading, on which every
  gaze run so far was trained; which one the spec means is open. (For non-linear tasks the random MLPs
  rescale and flip the components, so no hand-written policy is good on average there.)
- **Social navigation**: a static robot about 230 is expected; ours earns about 3 on the 20 tasks and
  about 77 expected over the task distribution (the 20-task mean is noisy: the social term is unbounded
  and the weights vary). The component sums explain the gap: goal and social are positive (social about
  +1.9 per step: the nearest human is usually 3-4 m away), but approach (a minimum over the five humans,
  -1 for a human with its back to the robot) and velocity (a minimum, -1 for a human looking straight at a
  still robot) cost about -0.8 and -0.6 per step, since with five walking humans one is nearly always
  facing away and one often faces the robot. 230 needs these two terms near zero. Each formula is tested
  on hand-built angles (tests/test_envs_social_navigation.py); the expected scale looks inconsistent with
  the specified min-over-humans approach and velocity terms, and we report it rather than change the
  formulas. The goal seeker cruises at 1 m/s because the velocity term grows as exp(|v|).

## Hand-built states (for tests and analysis)

- Racer: `RacerEnv.set_state(position, heading)`; pure `racer_reward(distances, mu, sigma)` and
  `torus_distance(a, b)`.
- Gaze: `place_people(faces, scales, speaking, steps_since_seen, head)` (``steps_since_seen`` as the next
  step counts it); pure `gaze_reward_components(face_in_view, steps_since_seen, speaking, movement)`.
- Social navigation: `place_agents(robot_position, robot_heading, human_positions, ...)` and
  `reward_components()`; pure `social_navigation_reward_components(...)`; the forces are plain functions
  in `envs.social_force`.

## Decisions beyond the specification

- Racer: a task is `{{"mu", "sigma"}}` of shape (3, 2) plus `"n_components"` (3,); unused entries are
  ignored. The reward divides by sigma as written (no factor 2). Heading RBFs have the spacing as their
  standard deviation.
- Gaze: the head starts at the scene centre; faces in view at reset count as seen at step 0; the
  speaking chain starts in its stationary distribution (1/6 speaking); walkers turn back at the sides of
  the face band; a face is in view when it lies strictly inside the FOV rectangle; the head position in
  the observation is in scene units. Order within a step: move the head, move and update the people,
  then observe and score the new frame.
- Social navigation: humans start at rest, heading to their first goals, with goals drawn 0.5 m from the
  walls; the repulsion ellipse of a human stretches along its desired direction (as in pysocialforce), the
  robot's along its direction of motion; the ellipse horizon is the time step. Order within a step: the
  humans react to the robot's current motion, then the robot moves, then the components are computed; a
  reached robot goal is redrawn after the reward. Distances in the components are centre to centre.
  The observation comes raw (32 values in metres, m/s and radians, the default) or, with
  `observation="scaled"`, as 38 values in [-1, 1] with every heading as (cos, sin); the hyperparameter
  files train on the scaled one, because SAC learns to reach goals from it and not from the raw one
  (`research/experiments/nav_sac_probe.py`, results in `research/results/diagnostics/nav_probe/`).

## Pictures

Each after 60 steps of the env's last policy above on the first meta-test task. Gaze: people as
skeletons with their 18 landmarks (red bodies and a red ring: speaking), faces, and the field of view in
blue. Social navigation: room, humans (red, with headings and their 1.2 m comfort rings), robot (blue,
with heading), its goal (green) in the goal strip. Racer: the three markers and, for the task, the
preferred-distance rings (a thin line at mu and the band where that bump exceeds half its peak),
wrapped around the torus; the car in black.

{pictures}

## Speed

Random actions through `gym.make` (default wrappers), one process, resets included; the actions are
drawn up front so that the sampler is not timed. Targets: racer and point robot >= 20,000 steps/s, gaze and
social navigation >= 5,000 steps/s. Command: `python benchmarks/env_speed.py --pysocialforce` (the numbers
below were written by this script, which calls the same functions; {machine};
2 cores shared with other work, so expect 20-30 % noise between runs).

| env | steps/s |
|---|---|
{speeds}

## Social force humans: pysocialforce or our own?

We evaluated `pysocialforce` 1.1.2 (`pip install pysocialforce`; it pulls numba, llvmlite, scipy, toml)
for the humans of social navigation and wrote our own vectorised model, `envs/social_force.py`, instead:

- **The Helbing-Molnar forces are not what it runs.** Its `Simulator` uses a desired force, the
  Moussaïd-style `SocialForce` (factor 5.1, lambda 2, gamma 0.35) and an `ObstacleForce`; the
  Helbing-Molnar `PedRepulsiveForce` (V0 = 2.1, sigma = 0.3, 100 degree field of view, weight 0.5) is
  commented out of the force list, and enabling it crashes: `PedPedPotential.grad_r_ab` passes the
  `(directions, distances)` tuple of `desired_directions` where it needs the directions.
- **Speed.** With 6 agents (5 humans and the robot) and dt = 0.1 s, its simulator alone runs at
  8,500-11,000 steps/s without walls and 1,500-2,000 with the four walls (ranges over our runs; its
  `ObstacleForce` loops over people in Python over wall points sampled every 10 cm), below the 5,000
  steps/s target for the whole env; see the table above. Our model does a full crowd step, walls
  included, at 10,000-16,000 steps/s on the same machine.
- **The robot as an agent.** Possible only by adding it as a pedestrian and overwriting its state each
  step (its goal and desired speed then also drive a force we would have to cancel).
- **People that keep walking.** Goals are fixed: a pedestrian within 0.5 m of its goal stops for good;
  new goals need writes into its state array. In our evaluation run, all six agents had stopped after
  100 s of simulated time.
- **Other costs.** It appends a copy of the state to a history list every step (unbounded memory over
  millions of training steps), and importing it sets its `root` logger to DEBUG (numba's compile logs
  flood the output) and creates `file.log` in the working directory.

`envs/social_force.py` implements the same model with an analytic gradient of the Helbing-Molnar
ellipse potential, the field-of-view weight, exponential wall repulsion, speed capping at 1.3 x the
desired speed, and the robot as an extra repelling agent. `tests/test_envs_social_navigation.py` checks
its pair forces (to 1e-6, against central differences of pysocialforce's own `PedPedPotential`), its
field-of-view weights (exactly, against `FieldOfView`) and its wall forces (against `PedSpacePotential`)
on the same states; those tests are skipped when pysocialforce is not installed
(`pytest.importorskip`). The ellipse's time horizon is the simulation step (0.1 s), as in pysocialforce
(`interaction_horizon`, a constructor keyword).
"""


if __name__ == "__main__":
    main()
