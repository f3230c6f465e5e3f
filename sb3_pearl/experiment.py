"""train.py's engine: resolve a run's configuration, create its folder, train, evaluate, checkpoint, resume.

A run folder ``LOGDIR/<algo>/<env slug>_<n>/`` (the env id with ``/`` replaced by ``-``; ``n`` counts up
from 1) holds ``config.yml`` (everything needed to run it again, read back with ``yaml.safe_load``),
``evaluations.npz``, ``progress.csv``, TensorBoard events, the final ``model.zip`` and, while a PEARL run
is in progress, ``checkpoint/``. The functions here are what ``train.py`` and ``sweep.py`` call.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import pathlib
import platform
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch as th
import yaml
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import envs  # noqa: F401  (registers SocialRL/*-v0)
import sb3_pearl
from sb3_pearl.callbacks import MetaEvalCallback, ProcessTimeCallback
from sb3_pearl.checkpoints import (
    CHECKPOINT_DIR,
    MODEL_FILE,
    ResumableCheckpointCallback,
)
from sb3_pearl.evaluation import DEFAULT_POSTERIOR
from sb3_pearl.hyperparams import RUN_KEYS, ConfigError, check_keys, merge, plain, read_hyperparams_file, resolve_entry
from sb3_pearl.maml_ppo import MAMLPPO, MAMLEvalCallback
from sb3_pearl.multitask_sac import (
    MULTITASK_ALGORITHMS,
    MULTITASK_DEFAULTS,
    split_multitask,
    task_sets,
    train_multitask_sac,
)
from sb3_pearl.pearl import PEARL, ContextPolicy
from sb3_pearl.pearl.pearl import POSTERIOR_ESTIMATES
from sb3_pearl.pearl.precision import cpu_model_name
from sb3_pearl.rl2 import RL2, GRUActorCriticPolicy
from sb3_pearl.rl2.training import train_rl2
from sb3_pearl.run_training import EVALUATIONS_FILE, model_file_is_complete, npz_is_complete, train_in_run_folder
from sb3_pearl.sac_baselines import EVAL_SEED, TASK_SET_DEFAULTS, meta_test_tasks, split_task_set, train_sac_baseline
from sb3_pearl.safe_storage import restore_from_zip
from sb3_pearl.task_wrappers import TaskEncodingWrapper
from sb3_pearl.tasks import TaskProtocolError, check_task_protocol
from sb3_pearl.validation import (
    CONTEXT_POLICY_RULES,
    MAML_PPO_RULES,
    PEARL_RULES,
    RL2_RULES,
    SAC_RULES,
    Rule,
    check_arguments,
)

PEARL_ALGORITHMS = ("rbf_pearl", "rbf_pearl_fp", "pearl", "vanilla_pearl")
SAC_ALGORITHMS = ("sac200", "sac")
ON_POLICY_ALGORITHMS = ("rl2", "maml_ppo")
# Algorithms that train in iterations (IterationCallback events, checkpoints at iteration ends).
ITERATIVE_ALGORITHMS = (*PEARL_ALGORITHMS, "maml_ppo")
ALGORITHMS = (*PEARL_ALGORITHMS, *SAC_ALGORITHMS, *MULTITASK_ALGORITHMS, *ON_POLICY_ALGORITHMS)
HYPERPARAMS_DIR = pathlib.Path(__file__).resolve().parents[1] / "hyperparams"
# Algorithms that share another's hyperparameter file (the oracle and the task-blind SAC differ only in
# what they observe); every other algorithm reads hyperparams/<algo>.yml.
HYPERPARAMS_FILES = {"oracle_sac": "multitask_sac", "blind_sac": "multitask_sac"}
CONFIG_FILE = "config.yml"
DEVICES = ("auto", "cpu", "cuda")
# Constructor arguments that train.py sets itself; in a hyperparameter file they are an error.
SET_BY_TRAIN_PY = {
    "env": "the env comes from --env",
    "seed": "use --seed",
    "device": "use --device",
    "verbose": "train.py logs to stdout, progress.csv and TensorBoard",
    "tensorboard_log": "TensorBoard events go into the run folder",
    "_init_setup_model": "internal",
}
# Policy arguments that the algorithm sets.
SET_BY_ALGORITHM = ("self", "observation_space", "action_space", "lr_schedule", "latent_dim", "context_dim")
CLASS_VALUED_POLICY_KWARGS = {"activation_fn": th.nn, "optimizer_class": th.optim}


@dataclasses.dataclass
class RunConfig:
    """Everything a run needs, as plain values (what ``config.yml`` stores under these names).

    :param algo: one of :data:`ALGORITHMS`.
    :param env_id: a registered gymnasium id whose env has the task protocol.
    :param seed: the run's seed.
    :param scale: ``"cpu"`` or ``"paper"``, the hyperparameter scale the values were resolved at.
    :param n_timesteps: PEARL: meta-training environment steps; SAC baselines: steps per test task.
    :param eval_freq: PEARL: iterations between meta-tests; ``sac``: steps between evaluations.
    :param save_freq: PEARL: iterations between checkpoints (0: none).
    :param hyperparams: the algorithm's constructor arguments, ``policy`` and ``policy_kwargs`` included.
    :param env_kwargs: keyword arguments of ``gym.make``.
    :param n_envs: PEARL: training envs, i.e. how many of an iteration's tasks collect side by side (one
        policy forward per step for all of them); 1 for every other algorithm. It changes the random
        streams, so it is part of what a run is.
    :param n_explore_steps: meta-test exploration steps with z from the prior.
    :param eval_posterior: the meta-test's z estimate: ``"product"`` (PEARL's posterior mean, the default),
        ``"mean"`` (the paper's), ``"sample"`` or ``"online"``, see :meth:`sb3_pearl.PEARL.infer_z_estimates`.
    :param eval_also: PEARL: further z estimates each meta-test also scores, on the same exploration and
        episodes (``evaluations.npz`` key ``task_returns_<estimate>``).
    :param device: torch device.
    :param frozen_encoder: PEARL: the run folder whose encoder this run copies and keeps frozen, or None.
    """

    algo: str
    env_id: str
    seed: int
    scale: str
    n_timesteps: int
    eval_freq: int
    save_freq: int
    hyperparams: dict[str, Any]
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    n_envs: int = 1
    n_explore_steps: int = 200
    eval_posterior: str = DEFAULT_POSTERIOR
    eval_also: list[str] = dataclasses.field(default_factory=list)
    device: str = "auto"
    frozen_encoder: str | None = None

    def make_env(self) -> gym.Env:
        """A fresh instance of the run's env."""
        return gym.make(self.env_id, **self.env_kwargs)

    def make_vec_env(self, n_envs: int) -> VecEnv:
        """``n_envs`` fresh instances of the run's env, each under a Monitor, in one DummyVecEnv (unseeded:
        the algorithm seeds it)."""
        return make_vec_env(self.env_id, n_envs=n_envs, env_kwargs=self.env_kwargs, vec_env_cls=DummyVecEnv)


# -- resolving a configuration --------------------------------------------------------------------------
def check_algo(algo: str) -> None:
    """Raise a :class:`ConfigError` unless ``algo`` is one of :data:`ALGORITHMS`."""
    if algo not in ALGORITHMS:
        raise ConfigError(f"Unknown algorithm {algo!r}; allowed: {', '.join(ALGORITHMS)}.")


def check_env_id(env_id: str) -> None:
    """Raise a :class:`ConfigError` unless ``env_id`` is a registered gymnasium id."""
    try:
        gym.spec(env_id)
    except gym.error.Error as error:
        ours = ", ".join(sorted(key for key in gym.registry if key.startswith("SocialRL/")))
        raise ConfigError(
            f"Unknown env id {env_id!r} ({error}); this package registers: {ours} (or register your own "
            "env with the task protocol)."
        ) from error


def algorithm_class(algo: str) -> type:
    """The class that trains ``algo``."""
    if algo in PEARL_ALGORITHMS:
        return PEARL
    return {"rl2": RL2, "maml_ppo": MAMLPPO}.get(algo, SAC)


def constructor_defaults(algo: str) -> dict[str, Any]:
    """The constructor arguments a hyperparameter file may set for ``algo``, with their defaults."""
    cls = algorithm_class(algo)
    # RL2 passes every RecurrentPPO argument on through **kwargs.
    classes = (cls, *cls.__mro__[1:2]) if cls is RL2 else (cls,)
    defaults = {
        name: parameter.default
        for klass in classes
        for name, parameter in inspect.signature(klass.__init__).parameters.items()
        if name not in ("self", "policy", *SET_BY_TRAIN_PY) and parameter.default is not inspect.Parameter.empty
    }
    if algo == "rl2":
        del defaults["n_explore_steps"]  # the trial's exploration is the meta-test's: --n-explore-steps
    if algo in SAC_ALGORITHMS:
        defaults.update(TASK_SET_DEFAULTS)
    if algo in MULTITASK_ALGORITHMS:
        defaults.update(MULTITASK_DEFAULTS)
    return defaults


def policy_class(algo: str, policy: Any) -> type:
    """The policy class a ``policy`` name stands for, with a clear error for unknown names."""
    aliases = algorithm_class(algo).policy_aliases
    if policy not in aliases:
        raise ConfigError(f"Unknown policy {policy!r} for {algo}; allowed: {', '.join(aliases)}.")
    cls = aliases[policy]
    # RBFContextPolicy only changes ContextPolicy's default transform; its arguments are ContextPolicy's.
    # RL2's GRU policy takes the arguments of sb3-contrib's recurrent policy, its parent.
    if algo in PEARL_ALGORITHMS:
        return ContextPolicy
    return RecurrentActorCriticPolicy if issubclass(cls, GRUActorCriticPolicy) else cls


def check_policy_kwargs(algo: str, policy: Any, policy_kwargs: Any) -> None:
    """Raise a :class:`ConfigError` for ``policy_kwargs`` that are not a mapping of the policy's arguments."""
    if not isinstance(policy_kwargs, dict):
        raise ConfigError(f"policy_kwargs must be a mapping, got {policy_kwargs!r}.")
    cls = policy_class(algo, policy)
    allowed = [name for name in inspect.signature(cls.__init__).parameters if name not in SET_BY_ALGORITHM]
    check_keys(policy_kwargs, allowed, f"policy_kwargs of {policy}")
    for key, module in CLASS_VALUED_POLICY_KWARGS.items():
        if key in policy_kwargs:
            resolve_class(module, policy_kwargs[key], key)


def resolve_class(module: Any, name: Any, key: str) -> type:
    """``torch.nn.<name>`` or ``torch.optim.<name>`` for a class named in YAML."""
    value = getattr(module, str(name), None)
    if not isinstance(value, type):
        raise ConfigError(f"{key} must name a class of {module.__name__} (e.g. ReLU, Adam), got {name!r}.")
    return value


def resolve_config(
    algo: str,
    env_id: str,
    seed: int = 0,
    scale: str = "cpu",
    overrides: dict[str, Any] | None = None,
    conf_file: str | pathlib.Path | None = None,
    n_timesteps: int | None = None,
    eval_freq: int | None = None,
    save_freq: int | None = None,
    n_explore_steps: int = 200,
    eval_posterior: str = DEFAULT_POSTERIOR,
    device: str = "auto",
    frozen_encoder: str | pathlib.Path | None = None,
    eval_also: Sequence[str] = (),
) -> RunConfig:
    """A run's configuration from ``hyperparams/<algo>.yml`` (or ``conf_file``), the scale and overrides.

    :raises ConfigError: for an unknown algorithm, env id, scale, key, policy or policy argument, an env
        without the task protocol, or values the algorithm's constructor rejects.
    """
    check_algo(algo)
    check_env_id(env_id)
    positive_int("n_explore_steps", n_explore_steps)
    if device not in DEVICES:
        raise ConfigError(f"Unknown device {device!r}; allowed: {', '.join(DEVICES)}.")
    if device.startswith("cuda") and not th.cuda.is_available():
        raise ConfigError(f"--device {device}: this machine has no CUDA device torch can use; use cpu or auto.")
    for estimate in (eval_posterior, *eval_also):
        if estimate not in POSTERIOR_ESTIMATES:
            raise ConfigError(f"Unknown posterior {estimate!r}; allowed: {', '.join(POSTERIOR_ESTIMATES)}.")
    if eval_also and algo not in PEARL_ALGORITHMS:
        raise ConfigError(f"--eval-also scores further z estimates of PEARL's meta-test; {algo} has none.")
    if eval_posterior in eval_also or len(set(eval_also)) != len(eval_also):
        raise ConfigError(
            f"--eval-also {' '.join(eval_also)}: name each estimate once, not the --eval-posterior {eval_posterior}."
        )
    default_path = HYPERPARAMS_DIR / f"{HYPERPARAMS_FILES.get(algo, algo)}.yml"
    path = pathlib.Path(conf_file) if conf_file is not None else default_path
    hyperparams = resolve_entry(read_hyperparams_file(path), env_id, scale, source=str(path))
    hyperparams = merge(hyperparams, overrides or {})
    for key, reason in SET_BY_TRAIN_PY.items():
        if key in hyperparams:
            raise ConfigError(f"{key!r} cannot be set in hyperparameters ({reason}).")
    defaults = constructor_defaults(algo)
    check_keys(hyperparams, [*RUN_KEYS, *defaults], f"the hyperparameters of {algo} for {env_id}")
    run_values = {key: hyperparams.pop(key) for key in RUN_KEYS if key in hyperparams}
    if n_timesteps is not None:
        run_values["n_timesteps"] = n_timesteps
    if eval_freq is not None:
        run_values["eval_freq"] = eval_freq
    for key in ("n_timesteps", "policy"):
        if key not in run_values:
            raise ConfigError(f"{path} sets no {key!r} for {env_id} (neither in its entry nor in 'default').")
    positive_int("n_timesteps", run_values["n_timesteps"])
    default_eval_freq = 1 if algo in ITERATIVE_ALGORITHMS else max(1, int(run_values["n_timesteps"]) // 20)
    run_values.setdefault("eval_freq", default_eval_freq)
    positive_int("eval_freq", run_values["eval_freq"])
    run_values.setdefault("n_envs", 1)
    positive_int("n_envs", run_values["n_envs"])
    if run_values["n_envs"] != 1 and algo not in PEARL_ALGORITHMS:
        raise ConfigError(
            f"n_envs (tasks collecting side by side) is a PEARL setting ({', '.join(PEARL_ALGORITHMS)}); "
            f"{algo} takes n_envs: 1 or no n_envs key."
        )
    policy_kwargs = run_values.get("policy_kwargs") or {}
    check_policy_kwargs(algo, run_values["policy"], policy_kwargs)
    env_kwargs = run_values.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"env_kwargs must be a mapping, got {env_kwargs!r}.")
    # config.yml records every constructor argument, the defaults included.
    hyperparams = {**defaults, **hyperparams, "policy": run_values["policy"], "policy_kwargs": policy_kwargs}
    if frozen_encoder is not None:
        frozen_encoder = str(check_encoder_source(algo, env_id, hyperparams, frozen_encoder))
        hyperparams["freeze_encoder"] = True
    save_freq = run_values["eval_freq"] if save_freq is None else save_freq
    if int(save_freq) != save_freq or save_freq < 0:
        raise ConfigError(f"save_freq must be an integer >= 0 (0: no checkpoints), got {save_freq!r}.")
    config = RunConfig(
        algo=algo,
        env_id=env_id,
        seed=int(seed),
        scale=scale,
        n_timesteps=int(run_values["n_timesteps"]),
        eval_freq=int(run_values["eval_freq"]),
        save_freq=int(save_freq),
        hyperparams=plain(hyperparams),
        env_kwargs=plain(env_kwargs),
        n_envs=int(run_values["n_envs"]),
        n_explore_steps=int(n_explore_steps),
        eval_posterior=eval_posterior,
        eval_also=list(eval_also),
        device=device,
        frozen_encoder=frozen_encoder,
    )
    check_constructible(config)
    return config


ENCODER_SHAPING_KEYS = ("latent_dim", "use_next_obs_in_context")


def check_encoder_source(
    algo: str, env_id: str, hyperparams: dict[str, Any], run_dir: str | pathlib.Path
) -> pathlib.Path:
    """The final model of the finished PEARL run ``run_dir``, whose encoder a ``--frozen-encoder`` run of
    ``algo`` on ``env_id`` with ``hyperparams`` copies; the encoders must have the same shape."""
    if algo not in PEARL_ALGORITHMS:
        raise ConfigError(f"--frozen-encoder trains a PEARL variant ({', '.join(PEARL_ALGORITHMS)}), not {algo}.")
    source = read_config(run_dir)
    if source.algo not in PEARL_ALGORITHMS:
        raise ConfigError(f"--frozen-encoder needs a PEARL run; {run_dir} is a {source.algo} run.")
    if source.env_id != env_id:
        raise ConfigError(f"--frozen-encoder: {run_dir} was trained on {source.env_id}, this run is on {env_id}.")
    ours = {key: hyperparams.get(key) for key in ENCODER_SHAPING_KEYS}
    ours["encoder_net_arch"] = hyperparams.get("policy_kwargs", {}).get("encoder_net_arch")
    theirs = {key: source.hyperparams.get(key) for key in ENCODER_SHAPING_KEYS}
    theirs["encoder_net_arch"] = source.hyperparams["policy_kwargs"].get("encoder_net_arch")
    if plain(ours) != plain(theirs):
        raise ConfigError(
            f"--frozen-encoder: the encoder of {run_dir} has {theirs}, this run's would have {ours}; they must match."
        )
    model_file = pathlib.Path(run_dir) / MODEL_FILE
    if not model_file.is_file():
        raise ConfigError(f"--frozen-encoder needs a finished run; {run_dir} has no {MODEL_FILE} yet.")
    return model_file


def check_constructible(config: RunConfig) -> None:
    """Raise a :class:`ConfigError` if the algorithm rejects the configuration or the env lacks the task protocol.

    The algorithm's own checks run (without building networks) before a run folder exists, so that a sweep
    reports every bad value before anything starts.
    """
    kwargs = constructor_kwargs(config)
    check_hyperparameter_values(config)
    env = make_checked_env(config)
    try:
        if config.algo in PEARL_ALGORITHMS:
            # Built whole (networks included, small), so that a bad policy argument fails here.
            PEARL(env=DummyVecEnv([lambda: env]), **kwargs)
        elif config.algo in ON_POLICY_ALGORITHMS:
            algorithm_class(config.algo)(env=env, _init_setup_model=False, **kwargs)
        elif config.algo in MULTITASK_ALGORITHMS:
            check_task_protocol(env)
            sac_kwargs, task_set = split_multitask(kwargs)
            observed = TaskEncodingWrapper(env) if config.algo == "oracle_sac" else env
            SAC(env=observed, _init_setup_model=False, **sac_kwargs)
            task_sets(config.make_env, task_set)
        else:
            check_task_protocol(env)
            sac_kwargs, task_set = split_task_set(kwargs)
            SAC(env=env, _init_setup_model=False, **sac_kwargs)
            meta_test_tasks(config.make_env, task_set)
    except TaskProtocolError as error:
        raise ConfigError(f"{config.env_id}: {error}") from error
    except (ValueError, TypeError, AssertionError) as error:
        raise ConfigError(f"{config.algo} rejects the hyperparameters for {config.env_id}: {error}") from error
    finally:
        env.close()


def hyperparameter_rules(algo: str) -> dict[str, Rule]:
    """The value rules of ``algo``'s constructor arguments (:mod:`sb3_pearl.validation`)."""
    if algo in PEARL_ALGORITHMS:
        return PEARL_RULES
    return {"rl2": RL2_RULES, "maml_ppo": MAML_PPO_RULES}.get(algo, SAC_RULES)


def check_hyperparameter_values(config: RunConfig) -> None:
    """Raise a :class:`ConfigError` naming every hyperparameter (``policy_kwargs`` of PEARL included) whose
    type or range is wrong, with the allowed values."""
    hyperparams = {key: value for key, value in config.hyperparams.items() if key not in ("policy", "policy_kwargs")}
    try:
        check_arguments(
            hyperparams,
            hyperparameter_rules(config.algo),
            defaults=constructor_defaults(config.algo),
            source=f"the hyperparameters of {config.algo}",
        )
        if config.algo in PEARL_ALGORITHMS:
            check_arguments(
                config.hyperparams["policy_kwargs"], CONTEXT_POLICY_RULES, source=f"policy_kwargs of {config.algo}"
            )
    except ValueError as error:
        raise ConfigError(str(error)) from error


def make_checked_env(config: RunConfig) -> gym.Env:
    """The run's env, or a :class:`ConfigError` naming the ``env_kwargs`` the env refuses."""
    allowed = env_arguments(config.env_id)
    if allowed is not None:
        check_keys(config.env_kwargs, allowed, f"env_kwargs of {config.env_id}")
    try:
        return config.make_env()
    except (TypeError, ValueError, AssertionError) as error:
        raise ConfigError(f"{config.env_id} refuses env_kwargs {config.env_kwargs}: {error}") from error


def env_arguments(env_id: str) -> list[str] | None:
    """The keyword arguments the env's constructor takes (None if it takes any, or cannot be inspected)."""
    entry_point = gym.spec(env_id).entry_point
    try:
        creator = gym.envs.registration.load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
        parameters = inspect.signature(creator).parameters.values()
    except (ValueError, TypeError, ImportError, AttributeError):
        return None
    if any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in parameters):
        return None
    return [parameter.name for parameter in parameters if parameter.name != "self"]


