"""The hyperparameter files and their loader: layers, overrides, validation and cross-file consistency."""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np
import pytest
import yaml

from envs import ENV_IDS
from sb3_pearl_zoo.experiment import (
    ALGORITHMS,
    ALGOS,
    HYPERPARAMS_DIR,
    PEARL_ALGORITHMS,
    REFERENCES_FILE,
    final_summary,
    reference_levels,
    resolve_config,
)
from sb3_pearl_zoo.hyperparams import ConfigError, merge, parse_grid, parse_overrides, resolve_entry

# The paper's per-family settings (ENVIRONMENTS.md section 5): latent d, RBF units k, meta-training steps.
PAPER_SETTINGS = {
    "SocialRL/GazeControl-v0": (3, 9, 1_600_000),
    "SocialRL/GazeControlNonLinear-v0": (3, 9, 1_800_000),
    "SocialRL/SocialNavigation-v0": (5, 5, 6_000_000),
    "SocialRL/Racer-v0": (3, 9, 1_100_000),
}
PEARL_CODE_DEFAULTS = {
    "meta_batch_size": 16,
    "batch_size": 256,
    "context_batch_size": 100,
    "kl_lambda": 0.1,
    "n_initial_steps": 2000,
    "n_tasks_per_iteration": 5,
    "n_prior_steps": 400,
    "n_posterior_steps": 0,
    "n_extra_posterior_steps": 600,
    "gradient_steps": 2000,
}
# What distinguishes the four PEARL variants; everything else must be identical.
VARIANT_KEYS = {"policy"}
VARIANT_POLICY_KWARGS = {"latent_transform", "rbf_trainable", "rbf_range", "transform_units"}


def test_layers_replace_in_order_and_merge_mappings():
    content = {
        "default": {"a": 1, "b": 1, "kw": {"x": 1, "y": 1}, "paper": {"a": 2, "kw": {"x": 2}}},
        "Env-v0": {"b": 3, "kw": {"y": 3}, "paper": {"b": 4}},
    }
    assert resolve_entry(content, "Env-v0", "cpu") == {"a": 1, "b": 3, "kw": {"x": 1, "y": 3}}
    assert resolve_entry(content, "Env-v0", "paper") == {"a": 2, "b": 4, "kw": {"x": 2, "y": 3}}
    assert resolve_entry(content, "Other-v0", "cpu") == {"a": 1, "b": 1, "kw": {"x": 1, "y": 1}}


def test_unknown_scale_and_missing_entry_are_errors():
    with pytest.raises(ConfigError, match="Unknown scale 'huge'; allowed: cpu, paper"):
        resolve_entry({"default": {}}, "Env-v0", "huge")
    with pytest.raises(ConfigError, match="no entry for 'Env-v0' and no 'default'; env ids in it: A-v0"):
        resolve_entry({"A-v0": {}}, "Env-v0", "cpu")


def test_overrides_read_values_as_yaml_and_nest_with_dots():
    overrides = parse_overrides(["kl_lambda:0.01", "policy_kwargs.n_rbf:12", "policy_kwargs.net_arch:[8, 8]", "x:abc"])
    assert overrides == {"kl_lambda": 0.01, "policy_kwargs": {"n_rbf": 12, "net_arch": [8, 8]}, "x": "abc"}
    assert merge({"policy_kwargs": {"n_rbf": 9, "rbf_trainable": True}}, overrides)["policy_kwargs"] == {
        "n_rbf": 12,
        "rbf_trainable": True,
        "net_arch": [8, 8],
    }


@pytest.mark.parametrize("item", ["no_colon", ":value", "key:[unclosed"])
def test_bad_override_items_are_errors(item):
    with pytest.raises(ConfigError, match="-params"):
        parse_overrides([item])


@pytest.mark.parametrize(
    "items",
    [
        ["kl_lambda:0.1", "kl_lambda:0.2"],
        ["policy_kwargs.n_rbf:3", "policy_kwargs.n_rbf:5"],
        ["policy_kwargs.n_rbf:3", "policy_kwargs:{n_rbf: 5}"],
    ],
)
def test_a_key_given_twice_is_an_error_not_a_silent_override(items):
    with pytest.raises(ConfigError, match=r"given twice in -params/--grid .*give each key once"):
        parse_overrides(items)


