"""The algorithm registry: every name ``train.py --algo`` takes, and what the zoo needs to know of it.

One :class:`AlgorithmSpec` per name says which class trains it, which hyperparameter file configures it,
which rules its values follow, how a configuration is checked before any run folder exists, which
trainer runs it, and which file marks a finished run. Everything that differs between the algorithms
is here; config resolution, run folders and training read it instead of branching on the name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pearl.common.task_wrappers import TaskEncodingWrapper
from sb3_pearl.common.tasks import check_task_protocol
from sb3_pearl.common.validation import MAML_PPO_RULES, PEARL_RULES, RL2_RULES, SAC_RULES, Rule
from sb3_pearl.maml_ppo import MAMLPPO
from sb3_pearl.pearl import PEARL, ContextPolicy
from sb3_pearl.rl2 import RL2, GRUActorCriticPolicy
from sb3_pearl_zoo.checkpoints import MODEL_FILE
from sb3_pearl_zoo.iterative_training import train_maml_ppo, train_pearl
from sb3_pearl_zoo.multitask_sac import MULTITASK_DEFAULTS, split_multitask, task_sets, train_multitask_sac
from sb3_pearl_zoo.rl2_training import train_rl2
from sb3_pearl_zoo.run_config import RunConfig
from sb3_pearl_zoo.run_training import EVALUATIONS_FILE
from sb3_pearl_zoo.sac_baselines import TASK_SET_DEFAULTS, meta_test_tasks, split_task_set, train_sac_baseline
from sb3_pearl_zoo.training_job import TrainingJob

# (config, env, constructor arguments) -> None: the algorithm's own checks, without building networks
# where it can; raises ValueError, TypeError or TaskProtocolError.
Check = Callable[[RunConfig, gym.Env, dict[str, Any]], None]


def check_pearl(config: RunConfig, env: gym.Env, kwargs: dict[str, Any]) -> None:
    """Built whole (networks included, small), so that a bad policy argument fails here, and asked whether
    ``n_timesteps`` reaches past the initial collection."""
    PEARL(env=DummyVecEnv([lambda: env]), **kwargs).check_learn_budget(config.n_timesteps)


def check_without_networks(algorithm: type) -> Check:
    """The constructor's checks of ``algorithm`` with ``_init_setup_model=False``."""

    def check(config: RunConfig, env: gym.Env, kwargs: dict[str, Any]) -> None:
        algorithm(env=env, _init_setup_model=False, **kwargs)

    return check


def check_multitask_sac(config: RunConfig, env: gym.Env, kwargs: dict[str, Any]) -> None:
    """SAC's checks on the env as the oracle or the task-blind SAC observes it, and the task sets."""
    check_task_protocol(env)
    sac_kwargs, task_set = split_multitask(kwargs)
    observed = TaskEncodingWrapper(env) if config.algo == "oracle_sac" else env
    SAC(env=observed, _init_setup_model=False, **sac_kwargs)
    task_sets(config.make_env, task_set)


def check_per_task_sac(config: RunConfig, env: gym.Env, kwargs: dict[str, Any]) -> None:
    """SAC's checks and the meta-test tasks the per-task SACs train on."""
    check_task_protocol(env)
    sac_kwargs, task_set = split_task_set(kwargs)
    SAC(env=env, _init_setup_model=False, **sac_kwargs)
    meta_test_tasks(config.make_env, task_set)


def pearl_policy_arguments(policy: type) -> type:
    """RBFContextPolicy only changes ContextPolicy's default transform; its arguments are ContextPolicy's."""
    return ContextPolicy


def recurrent_policy_arguments(policy: type) -> type:
    """RL2's GRU policy takes the arguments of sb3-contrib's recurrent policy, its parent."""
    return RecurrentActorCriticPolicy if issubclass(policy, GRUActorCriticPolicy) else policy


@dataclasses.dataclass(frozen=True)
class AlgorithmSpec:
    """What the zoo knows of one algorithm name.

    :param name: the name ``--algo`` takes and run folders are filed under.
    :param algorithm: the class that trains it.
    :param hyperparams_file: the stem of its file in ``hyperparams/``.
    :param rules: the value rules of its constructor arguments (:mod:`sb3_pearl.common.validation`).
    :param check: its checks of a configuration before a run folder exists.
    :param trainer: trains (or resumes) a run of it.
    :param family: ``"pearl"`` (the PEARL variants: ``n_envs``, ``--eval-also``, ``--frozen-encoder``),
        ``"maml_ppo"``, ``"rl2"``, ``"multitask_sac"`` or ``"per_task_sac"``.
    :param iterative: trains in iterations (``eval_freq`` and ``save_freq`` count iterations, the
        meta-test runs at an iteration's end), else in environment steps.
    :param final_file: the file a run writes last, whose being whole marks it finished.
    :param runner_defaults: keys the zoo reads (the task sets of the SAC baselines) with their defaults,
        beside the constructor's arguments.
    :param set_by_train_py: constructor arguments that a train.py option sets instead of the file.
    :param policy_arguments: the policy class whose constructor lists the ``policy_kwargs`` allowed.
    :param description: one line for ``--help`` and the docs.
    """

    name: str
    algorithm: type
    hyperparams_file: str
    rules: Mapping[str, Rule]
    check: Check
    trainer: Callable[[TrainingJob], Any]
    family: str
    iterative: bool = False
    final_file: str = MODEL_FILE
    runner_defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    set_by_train_py: tuple[str, ...] = ()
    policy_arguments: Callable[[type], type] = lambda policy: policy
    description: str = ""

    @property
    def is_pearl(self) -> bool:
        """Whether this is a PEARL variant (one algorithm, four policies/configs)."""
        return self.family == "pearl"

    @property
    def explores_at_meta_test(self) -> bool:
        """Whether its meta-test explores a test task before it is scored (``n_explore_steps``): PEARL,
        RL2 and MAML-PPO; the SAC baselines are scored as they are."""
        return self.family in ("pearl", "rl2", "maml_ppo")

    @property
    def unread_run_settings(self) -> tuple[str, ...]:
        """The :class:`~sb3_pearl_zoo.run_config.RunConfig` fields it never reads: the z estimates outside
        PEARL, the meta-test exploration where there is none, the checkpoint interval of the per-task
        SACs. They do not tell two of its runs apart."""
        unread = () if self.is_pearl else ("eval_posterior", "eval_also")
        if not self.explores_at_meta_test:
            unread += ("n_explore_steps",)
        if self.family == "per_task_sac":  # it resumes task by task, without checkpoints
            unread += ("save_freq",)
        return unread