def positive_int(name: str, value: Any) -> None:
    """Raise a :class:`ConfigError` unless ``value`` is an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}.")


def constructor_kwargs(config: RunConfig) -> dict[str, Any]:
    """The constructor arguments of the run's algorithm, with YAML values turned into Python ones."""
    kwargs = dict(config.hyperparams)
    policy_kwargs = dict(kwargs.pop("policy_kwargs"))
    for key, module in CLASS_VALUED_POLICY_KWARGS.items():
        if key in policy_kwargs:
            policy_kwargs[key] = resolve_class(module, policy_kwargs[key], key)
    if "rbf_range" in policy_kwargs:
        policy_kwargs["rbf_range"] = tuple(policy_kwargs["rbf_range"])
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    kwargs["policy_kwargs"] = policy_kwargs
    if config.algo == "rl2":
        kwargs["n_explore_steps"] = config.n_explore_steps
    return kwargs


# -- run folders --------------------------------------------------------------------------------------
def env_slug(env_id: str) -> str:
    """The env id as one folder name."""
    return env_id.replace("/", "-")


def new_run_dir(log_folder: str | pathlib.Path, algo: str, env_id: str) -> pathlib.Path:
    """A new folder ``log_folder/algo/<env slug>_<n>`` with the next free ``n`` (from 1)."""
    parent = pathlib.Path(log_folder) / algo
    parent.mkdir(parents=True, exist_ok=True)
    prefix = f"{env_slug(env_id)}_"
    taken = [int(path.name[len(prefix) :]) for path in parent.glob(f"{prefix}*") if path.name[len(prefix) :].isdigit()]
    number = max(taken, default=0) + 1
    while True:
        run_dir = parent / f"{prefix}{number}"
        try:
            run_dir.mkdir()  # atomic: parallel sweep runs never share a folder
            return run_dir
        except FileExistsError:
            number += 1