@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_every_file_resolves_for_every_env(algo, scale):
    for env_id in ENV_IDS:
        config = resolve_config(algo, env_id, scale=scale)
        assert config.n_timesteps >= 1 and config.eval_freq >= 1
        # config.yml must be plain YAML.
        assert yaml.safe_load(yaml.safe_dump(config.hyperparams)) == config.hyperparams


def _comparable(config) -> tuple[dict, dict]:
    hyperparams = {key: value for key, value in config.hyperparams.items() if key not in VARIANT_KEYS}
    policy_kwargs = hyperparams.pop("policy_kwargs")
    return hyperparams, {key: value for key, value in policy_kwargs.items() if key not in VARIANT_POLICY_KWARGS}


@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_pearl_variants_differ_only_in_their_latent_transform(scale):
    for env_id in ENV_IDS:
        reference = resolve_config("rbf_pearl", env_id, scale=scale)
        for algo in PEARL_ALGORITHMS:
            config = resolve_config(algo, env_id, scale=scale)
            assert _comparable(config) == _comparable(reference), (algo, env_id)
            assert (config.n_timesteps, config.eval_freq) == (reference.n_timesteps, reference.eval_freq)
        # The parameter-matched PEARL lifts z to as many features as the RBF layer: the same k.
        units = reference.hyperparams["policy_kwargs"].get("transform_units", 9)
        mlp_kwargs = resolve_config("mlp_pearl", env_id, scale=scale).hyperparams["policy_kwargs"]
        assert mlp_kwargs.get("transform_units", 9) == units
        assert "n_rbf" not in mlp_kwargs  # the files use the current name


def test_variant_policies():
    kwargs = {algo: resolve_config(algo, "SocialRL/Racer-v0").hyperparams for algo in PEARL_ALGORITHMS}
    assert kwargs["rbf_pearl"]["policy"] == kwargs["rbf_pearl_fp"]["policy"] == "RBFContextPolicy"
    assert kwargs["rbf_pearl"]["policy_kwargs"]["rbf_trainable"] is True
    assert kwargs["rbf_pearl_fp"]["policy_kwargs"]["rbf_trainable"] is False
    assert kwargs["mlp_pearl"]["policy_kwargs"]["latent_transform"] == "mlp"
    assert kwargs["vanilla_pearl"]["policy_kwargs"]["latent_transform"] == "identity"


@pytest.mark.parametrize("env_id", sorted(PAPER_SETTINGS))
def test_paper_scale_matches_the_paper(env_id):
    latent_dim, n_rbf, n_timesteps = PAPER_SETTINGS[env_id]
    config = resolve_config("rbf_pearl", env_id, scale="paper")
    hyperparams = config.hyperparams
    assert config.n_timesteps == n_timesteps
    assert hyperparams["latent_dim"] == latent_dim
    assert hyperparams["policy_kwargs"].get("transform_units", 9) == n_rbf
    assert "n_rbf" not in hyperparams["policy_kwargs"]
    assert (hyperparams["n_train_tasks"], hyperparams["n_test_tasks"]) == (100, 20)
    assert hyperparams["policy_kwargs"]["net_arch"] == [300, 300, 300]
    assert hyperparams["policy_kwargs"]["encoder_net_arch"] == [200, 200, 200]
    # The original PEARL code's defaults where the paper is silent; an env's cpu-scale entry must not leak
    # into the paper scale (its cpu keys sit above default.paper in the layering).
    for key, value in PEARL_CODE_DEFAULTS.items():
        assert hyperparams[key] == value, key


def steps_per_iteration(pearl: dict) -> int:
    """Environment steps PEARL collects per iteration."""
    return pearl["n_tasks_per_iteration"] * (
        pearl["n_prior_steps"] + pearl["n_posterior_steps"] + pearl["n_extra_posterior_steps"]
    )


