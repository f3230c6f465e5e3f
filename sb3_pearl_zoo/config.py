"""Config resolution: a run's configuration from its algorithm's hyperparameter file, the scale, the
overrides and train.py's options, with every value checked before a run folder exists."""

from __future__ import annotations

import inspect
import numbers
import pathlib
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th

from sb3_pearl.common.tasks import TaskProtocolError, check_task_protocol
from sb3_pearl.common.validation import CONTEXT_POLICY_RULES, COUNT, SIZE, check_arguments, check_value
from sb3_pearl.pearl import PEARL
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR, check_posterior_estimates
from sb3_pearl_zoo.checkpoints import MODEL_FILE
from sb3_pearl_zoo.config_file import read_config
from sb3_pearl_zoo.hyperparams import (
    DEFAULT_KEY,
    RUN_KEYS,
    SCALES,
    ConfigError,
    check_keys,
    merge,
    plain,
    read_hyperparams_file,
    resolve_entry,
)
from sb3_pearl_zoo.registry import PEARL_ALGORITHMS, AlgorithmSpec, canonical_name, get_algorithm
from sb3_pearl_zoo.run_config import DEFAULT_EXPLORE_STEPS, RunConfig

# Shipped with the package (sb3_pearl_zoo/hyperparams is the repository's hyperparams/ in a source checkout).
HYPERPARAMS_DIR = pathlib.Path(__file__).resolve().parent / "hyperparams"
DEVICES = ("auto", "cpu", "cuda")
MAX_SEED = 2**32 - 1  # numpy's seeding range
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


def check_algo(algo: str) -> AlgorithmSpec:
    """The registry's spec of ``algo``, or a :class:`ConfigError` naming the allowed algorithms."""
    try:
        return get_algorithm(algo)
    except KeyError as error:
        raise ConfigError(error.args[0]) from None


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


def check_entry_names(content: dict[str, Any], path: pathlib.Path) -> None:
    """Raise a :class:`ConfigError` if an entry of a user's hyperparameter file is neither ``default`` nor a
    registered env id: a misspelt id would otherwise be skipped, and the run train on ``default`` alone."""
    unknown = [key for key in content if key != DEFAULT_KEY and key not in gym.registry]
    if unknown:
        raise ConfigError(
            f"{path} has entries that are neither 'default' nor a registered env id: {', '.join(map(repr, unknown))}. "
            "Each entry is 'default' or an env id (gymnasium's registry: this package's SocialRL/... envs, or "
            "your own, registered before train.py reads the file)."
        )


def check_every_layer(content: dict[str, Any], path: pathlib.Path, allowed: Sequence[str], algo: str) -> None:
    """Raise a :class:`ConfigError` for an unknown key anywhere in a user's hyperparameter file, not only in
    the entry and scale this run reads: a misspelt key in the ``paper`` layer or in another env's entry
    would otherwise pass unseen until a run uses it."""
    for entry in [key for key in content if key != DEFAULT_KEY] or [DEFAULT_KEY]:
        for scale in SCALES:
            layers = resolve_entry(content, entry, scale, source=str(path))
            where = f"{path} ({entry}, {scale} scale)"
            for key, reason in SET_BY_TRAIN_PY.items():
                if key in layers:
                    raise ConfigError(f"{key!r} cannot be set in hyperparameters ({reason}); {where} sets it.")
            check_keys(layers, allowed, f"{where} for {algo}")


def constructor_defaults(algo: str) -> dict[str, Any]:
    """The constructor arguments a hyperparameter file may set for ``algo``, with their defaults (and the
    keys the zoo itself reads for it, such as the SAC baselines' task sets)."""
    spec = get_algorithm(algo)
    cls = spec.algorithm
    # RL2 passes every RecurrentPPO argument on through **kwargs.
    classes = (cls, *cls.__mro__[1:2]) if spec.family == "rl2" else (cls,)
    defaults = {
        name: parameter.default
        for klass in classes
        for name, parameter in inspect.signature(klass.__init__).parameters.items()
        if name not in ("self", "policy", *SET_BY_TRAIN_PY, *spec.set_by_train_py)
        and parameter.default is not inspect.Parameter.empty
    }
    return {**defaults, **spec.runner_defaults}