def same_config(a: RunConfig, b: RunConfig) -> bool:
    """Whether two configurations describe the same run: every value equal (as the plain data config.yml
    holds) but the device, which says where a run trains, not what it is.

    A hyperparameter that one config lacks and the other holds at the constructor's default counts as
    equal: a config.yml written before that constructor argument existed describes the same run.
    """

    def identity(config: RunConfig) -> dict[str, Any]:
        data = {key: value for key, value in plain(dataclasses.asdict(config)).items() if key != "device"}
        defaults = plain(constructor_defaults(config.algo)) if config.algo in ALGORITHMS else {}
        data["hyperparams"] = {
            key: value
            for key, value in (data.get("hyperparams") or {}).items()
            if key not in defaults or value != defaults[key]
        }
        return data

    return identity(a) == identity(b)


def find_run(log_folder: str | pathlib.Path, config: RunConfig) -> pathlib.Path | None:
    """The run folder under ``log_folder`` whose ``config.yml`` holds exactly ``config``, or None.

    If several hold it (the same run started twice), the finished one with the lowest number wins, else
    the lowest number: a grid continued from here then completes the earliest attempt.
    """
    parent = pathlib.Path(log_folder) / config.algo
    prefix = f"{env_slug(config.env_id)}_"
    candidates = sorted(
        (path for path in parent.glob(f"{prefix}*") if path.name[len(prefix) :].isdigit()),
        key=lambda path: int(path.name[len(prefix) :]),
    )
    matches = [path for path in candidates if (path / CONFIG_FILE).is_file() and same_config(read_config(path), config)]
    finished = [path for path in matches if is_finished(path, config)]
    return (finished or matches or [None])[0]