@pytest.mark.parametrize("algo", ["sac", "oracle_sac"])
@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_sac_has_pearls_gradient_steps_per_env_step(algo, scale):
    for env_id in ENV_IDS:
        pearl = resolve_config("rbf_pearl", env_id, scale=scale).hyperparams
        sac = resolve_config(algo, env_id, scale=scale).hyperparams
        ratio = pearl["gradient_steps"] / steps_per_iteration(pearl)
        assert sac["gradient_steps"] / sac["train_freq"] == pytest.approx(ratio), env_id


@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_multitask_sac_matches_pearls_tasks_budget_and_updates(scale):
    for env_id in ENV_IDS:
        pearl_config = resolve_config("rbf_pearl", env_id, scale=scale)
        pearl = pearl_config.hyperparams
        for algo in ("oracle_sac", "blind_sac"):
            config = resolve_config(algo, env_id, scale=scale)
            sac = config.hyperparams
            for key in ("n_train_tasks", "n_test_tasks", "task_seed"):
                assert sac[key] == pearl[key], (env_id, key)
            assert config.n_timesteps == pearl_config.n_timesteps, env_id
            assert sac["learning_starts"] == pearl["n_train_tasks"] * pearl["n_initial_steps"], env_id
            assert sac["batch_size"] == 256, env_id
            assert sac["policy_kwargs"]["net_arch"] == pearl["policy_kwargs"]["net_arch"], env_id
            # Evaluated at least as often as PEARL, on the same step axis.
            assert config.eval_freq <= pearl_config.eval_freq * steps_per_iteration(pearl), env_id


@pytest.mark.parametrize("algo", ["sac", "sac200"])
@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_sac_baselines_use_pearls_test_tasks(algo, scale):
    for env_id in ENV_IDS:
        pearl = resolve_config("rbf_pearl", env_id, scale=scale).hyperparams
        sac = resolve_config(algo, env_id, scale=scale).hyperparams
        for key in ("n_test_tasks", "task_seed"):
            assert sac[key] == pearl[key], (env_id, key)


def test_files_are_the_documented_ones():
    # One file per algorithm (the multi-task SACs share one), and the envs' reference levels.
    files = {ALGOS[algo].hyperparams_file for algo in ALGORITHMS} | {REFERENCES_FILE.stem}
    assert sorted(path.stem for path in pathlib.Path(HYPERPARAMS_DIR).glob("*.yml")) == sorted(files)


def test_every_env_has_reference_levels_with_their_source():
    for env_id in ENV_IDS:
        levels = reference_levels(env_id)
        assert levels is not None, env_id
        assert levels["task_blind"] < levels["oracle"] and levels["source"], env_id


def write_final_evaluation(run_dir: pathlib.Path, mean_return: float) -> None:
    """The evaluations.npz entries that final_summary reads: one meta-test over 20 tasks."""
    run_dir.mkdir()
    np.savez(run_dir / "evaluations.npz", timesteps=np.array([1000]), results=np.full((1, 20), mean_return))


@pytest.mark.parametrize(
    ("overrides", "difference"),
    [
        ({"env_kwargs": {"max_components": 1}}, "env_kwargs {'max_components': 1} instead of {}"),
        ({"task_seed": 3}, "task_seed 3 instead of 0"),
        ({"n_test_tasks": 5}, "n_test_tasks 5 instead of 20"),
    ],
)
def test_the_final_line_quotes_references_only_for_their_test_tasks(tmp_path, overrides, difference):
    levels = reference_levels("SocialRL/Racer-v0")
    write_final_evaluation(tmp_path / "run", 55.0)
    same = final_summary(resolve_config("blind_sac", "SocialRL/Racer-v0"), tmp_path / "run")
    other = final_summary(resolve_config("blind_sac", "SocialRL/Racer-v0", overrides=overrides), tmp_path / "run")

    assert "return 55.00 on the test tasks" in same and "return 55.00 on the test tasks" in other
    assert f"task-blind {levels['task_blind']}, oracle {levels['oracle']}" in same
    assert "task-blind" not in other
    assert f"measured on other test tasks: {difference}" in other


