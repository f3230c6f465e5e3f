"""Shared fixtures and helpers: tiny PEARL, RL2 and MAML-PPO configurations that learn in a fraction of a second,
a trained PEARL model, and tiny train.py runs of every algorithm for the run-folder and CLI tests."""

from __future__ import annotations

import pathlib

import gymnasium as gym
import pytest
import torch as th

import envs  # noqa: F401  (registers SocialRL/*-v0)

# train.py lives at the repository root, which pytest makes importable (setup.cfg: pythonpath = .).
import train
from sb3_pearl import PEARL, IterationCallback
from sb3_pearl.maml_ppo import MAMLPPO
from sb3_pearl.rl2 import RL2
from sb3_pearl_zoo.experiment import PEARL_ALGORITHMS, resolve_config
from sb3_pearl_zoo.hyperparams import parse_overrides
from sb3_pearl_zoo.registry import canonical_name

POINT_ROBOT = "SocialRL/PointRobot-v0"  # 20-step episodes

# -- PEARL -----------------------------------------------------------------------------------------------
TINY_NETS = {"net_arch": [16, 16], "encoder_net_arch": [16]}


def tiny_pearl_kwargs(**overrides) -> dict:
    """PEARL arguments for a point-robot run of a few hundred steps."""
    kwargs = dict(
        latent_dim=2,
        n_train_tasks=4,
        n_test_tasks=2,
        n_initial_steps=40,
        n_tasks_per_iteration=2,
        n_prior_steps=20,
        n_posterior_steps=0,
        n_extra_posterior_steps=20,
        gradient_steps=4,
        meta_batch_size=2,
        batch_size=8,
        context_batch_size=5,
        seed=0,
    )
    policy_kwargs = dict(TINY_NETS, **overrides.pop("policy_kwargs", {}))
    kwargs.update(overrides)
    kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


# A few dozen steps on a benchmark env (2 tasks, 60 steps): enough to see that PEARL runs on it.
TINY_BENCHMARK_PEARL = dict(
    n_train_tasks=2,
    n_test_tasks=2,
    latent_dim=2,
    n_initial_steps=20,
    n_tasks_per_iteration=2,
    n_prior_steps=10,
    n_extra_posterior_steps=10,
    gradient_steps=2,
    batch_size=16,
    context_batch_size=8,
    meta_batch_size=2,
    seed=0,
    policy_kwargs={"net_arch": [16], "encoder_net_arch": [16]},
)


@pytest.fixture
def point_env() -> gym.Env:
    return gym.make("SocialRL/PointRobot-v0")


@pytest.fixture(scope="module")
def trained_model() -> PEARL:
    """RBF-PEARL after 600 steps, with 5 test tasks: one per test module, shared by its tests."""
    model = PEARL(
        "RBFContextPolicy",
        gym.make(POINT_ROBOT),
        **tiny_pearl_kwargs(n_test_tasks=5, policy_kwargs={"net_arch": [32, 32], "encoder_net_arch": [32]}),
    )
    model.learn(total_timesteps=600)
    return model


# -- RL2 -------------------------------------------------------------------------------------------------
TINY_RL2 = {
    "n_train_tasks": 4,
    "n_test_tasks": 2,
    "n_explore_steps": 30,
    "n_steps": 100,
    "batch_size": 50,
    "n_epochs": 2,
    "policy_kwargs": {"lstm_hidden_size": 8, "net_arch": [8]},
}


def tiny_rl2(seed: int = 0, **kwargs) -> RL2:
    return RL2("GRUPolicy", gym.make(POINT_ROBOT), seed=seed, **{**TINY_RL2, **kwargs})


# -- MAML-PPO --------------------------------------------------------------------------------------------
def tiny_maml_kwargs(**overrides) -> dict:
    """A MAML-PPO configuration whose meta-iteration is 2 tasks x (2 + 2) episodes = 160 steps."""
    kwargs = dict(
        meta_batch_size=2,
        n_inner_episodes=2,
        n_outer_episodes=2,
        n_outer_epochs=2,
        n_train_tasks=4,
        n_test_tasks=2,
        seed=0,
        policy_kwargs=dict(net_arch=[16]),
    )
    kwargs.update(overrides)
    return kwargs


def parameters_of(model: MAMLPPO) -> dict[str, th.Tensor]:
    return {name: parameter.detach().clone() for name, parameter in model.policy.named_parameters()}