def policy_class(algo: str, policy: Any) -> type:
    """The policy class a ``policy`` name stands for, with a clear error for unknown names."""
    spec = get_algorithm(algo)
    aliases = spec.algorithm.policy_aliases
    if policy not in aliases:
        raise ConfigError(f"Unknown policy {policy!r} for {algo}; allowed: {', '.join(aliases)}.")
    return spec.policy_arguments(aliases[policy])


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


# Why an algorithm does not read a run setting, by the setting's option.
UNREAD_REASONS = {
    "eval_posterior": "--eval-posterior chooses the z estimate of PEARL's meta-test; {algo} has none",
    "n_explore_steps": "--n-explore-steps sets the meta-test exploration of PEARL, RL2 and MAML-PPO; {algo} is "
    "scored without exploring",
    "save_freq": "--save-freq sets how often a run checkpoints; {algo} keeps no checkpoints (a resumed run "
    "continues with the test tasks it has not finished)",
}


def check_read_by(spec: AlgorithmSpec, **given: Any) -> None:
    """Raise a :class:`ConfigError` for a run setting given (not None) to an algorithm that never reads it."""
    for name, value in given.items():
        if value is not None and name in spec.unread_run_settings:
            raise ConfigError(UNREAD_REASONS[name].format(algo=spec.name) + "; drop the option.")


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
    n_explore_steps: int | None = None,
    eval_posterior: str | None = None,
    device: str = "auto",
    frozen_encoder: str | pathlib.Path | None = None,
    eval_also: Sequence[str] = (),
) -> RunConfig:
    """A run's configuration from ``hyperparams/<algo>.yml`` (or ``conf_file``), the scale and overrides.

    ``n_explore_steps`` (default DEFAULT_EXPLORE_STEPS), ``eval_posterior`` (default DEFAULT_POSTERIOR),
    ``eval_also`` and ``save_freq`` (default: ``eval_freq``) are None or empty when not given; given to an
    algorithm that does not read them (a SAC's z estimate, say), they are an error.

    :raises ConfigError: for an unknown algorithm, env id, scale, key, policy or policy argument, an env
        without the task protocol, or values the algorithm's constructor rejects.
    """
    spec = check_algo(algo)
    algo = spec.name
    check_env_id(env_id)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"seed must be an integer from 0 to {MAX_SEED} (numpy's and torch's range), got {seed!r}.")
    check_read_by(spec, n_explore_steps=n_explore_steps, eval_posterior=eval_posterior, save_freq=save_freq)
    n_explore_steps = DEFAULT_EXPLORE_STEPS if n_explore_steps is None else n_explore_steps
    eval_posterior = DEFAULT_POSTERIOR if eval_posterior is None else eval_posterior
    positive_int("n_explore_steps", n_explore_steps)
    if device not in DEVICES:
        raise ConfigError(f"Unknown device {device!r}; allowed: {', '.join(DEVICES)}.")
    if device.startswith("cuda") and not th.cuda.is_available():
        raise ConfigError(f"--device {device}: this machine has no CUDA device torch can use; use cpu or auto.")
    check_posterior_estimates((eval_posterior, *eval_also), ConfigError)
    if eval_also and not spec.is_pearl:
        raise ConfigError(f"--eval-also scores further z estimates of PEARL's meta-test; {algo} has none.")
    if eval_posterior in eval_also or len(set(eval_also)) != len(eval_also):
        raise ConfigError(
            f"--eval-also {' '.join(eval_also)}: name each estimate once, not the --eval-posterior {eval_posterior}."
        )
    default_path = HYPERPARAMS_DIR / f"{spec.hyperparams_file}.yml"
    path = pathlib.Path(conf_file) if conf_file is not None else default_path
    content = read_hyperparams_file(path)
    defaults = constructor_defaults(algo)
    if conf_file is not None:
        check_entry_names(content, path)
        check_every_layer(content, path, [*RUN_KEYS, *defaults], algo)
    hyperparams = resolve_entry(content, env_id, scale, source=str(path))
    for key, given in (("n_timesteps", n_timesteps), ("eval_freq", eval_freq)):
        if given is not None and key in (overrides or {}):
            raise ConfigError(
                f"{key} is given twice, as an option ({given}) and in -params ({overrides[key]!r}); give it once."
            )
    hyperparams = merge(hyperparams, overrides or {})
    for key, reason in SET_BY_TRAIN_PY.items():
        if key in hyperparams:
            raise ConfigError(f"{key!r} cannot be set in hyperparameters ({reason}).")
    check_keys(hyperparams, [*RUN_KEYS, *defaults], f"the hyperparameters of {algo} for {env_id}")
    run_values = {key: hyperparams.pop(key) for key in RUN_KEYS if key in hyperparams}
    if n_timesteps is not None:
        run_values["n_timesteps"] = n_timesteps
    if eval_freq is not None:
        run_values["eval_freq"] = eval_freq
    for key in ("n_timesteps", "policy"):
        if key not in run_values:
            require_task_protocol(env_id)  # an env the file lacks may be one no algorithm here trains on
            raise ConfigError(f"{path} sets no {key!r} for {env_id} (neither in its entry nor in 'default').")
    positive_int("n_timesteps", run_values["n_timesteps"])
    default_eval_freq = 1 if spec.iterative else max(1, int(run_values["n_timesteps"]) // 20)
    run_values.setdefault("eval_freq", default_eval_freq)
    positive_int("eval_freq", run_values["eval_freq"])
    run_values.setdefault("n_envs", 1)
    positive_int("n_envs", run_values["n_envs"])
    if run_values["n_envs"] != 1 and not spec.is_pearl:
        raise ConfigError(
            f"n_envs (tasks collecting side by side) is a PEARL setting ({', '.join(PEARL_ALGORITHMS)}); "
            f"{algo} takes n_envs: 1 or no n_envs key."
        )
    policy_kwargs = run_values.get("policy_kwargs") or {}
    check_policy_kwargs(algo, run_values["policy"], policy_kwargs)
    if policy_kwargs.get("context_aggregation", "product") != "product" and "mean" in (eval_posterior, *eval_also):
        raise ConfigError(
            f"The meta-test estimate 'mean' averages per-transition factors, which policy_kwargs."
            f"context_aggregation: {policy_kwargs['context_aggregation']} does not have; use product, sample or "
            "online (--eval-posterior / --eval-also)."
        )
    env_kwargs = run_values.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"env_kwargs must be a mapping, got {env_kwargs!r}.")
    # config.yml records every constructor argument, the defaults included.
    hyperparams = {**defaults, **hyperparams, "policy": run_values["policy"], "policy_kwargs": policy_kwargs}
    if frozen_encoder is not None:
        frozen_encoder = str(check_encoder_source(algo, env_id, hyperparams, frozen_encoder))
        hyperparams["freeze_encoder"] = True
    save_freq = run_values["eval_freq"] if save_freq is None else save_freq
    check_value("save_freq", save_freq, COUNT, ConfigError, " (0: no checkpoints)")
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