def is_finished(run_dir: pathlib.Path, config: RunConfig) -> bool:
    """Whether the run in ``run_dir`` is complete: its final file whole (the model, trained for the run's
    steps, or the SAC baselines' evaluations over every task) and its evaluation log readable. A file a
    kill cut short, or an empty one, does not count, so ``--resume`` and ``sweep --continue`` take the
    run up again from its checkpoint."""
    evaluations = run_dir / EVALUATIONS_FILE
    if config.algo in SAC_ALGORITHMS:
        return npz_is_complete(evaluations, ("timesteps", "task_returns"))
    if not model_file_is_complete(run_dir / MODEL_FILE, config.n_timesteps):
        return False
    return not evaluations.exists() or npz_is_complete(evaluations, ("timesteps", "task_returns"))


def final_file(config: RunConfig) -> str:
    """The file a run writes last, whose presence marks it finished."""
    return EVALUATIONS_FILE if config.algo in SAC_ALGORITHMS else MODEL_FILE


def package_versions() -> dict[str, str]:
    """Versions of what the results depend on."""
    return {
        "sb3_pearl": sb3_pearl.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": th.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def write_config(run_dir: pathlib.Path, config: RunConfig, command: Sequence[str]) -> None:
    """``config.yml``: the resolved configuration, the command line and the package versions."""
    content = {**dataclasses.asdict(config), "command": list(command), "versions": package_versions()}
    # The plots read these two under "eval".
    content["eval"] = {
        "n_explore_steps": config.n_explore_steps,
        "posterior": config.eval_posterior,
        "also": list(config.eval_also),
    }
    write_config_content(run_dir, content)


def write_config_content(run_dir: pathlib.Path, content: dict[str, Any]) -> None:
    """Write ``config.yml`` beside and rename it into place, so that a parallel sweep run that looks for
    its cell in this log folder (find_run) never reads a half-written one."""
    partial = run_dir / f".{CONFIG_FILE}.partial"
    with partial.open("w") as file:
        yaml.safe_dump(plain(content), file, sort_keys=False)
    partial.replace(run_dir / CONFIG_FILE)


def record_resolved(run_dir: pathlib.Path, model: Any) -> None:
    """Add what the model decided at setup to ``config.yml`` under ``resolved``: PEARL's precision (what
    ``precision: auto`` became, and why) and the CPU it was decided on. The hyperparameters keep the
    requested value, so a sweep still finds the cell it asked for."""
    path = run_dir / CONFIG_FILE
    with path.open() as file:
        content = yaml.safe_load(file)
    content["resolved"] = {
        "precision": model.precision,
        "precision_reason": model.precision_reason,
        "cpu": cpu_model_name() or platform.processor() or platform.machine(),
    }
    write_config_content(run_dir, content)


def read_config(run_dir: str | pathlib.Path) -> RunConfig:
    """The :class:`RunConfig` stored in a run folder's ``config.yml``."""
    path = pathlib.Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run folder: it has no {CONFIG_FILE}.")
    with path.open() as file:
        content = yaml.safe_load(file)
    if not isinstance(content, dict):
        raise ConfigError(f"{path} does not hold a run configuration (a YAML mapping); it holds {content!r}.")
    fields = {field.name for field in dataclasses.fields(RunConfig)}
    return RunConfig(**{key: value for key, value in content.items() if key in fields})


# -- training -----------------------------------------------------------------------------------------
def train(
    config: RunConfig,
    run_dir: pathlib.Path,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
    resume: bool = False,
) -> pathlib.Path:
    """Train (or, with ``resume``, continue) the run in ``run_dir``; returns ``run_dir``."""
    callbacks = [*(callbacks or []), ProcessTimeCallback()]
    if config.algo in ITERATIVE_ALGORITHMS:
        train_iterative(config, run_dir, progress, verbose, callbacks, resume)
    else:
        common = {
            "n_timesteps": config.n_timesteps,
            "eval_freq": config.eval_freq,
            "seed": config.seed,
            "run_dir": run_dir,
            "device": config.device,
            "progress": progress,
            "verbose": verbose,
            "callbacks": callbacks,
        }
        if config.algo in SAC_ALGORITHMS:  # per-task runs resume task by task, without checkpoints
            train_sac_baseline(config.algo, config.make_env, constructor_kwargs(config), **common)
        else:
            trainer = train_rl2 if config.algo == "rl2" else functools.partial(train_multitask_sac, config.algo)
            trainer(
                config.make_env,
                constructor_kwargs(config),
                save_freq=config.save_freq,
                resume=resume,
                eval_seed=EVAL_SEED,
                **common,
            )
    return run_dir


def train_iterative(
    config: RunConfig,
    run_dir: pathlib.Path,
    progress: bool,
    verbose: int,
    callbacks: list[BaseCallback],
    resume: bool,
) -> PEARL | MAMLPPO:
    """Meta-train a PEARL variant or MAML-PPO (both iterate: collect on a few tasks, then update) with
    meta-tests every ``eval_freq`` iterations and checkpoints every ``save_freq``."""
    algorithm = MAMLPPO if config.algo == "maml_ppo" else PEARL
    env = config.make_vec_env(config.n_envs) if algorithm is PEARL else config.make_env()

    def make_model() -> PEARL | MAMLPPO:
        kwargs = constructor_kwargs(config)
        model = algorithm(env=env, seed=config.seed, device=config.device, verbose=verbose, **kwargs)
        if config.frozen_encoder is not None:
            model.load_encoder(config.frozen_encoder)
        if algorithm is PEARL:
            record_resolved(run_dir, model)
        return model

    evaluation_settings = {"n_explore_steps": config.n_explore_steps, "log_path": str(run_dir), "verbose": verbose}
    if algorithm is PEARL:
        # All test tasks side by side: the seeded meta-test's returns do not depend on the width.
        eval_width = max(1, int(config.hyperparams.get("n_test_tasks", 1)))
        evaluation = MetaEvalCallback(
            config.make_vec_env(eval_width),
            config.eval_freq,
            posterior=config.eval_posterior,
            extra_posteriors=config.eval_also,
            seed=EVAL_SEED,
            **evaluation_settings,
        )
    else:
        evaluation = MAMLEvalCallback(config.make_env(), config.eval_freq, seed=EVAL_SEED, **evaluation_settings)
    model = train_in_run_folder(
        run_dir,
        make_model=make_model,
        # PEARL.load unpickles nothing; MAML-PPO is rebuilt from the config and takes the zip's data.
        load_model=lambda path: (
            PEARL.load(path, env=env, device=config.device)
            if algorithm is PEARL
            else restore_from_zip(make_model(), path)
        ),
        evaluation=evaluation,
        make_saver=lambda rng_states, run_files: ResumableCheckpointCallback(
            run_dir / CHECKPOINT_DIR, config.save_freq, rng_states, run_files
        ),
        n_timesteps=config.n_timesteps,
        resume=resume,
        progress=progress,
        verbose=verbose,
        callbacks=callbacks,
    )
    return model


def run(
    config: RunConfig,
    log_folder: str | pathlib.Path,
    command: Sequence[str] = (),
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> pathlib.Path:
    """Create a new run folder for ``config``, write ``config.yml`` and train; returns the folder."""
    run_dir = new_run_dir(log_folder, config.algo, config.env_id)
    write_config(run_dir, config, command)
    if verbose >= 1:
        print(f"Run folder: {run_dir}")
    train(config, run_dir, progress=progress, verbose=verbose, callbacks=callbacks)
    if verbose >= 1:
        print(final_summary(config, run_dir))
    return run_dir


REFERENCES_FILE = HYPERPARAMS_DIR / "references.yml"


def reference_levels(env_id: str) -> dict[str, Any] | None:
    """The env's task-blind and oracle meta-test returns from ``hyperparams/references.yml`` (or None)."""
    if not REFERENCES_FILE.is_file():
        return None
    with REFERENCES_FILE.open() as file:
        return (yaml.safe_load(file) or {}).get(env_id)


def final_summary(config: RunConfig, run_dir: pathlib.Path) -> str:
    """One line: the run's last evaluation over its test tasks, next to the env's reference levels."""
    path = run_dir / EVALUATIONS_FILE
    if not path.is_file():
        return f"Finished: {run_dir} (no evaluation was scheduled)."
    with np.load(path) as data:
        steps, returns = int(data["timesteps"][-1]), float(data["results"][-1].mean())
        others = {name: float(data[f"task_returns_{name}"][-1].mean()) for name in config.eval_also}
    line = f"Finished: final evaluation at {steps} steps: return {returns:.2f} on the test tasks"
    if others:
        scored = ", ".join(f"{value:.2f} ({name} z)" for name, value in others.items())
        line += f" with the {config.eval_posterior} z estimate, {scored}"
    levels = reference_levels(config.env_id)
    if levels is not None:
        line += f" (task-blind {levels['task_blind']}, oracle {levels['oracle']}: {levels['source']})"
    return line + "."


def resume(
    run_dir: str | pathlib.Path,
    progress: bool = False,
    verbose: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> pathlib.Path:
    """Continue a killed run from its folder: the latest checkpoint (PEARL) or the unfinished tasks (SAC)."""
    run_dir = pathlib.Path(run_dir)
    config = read_config(run_dir)
    if is_finished(run_dir, config):
        raise ConfigError(f"{run_dir} is finished (it has its final {final_file(config)}); nothing to resume.")
    return train(config, run_dir, progress=progress, verbose=verbose, callbacks=callbacks, resume=True)


def run_or_continue(
    config: RunConfig,
    log_folder: str | pathlib.Path,
    command: Sequence[str] = (),
    verbose: int = 1,
) -> tuple[pathlib.Path, str]:
    """Make sure the run ``config`` exists finished under ``log_folder``: skip it if a finished folder
    holds it, resume an unfinished one, otherwise start it. Returns ``(run folder, "skipped" |
    "resumed" | "started")``; what ``sweep.py --continue`` does per grid cell."""
    run_dir = find_run(log_folder, config)
    if run_dir is None:
        return run(config, log_folder, command=command, verbose=verbose), "started"
    if is_finished(run_dir, config):
        return run_dir, "skipped"
    return resume(run_dir, verbose=verbose), "resumed"