@pytest.fixture
def maml_model(point_env) -> MAMLPPO:
    """An untrained MAML-PPO model of tiny_maml_kwargs() on the point robot."""
    return MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs())


# -- train.py runs ---------------------------------------------------------------------------------------
# A few hundred steps: 160 initial steps, then iterations of 80 steps with 4 gradient steps each.
TINY_PEARL = [
    "n_train_tasks:4",
    "n_test_tasks:2",
    "latent_dim:2",
    "n_initial_steps:40",
    "n_tasks_per_iteration:2",
    "n_prior_steps:20",
    "n_extra_posterior_steps:20",
    "gradient_steps:4",
    "meta_batch_size:2",
    "batch_size:8",
    "context_batch_size:5",
    "policy_kwargs.net_arch:[16, 16]",
    "policy_kwargs.encoder_net_arch:[16]",
]
TINY_SAC = [
    "n_test_tasks:2",
    "learning_starts:20",
    "batch_size:8",
    "gradient_steps:1",
    "policy_kwargs.net_arch:[16]",
]
TINY_ARGS = {
    **{algo: (["-n", "480", "--eval-freq", "2", "--n-explore-steps", "20"], TINY_PEARL) for algo in PEARL_ALGORITHMS},
    "sac200": (["-n", "60"], TINY_SAC),
    "sac": (["-n", "80", "--eval-freq", "40"], [*TINY_SAC, "first_test_tasks:2"]),
    **{
        algo: (["-n", "80", "--eval-freq", "40"], [*TINY_SAC, "n_train_tasks:3"])
        for algo in ("oracle_sac", "blind_sac")
    },
    "maml_ppo": (
        ["-n", "160", "--eval-freq", "1", "--n-explore-steps", "20"],
        [
            "n_train_tasks:4",
            "n_test_tasks:2",
            "meta_batch_size:2",
            "n_inner_episodes:1",
            "n_outer_epochs:1",
            "policy_kwargs.net_arch:[8]",
        ],
    ),
    "rl2": (
        ["-n", "80", "--eval-freq", "40", "--n-explore-steps", "20"],
        [
            "n_train_tasks:3",
            "n_test_tasks:2",
            "n_steps:40",
            "batch_size:20",
            "n_epochs:1",
            "policy_kwargs.lstm_hidden_size:8",
        ],
    ),
}


def replace_params(params: list[str], replacements: list[str]) -> list[str]:
    """``-params`` items with ``replacements`` in place of the items of the same keys (train.py refuses a key
    given twice)."""
    replaced = {item.partition(":")[0] for item in replacements}
    return [item for item in params if item.partition(":")[0] not in replaced] + list(replacements)


def train_cli(log_folder: pathlib.Path, algo: str, *extra: str) -> int:
    """train.py's main() in-process (its exit status) on the point robot with a tiny configuration.

    ``extra`` may end with ``"-params", KEY:VALUE, ...``: those items replace the tiny configuration's
    values of the same keys (train.py itself refuses a key given twice)."""
    cli_args, params = TINY_ARGS[canonical_name(algo)]
    extra_params: list[str] = []
    if "-params" in extra:
        at = extra.index("-params")
        extra, extra_params = extra[:at], list(extra[at + 1 :])
    params = replace_params(params, extra_params)
    argv = ["--algo", algo, "--env", POINT_ROBOT, "-f", str(log_folder), "-v", "0", *cli_args, *extra]
    return train.main([*argv, "-params", *params])


def tiny_config(algo: str = "vanilla_pearl", **kwargs):
    """The configuration train_cli() resolves, for the in-process API."""
    cli_args, params = TINY_ARGS[algo]
    n_timesteps = int(cli_args[1])
    eval_freq = int(cli_args[3]) if "--eval-freq" in cli_args else None
    explore = {"n_explore_steps": 20} if algo in (*PEARL_ALGORITHMS, "rl2", "maml_ppo") else {}
    return resolve_config(
        algo,
        POINT_ROBOT,
        overrides=parse_overrides(params),
        n_timesteps=n_timesteps,
        eval_freq=eval_freq,
        **explore,
        **kwargs,
    )


class CrashAfterIteration(IterationCallback):
    """Raises once the model has finished ``iteration`` iterations (after that iteration's checkpoint)."""

    def __init__(self, iteration: int):
        super().__init__()
        self.iteration = iteration

    def _on_iteration_logged(self) -> None:
        if self.model.n_iterations == self.iteration:
            raise KeyboardInterrupt("simulated kill")