def test_the_final_line_survives_an_env_without_a_packaged_entry(tmp_path, monkeypatch):
    """A run from another hyperparameter file still gets its final line, without levels nobody can vouch for."""
    import sb3_pearl_zoo.experiment as experiment

    config = resolve_config("blind_sac", "SocialRL/Racer-v0")
    write_final_evaluation(tmp_path / "run", 55.0)

    def no_entry(*args, **kwargs):
        raise ConfigError("no entry")

    monkeypatch.setattr(experiment, "resolve_config", no_entry)
    line = final_summary(config, tmp_path / "run")

    assert "return 55.00 on the test tasks" in line and "task-blind" not in line
    assert "has no cpu-scale entry for SocialRL/Racer-v0" in line


@pytest.mark.parametrize(("scale", "limit_gb"), [("cpu", 6.0), ("paper", 12.0)])
def test_replay_buffers_fit_in_memory(scale, limit_gb):
    """The per-task rings are allocated up front: tasks x buffer_size x obs_dim floats."""
    for env_id in ENV_IDS:
        config = resolve_config("rbf_pearl", env_id, scale=scale)
        obs_dim = int(np.prod(config.make_env().observation_space.shape))
        hyperparams = config.hyperparams
        gigabytes = hyperparams["n_train_tasks"] * hyperparams["buffer_size"] * obs_dim * 4 / 1e9
        assert gigabytes <= limit_gb, (env_id, gigabytes)


@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_rl2_matches_pearls_tasks_and_budget_and_rolls_out_whole_trials(scale):
    for env_id in ENV_IDS:
        pearl = resolve_config("rbf_pearl", env_id, scale=scale)
        rl2 = resolve_config("rl2", env_id, scale=scale)
        for key in ("n_train_tasks", "n_test_tasks", "task_seed"):
            assert rl2.hyperparams[key] == pearl.hyperparams[key], (env_id, key)
        assert rl2.n_timesteps == pearl.n_timesteps, env_id
        trial = rl2.n_explore_steps + gym.spec(env_id).max_episode_steps
        assert rl2.hyperparams["n_steps"] % trial == 0, env_id


def test_grid_items_are_yaml_lists_of_alternatives():
    assert parse_grid(["policy_kwargs.n_rbf:[3, 5]", "kl_lambda:[0.1]"]) == [
        ("policy_kwargs.n_rbf", [3, 5]),
        ("kl_lambda", [0.1]),
    ]
    for item, message in (("n_rbf", "must look like"), ("n_rbf:3", "non-empty YAML list"), ("n_rbf:[]", "non-empty")):
        with pytest.raises(ConfigError, match=message):
            parse_grid([item])


@pytest.mark.parametrize("algo", PEARL_ALGORITHMS)
def test_cpu_scale_pearl_entries_choose_their_precision_and_collect_an_iterations_tasks_side_by_side(algo):
    for env_id in ENV_IDS:
        config = resolve_config(algo, env_id)
        assert config.hyperparams["precision"] == "auto", env_id
        assert config.n_envs == config.hyperparams["n_tasks_per_iteration"], env_id
        assert resolve_config(algo, env_id, scale="paper").hyperparams["precision"] == "fp32", env_id


@pytest.mark.parametrize(("posterior", "also"), [("mean", ()), ("product", ("sample", "mean"))])
def test_the_mean_estimate_is_refused_for_a_set_encoder(posterior, also):
    """policy_kwargs.context_aggregation: mean_pool has no per-transition factors to average."""
    overrides = parse_overrides(["policy_kwargs.context_aggregation:mean_pool"])
    with pytest.raises(ConfigError, match="estimate 'mean' averages per-transition factors"):
        resolve_config("rbf_pearl", "SocialRL/Racer-v0", overrides=overrides, eval_posterior=posterior, eval_also=also)
    config = resolve_config("rbf_pearl", "SocialRL/Racer-v0", overrides=overrides, eval_also=("sample", "online"))
    assert config.hyperparams["policy_kwargs"]["context_aggregation"] == "mean_pool"