def _pearl(name: str, description: str) -> AlgorithmSpec:
    return AlgorithmSpec(
        name,
        PEARL,
        name,
        PEARL_RULES,
        check_pearl,
        train_pearl,
        "pearl",
        iterative=True,
        policy_arguments=pearl_policy_arguments,
        description=description,
    )


def _sac(name: str, family: str, trainer: Callable[[TrainingJob], Any], **fields: Any) -> AlgorithmSpec:
    hyperparams_file = fields.pop("hyperparams_file", name)
    return AlgorithmSpec(name, SAC, hyperparams_file, SAC_RULES, trainer=trainer, family=family, **fields)


ALGOS: dict[str, AlgorithmSpec] = {
    spec.name: spec
    for spec in (
        _pearl("rbf_pearl", "RBF-PEARL: a trainable RBF layer lifts z before the actor and each critic (the paper)"),
        _pearl("rbf_pearl_fp", "RBF-PEARL-fp: the RBF layer with fixed centres and widths"),
        _pearl("mlp_pearl", "the paper's 'PEARL': a parameter-matched Linear + ReLU layer on z"),
        _pearl("vanilla_pearl", "PEARL itself: z goes to the actor and critics as it is"),
        _sac("sac200", "per_task_sac", train_sac_baseline, check=check_per_task_sac, final_file=EVALUATIONS_FILE,
             runner_defaults=TASK_SET_DEFAULTS, description="SAC trained from scratch on each test task for 200 steps"),
        _sac("sac", "per_task_sac", train_sac_baseline, check=check_per_task_sac, final_file=EVALUATIONS_FILE,
             runner_defaults=TASK_SET_DEFAULTS, description="SAC trained on each test task for its full budget"),
        _sac("oracle_sac", "multitask_sac", train_multitask_sac, check=check_multitask_sac,
             hyperparams_file="multitask_sac", runner_defaults=MULTITASK_DEFAULTS,
             description="SAC on the training tasks, told the task: the upper reference"),
        _sac("blind_sac", "multitask_sac", train_multitask_sac, check=check_multitask_sac,
             hyperparams_file="multitask_sac", runner_defaults=MULTITASK_DEFAULTS,
             description="SAC on the training tasks, not told the task: the line meta-RL must beat"),
        AlgorithmSpec("rl2", RL2, "rl2", RL2_RULES, check_without_networks(RL2), train_rl2, "rl2",
                      set_by_train_py=("n_explore_steps",), policy_arguments=recurrent_policy_arguments,
                      description="RL2: a GRU policy trained with PPO over trials"),
        AlgorithmSpec("maml_ppo", MAMLPPO, "maml_ppo", MAML_PPO_RULES, check_without_networks(MAMLPPO),
                      train_maml_ppo, "maml_ppo", iterative=True,
                      description="MAML with a PPO outer objective"),
    )
}  # fmt: skip

# Old names, kept for the run folders and commands that use them: name -> the registry's name.
ALIASES = {"pearl": "mlp_pearl"}
ALGORITHMS = tuple(ALGOS)


def canonical_name(name: str) -> str:
    """The registry's name of ``name`` (itself, or what an alias stands for)."""
    return ALIASES.get(name, name)


def names_of(name: str) -> tuple[str, ...]:
    """Every name a run of ``name`` may be filed under: the registry's name and its aliases."""
    canonical = canonical_name(name)
    return (canonical, *(alias for alias, target in ALIASES.items() if target == canonical))


def get_algorithm(name: str) -> AlgorithmSpec:
    """The spec of ``name`` (or of what the alias ``name`` stands for); KeyError with the allowed names."""
    try:
        return ALGOS[canonical_name(name)]
    except KeyError:
        allowed = ", ".join([*ALGOS, *(f"{alias} (= {target})" for alias, target in ALIASES.items())])
        raise KeyError(f"Unknown algorithm {name!r}; allowed: {allowed}.") from None


def names_in_family(*families: str) -> tuple[str, ...]:
    """The registry's names of the algorithms in ``families``."""
    return tuple(name for name, spec in ALGOS.items() if spec.family in families)


PEARL_ALGORITHMS = names_in_family("pearl")