# What makes two PEARL encoders the same: hyperparameters that shape the encoder or change how it reads its
# context (absent, each is PEARL's own default), and policy_kwargs with the value that their absence means.
ENCODER_HYPERPARAMS = ("latent_dim", "use_next_obs_in_context", "normalize_context_rewards")
ENCODER_POLICY_KWARGS = {"encoder_net_arch": None, "context_aggregation": "product"}


def encoder_settings(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The encoder settings of a PEARL run's ``hyperparams``, absent ones filled with their defaults, so that a
    run that states a default and one that leaves it out compare equal."""
    defaults = inspect.signature(PEARL).parameters
    settings = {key: hyperparams.get(key, defaults[key].default) for key in ENCODER_HYPERPARAMS}
    policy_kwargs = hyperparams.get("policy_kwargs") or {}
    settings.update({key: policy_kwargs.get(key, default) for key, default in ENCODER_POLICY_KWARGS.items()})
    return plain(settings)


def check_encoder_source(
    algo: str, env_id: str, hyperparams: dict[str, Any], run_dir: str | pathlib.Path
) -> pathlib.Path:
    """The final model of the finished PEARL run ``run_dir``, whose encoder a ``--frozen-encoder`` run of
    ``algo`` on ``env_id`` with ``hyperparams`` copies; the encoders must have the same shape."""
    if not get_algorithm(algo).is_pearl:
        raise ConfigError(f"--frozen-encoder trains a PEARL variant ({', '.join(PEARL_ALGORITHMS)}), not {algo}.")
    source = read_config(run_dir)
    if canonical_name(source.algo) not in PEARL_ALGORITHMS:
        raise ConfigError(f"--frozen-encoder needs a PEARL run; {run_dir} is a {source.algo} run.")
    if source.env_id != env_id:
        raise ConfigError(f"--frozen-encoder: {run_dir} was trained on {source.env_id}, this run is on {env_id}.")
    ours, theirs = encoder_settings(hyperparams), encoder_settings(source.hyperparams)
    if ours != theirs:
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
        get_algorithm(config.algo).check(config, env, kwargs)
    except TaskProtocolError as error:
        raise ConfigError(f"{config.env_id}: {error}") from error
    except (ValueError, TypeError, AssertionError) as error:
        raise ConfigError(f"{config.algo} rejects the hyperparameters for {config.env_id}: {error}") from error
    finally:
        env.close()


def check_hyperparameter_values(config: RunConfig) -> None:
    """Raise a :class:`ConfigError` naming every hyperparameter (``policy_kwargs`` of PEARL included) whose
    type or range is wrong, with the allowed values."""
    hyperparams = {key: value for key, value in config.hyperparams.items() if key not in ("policy", "policy_kwargs")}
    try:
        check_arguments(
            hyperparams,
            get_algorithm(config.algo).rules,
            defaults=constructor_defaults(config.algo),
            source=f"the hyperparameters of {config.algo}",
        )
        if get_algorithm(config.algo).is_pearl:
            check_arguments(
                config.hyperparams["policy_kwargs"], CONTEXT_POLICY_RULES, source=f"policy_kwargs of {config.algo}"
            )
    except ValueError as error:
        raise ConfigError(str(error)) from error


def require_task_protocol(env_id: str) -> None:
    """Raise a :class:`ConfigError` if the env ``env_id`` (default arguments) lacks the task protocol.

    An env that cannot be built here (its optional dependencies missing, say) is not checked: the caller's
    own error about it stands, and training would name the build error.
    """
    try:
        env = gym.make(env_id)
    except (ImportError, gym.error.Error, OSError, RuntimeError):
        return
    try:
        check_task_protocol(env)
    except TaskProtocolError as error:
        raise ConfigError(f"{env_id}: {error}") from error
    finally:
        env.close()


# gym.make's own keyword that every env takes in env_kwargs: the time limit of its episodes (steps).
EPISODE_LENGTH_KEY = "max_episode_steps"


def make_checked_env(config: RunConfig) -> gym.Env:
    """The run's env, or a :class:`ConfigError` naming the ``env_kwargs`` the env refuses (its constructor's
    keywords, and ``max_episode_steps``, gym.make's time limit, an integer >= 1)."""
    allowed = env_arguments(config.env_id)
    if allowed is not None:
        check_keys(config.env_kwargs, [*allowed, EPISODE_LENGTH_KEY], f"env_kwargs of {config.env_id}")
    if EPISODE_LENGTH_KEY in config.env_kwargs:
        check_value(f"env_kwargs.{EPISODE_LENGTH_KEY}", config.env_kwargs[EPISODE_LENGTH_KEY], SIZE, ConfigError)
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
    check_value(name, value, SIZE, ConfigError)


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
    for key in get_algorithm(config.algo).set_by_train_py:  # RL2's trial explores as its meta-test does
        kwargs[key] = getattr(config, key)
    return kwargs
