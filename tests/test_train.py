"""train.py end to end on the point robot: a tiny run of every algorithm, the CLI's options (--precision,
--frozen-encoder, --eval-also, --progress, ...), bad input and options that differ from a resumed run, plots
from tiny runs.

Run folders (finding, continuing and resuming runs, config.yml) are in test_run_folders.py."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from conftest import TINY_ARGS, TINY_SAC, CrashAfterIteration, replace_params, tiny_config, train_cli
from stable_baselines3 import SAC

# train.py lives at the repository root, which pytest makes importable (setup.cfg: pythonpath = .).
import train
from sb3_pearl import PEARL
from sb3_pearl.maml_ppo import MAMLPPO
from sb3_pearl.pearl.latent_transforms import DEFAULT_N_RBF
from sb3_pearl.rl2 import RL2
from sb3_pearl_zoo.config import encoder_settings
from sb3_pearl_zoo.config_file import this_cpu
from sb3_pearl_zoo.experiment import (
    ALGORITHMS,
    PEARL_ALGORITHMS,
    read_config,
    resolve_config,
    run,
)
from sb3_pearl_zoo.hyperparams import parse_overrides

ENV_ID = "SocialRL/PointRobot-v0"


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_train_writes_a_complete_run_folder(tmp_path, algo):
    assert train_cli(tmp_path, algo) == 0
    run_dir = tmp_path / algo / "SocialRL-PointRobot-v0_1"
    assert (run_dir / "config.yml").is_file()
    # Every run names its CPU: a result repeats bitwise only on the same kind of CPU.
    assert yaml.safe_load((run_dir / "config.yml").read_text())["resolved"]["cpu"] == this_cpu()
    assert (run_dir / "progress.csv").stat().st_size > 0
    if algo not in ("sac200", "sac"):  # those log one row per test task; each task's own log has it
        assert "time/cpu_seconds" in (run_dir / "progress.csv").read_text().splitlines()[0]
    assert list(run_dir.glob("events.out.tfevents.*"))
    with np.load(run_dir / "evaluations.npz") as file:
        evaluations = dict(file)
    n_evaluations, n_tasks, n_episodes = evaluations["task_returns"].shape
    assert n_tasks == 2 and n_episodes == 1
    assert evaluations["results"].shape == (n_evaluations, 2)
    assert evaluations["timesteps"].shape == (n_evaluations,)
    if algo in PEARL_ALGORITHMS:
        # 160 initial steps, then 4 iterations of 80 steps; meta-tests after iterations 2 and 4.
        assert list(evaluations["timesteps"]) == [320, 480]
        model = PEARL.load(run_dir / "model.zip")
        assert model.num_timesteps == 480 and model.n_iterations == 4
        assert not (run_dir / "checkpoint").exists()
    elif algo == "sac200":
        assert list(evaluations["timesteps"]) == [60]
        assert sorted(path.name for path in (run_dir / "tasks").iterdir()) == ["task_00", "task_01"]
    elif algo == "maml_ppo":
        # 2 tasks x (1 + 1) episodes of 20 steps per iteration; a meta-test after each.
        assert list(evaluations["timesteps"]) == [80, 160]
        assert MAMLPPO.load(run_dir / "model.zip").n_iterations == 2
    else:
        assert list(evaluations["timesteps"]) == [40, 80]
    if algo == "rl2":
        model = RL2.load(run_dir / "model.zip")
        assert model.num_timesteps == 80 and model.n_explore_steps == 20
        assert evaluations["ep_lengths"].tolist() == [[20, 20], [20, 20]]  # the evaluation episodes
    if algo in ("oracle_sac", "blind_sac"):
        model = SAC.load(run_dir / "model.zip")
        # The oracle observes the goal besides the position; the task-blind SAC only the position.
        assert model.observation_space.shape == ((4,) if algo == "oracle_sac" else (2,))
        assert model.num_timesteps == 80 and not (run_dir / "checkpoint").exists()


def test_frozen_encoder_run_copies_and_keeps_the_sources_encoder(tmp_path):
    assert train_cli(tmp_path / "source", "rbf_pearl") == 0
    source = tmp_path / "source" / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    assert train_cli(tmp_path / "frozen", "pearl", "--frozen-encoder", str(source), "--seed", "1") == 0
    frozen = tmp_path / "frozen" / "mlp_pearl" / "SocialRL-PointRobot-v0_1"
    config = read_config(frozen)
    assert config.frozen_encoder == str(source / "model.zip") and config.hyperparams["freeze_encoder"] is True
    source_encoder = PEARL.load(source / "model.zip").encoder.state_dict()
    model = PEARL.load(frozen / "model.zip")
    assert model.freeze_encoder
    for name, value in model.encoder.state_dict().items():
        assert th.equal(value, source_encoder[name]), name

    from sb3_pearl_zoo import plots

    assert train_cli(tmp_path / "frozen", "pearl") == 0  # an ordinary run beside it
    labels = [line.get_label() for line in plots.frozen_encoder_figure(tmp_path / "frozen", ENV_ID).axes[0].get_lines()]
    # Run folder 1 is the frozen-encoder run, folder 2 the ordinary one.
    assert labels == ["PEARL on RBF-PEARL's frozen encoder (n=1)", "PEARL (n=1)"]


def test_encoder_settings_read_an_absent_setting_as_its_default():
    stated = {"latent_dim": 5, "use_next_obs_in_context": False, "policy_kwargs": {"context_aggregation": "product"}}
    assert (
        encoder_settings(stated)
        == encoder_settings({})
        == {
            "latent_dim": 5,
            "use_next_obs_in_context": False,
            "normalize_context_rewards": False,
            "encoder_net_arch": None,
            "context_aggregation": "product",
        }
    )
    assert encoder_settings({"latent_dim": 3}) != encoder_settings({})
    assert encoder_settings({"policy_kwargs": {"encoder_net_arch": (64, 64)}})["encoder_net_arch"] == [64, 64]


@pytest.mark.parametrize(
    ("algo", "extra", "message"),
    [
        ("sac200", [], "trains a PEARL variant"),
        ("rbf_pearl", ["latent_dim:3"], "they must match"),
        ("rbf_pearl", ["policy_kwargs.context_aggregation:mean_pool"], "they must match"),
        ("rbf_pearl", ["normalize_context_rewards:true"], "they must match"),
        ("rbf_pearl", ["unfinished"], "has no model.zip yet"),
    ],
)
def test_bad_frozen_encoder_sources_are_refused(tmp_path, capsys, algo, extra, message):
    assert train_cli(tmp_path / "source", "rbf_pearl") == 0
    source = tmp_path / "source" / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    if extra == ["unfinished"]:
        (source / "model.zip").unlink()
        extra = []
    cli_args, params = TINY_ARGS[algo]
    argv = ["--algo", algo, "--env", ENV_ID, "-f", str(tmp_path / "frozen"), "-v", "0", *cli_args]
    with pytest.raises(SystemExit) as error:
        train.main([*argv, "--frozen-encoder", str(source), "-params", *replace_params(params, extra)])
    assert error.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "frozen").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algo", "ppo", "--env", ENV_ID], "Unknown algorithm 'ppo'; allowed: rbf_pearl, rbf_pearl_fp, mlp_pearl"),
        (["--algo", "pearl", "--env", "SocialRL/Nope-v0"], "Unknown env id 'SocialRL/Nope-v0'"),
        (["--algo", "pearl", "--env", ENV_ID, "--scale", "huge"], "Unknown scale 'huge'; allowed: cpu, paper"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "kl_lamda:0.1"], "Unknown key(s) 'kl_lamda'"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "policy_kwargs.nrbf:3"],
            "'nrbf' in policy_kwargs",
        ),
        (["--algo", "sac", "--env", ENV_ID, "-params", "kl_lambda:0.1"], "Unknown key(s) 'kl_lambda'"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "seed:3"],
            "'seed' cannot be set",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "policy:MlpPolicy"],
            "Unknown policy 'MlpPolicy' for mlp_pearl",  # the old name stands for mlp_pearl
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "policy_kwargs.activation_fn:Relu"],
            "activation_fn must name",
        ),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "novalue"], "must look like key:value"),
        (["--algo", "pearl", "--env", ENV_ID, "-n", "0"], "n_timesteps must be an integer >= 1, got 0"),
        (["--algo", "pearl", "--env", ENV_ID, "--eval-posterior", "median"], "Unknown posterior 'median'"),
        (["--algo", "pearl", "--env", "Pendulum-v1", "-n", "10"], "does not implement the task protocol"),
        (["--algo", "pearl"], "--algo and --env are required"),
        (["--algo", "sac200", "--env", ENV_ID, "--precision", "bf16"], "Unknown key(s) 'precision'"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "latent_dim:3.0"],
            "latent_dim must be an integer >= 1, got 3.0",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "latent_dim:true"],
            "latent_dim must be an integer >= 1, got True",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "latent_dim:"],
            "latent_dim must be an integer >= 1, got None",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "latent_dim:abc"],
            "latent_dim must be an integer >= 1, got 'abc'",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "learning_rate:abc"],
            "learning_rate must be a finite number > 0 or a schedule, got 'abc'",
        ),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "policy_kwargs.n_rbf:abc"], "n_rbf must be an integer >= 1"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "kl_lambda:abc"], "kl_lambda must be a finite number >= 0"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "kl_lambda:-1"], "kl_lambda must be a finite number >= 0"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "kl_lambda:.nan"], "kl_lambda must be a finite number >= 0"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "gamma:1.5"], "gamma must be a finite number >= 0 and <= 1"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "tau:-1"], "tau must be a finite number >= 0 and <= 1"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "ent_coef:-0.1"], "ent_coef must be a finite number >= 0,"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "ent_coef:autox"], "'auto_<initial value > 0>'"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "reward_scale:-5"],
            "reward_scale must be a finite number > 0",
        ),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "n_test_tasks:0"], "n_test_tasks must be an integer >= 1"),
        (["--algo", "sac", "--env", ENV_ID, "-params", "gamma:1.5"], "gamma must be a finite number >= 0 and <= 1"),
        (["--algo", "rl2", "--env", ENV_ID, "-params", "gae_lambda:2"], "gae_lambda must be a finite number >= 0"),
        (["--algo", "maml_ppo", "--env", ENV_ID, "-params", "inner_lr:0"], "inner_lr must be a finite number > 0"),
        (["--algo", "pearl", "--env", ENV_ID, "-params", "env_kwargs.foo:1"], "Unknown key(s) 'foo' in env_kwargs"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-params", "env_kwargs.max_step:.inf"],
            "max_step must be a finite number > 0, got inf",
        ),
        (["--algo", "pearl", "--env", ENV_ID, "--n-explore-steps", "0"], "n_explore_steps must be an integer >= 1"),
        (["--resume", "somewhere", "--algo", "pearl"], "somewhere is not a run folder"),
        (["--resume", "no/such/run"], "is not a run folder"),
        (["--algo", "pearl", "--env", ENV_ID, "-c", "missing.yml"], "missing.yml does not exist"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-n", "10"],
            "learn(10) would end within the initial collection (8000 steps",
        ),
        (["--algo", "pearl", "--env", ENV_ID, "--seed", "-1"], "seed must be an integer from 0 to 4294967295"),
        (["--algo", "pearl", "--env", ENV_ID, "--seed", str(2**32)], "seed must be an integer from 0 to 4294967295"),
        (
            ["--algo", "pearl", "--env", ENV_ID, "--precision", "bf16", "-params", "precision:fp32"],
            "precision is given twice, as --precision bf16 and in -params ('fp32')",
        ),
        (
            ["--algo", "pearl", "--env", ENV_ID, "-n", "480", "-params", "n_timesteps:abc"],
            "n_timesteps is given twice, as an option (480) and in -params ('abc')",
        ),
        (
            ["--algo", "rbf_pearl", "--env", "CartPole-v1"],
            "CartPole-v1: The environment CartPoleEnv does not implement",
        ),
        (
            ["--algo", "sac", "--env", ENV_ID, "--eval-freq", "4", "-params", "eval_freq:8"],
            "eval_freq is given twice, as an option (4) and in -params (8)",
        ),
        # Options the algorithm never reads are refused, not recorded and ignored.
        (
            ["--algo", "oracle_sac", "--env", ENV_ID, "--eval-posterior", "product"],
            "--eval-posterior chooses the z estimate of PEARL's meta-test; oracle_sac has none; drop the option.",
        ),
        (["--algo", "sac200", "--env", ENV_ID, "--n-explore-steps", "50"], "sac200 is scored without exploring"),
        (["--algo", "sac200", "--env", ENV_ID, "--save-freq", "5"], "sac200 keeps no checkpoints"),
    ],
)
def test_bad_input_exits_with_a_message(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exit_info:
        train.main([*argv, "-f", str(tmp_path), "-v", "0"])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir()), "no run folder for bad input"


def test_an_env_that_cannot_be_built_here_gets_the_missing_entry_message(tmp_path, capsys):
    # Its module is missing (as a MuJoCo env's is without the extra): the task protocol cannot be checked.
    gym.register("TestOnly/Unbuildable-v0", entry_point="no_such_module_here:Env")
    try:
        with pytest.raises(SystemExit) as exit_info:
            train.main(["--algo", "rbf_pearl", "--env", "TestOnly/Unbuildable-v0", "-f", str(tmp_path)])
    finally:
        gym.registry.pop("TestOnly/Unbuildable-v0")
    assert exit_info.value.code == 2
    assert "sets no 'n_timesteps' for TestOnly/Unbuildable-v0" in capsys.readouterr().err


def test_a_malformed_conf_file_is_refused(tmp_path, capsys):
    conf = tmp_path / "bad.yml"
    conf.write_text("default:\n  latent_dim: [1,\n")
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "pearl", "--env", ENV_ID, "-c", str(conf), "-f", str(tmp_path / "logs")])
    assert exit_info.value.code == 2 and "bad.yml is not valid YAML" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_a_conf_file_entry_that_names_no_registered_env_is_refused(tmp_path, capsys):
    conf = tmp_path / "typo.yml"
    conf.write_text("default:\n  latent_dim: 3\nSocialRL/PointRobt-v0:\n  n_timesteps: 480\n")
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "pearl", "--env", ENV_ID, "-c", str(conf), "-f", str(tmp_path / "logs")])
    assert exit_info.value.code == 2
    assert "neither 'default' nor a registered env id: 'SocialRL/PointRobt-v0'" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_a_misspelt_key_in_a_conf_file_layer_the_run_does_not_read_is_refused(tmp_path, capsys):
    conf = tmp_path / "typo.yml"
    conf.write_text(f"default:\n  latent_dim: 3\n  paper:\n    kl_lamda: 0.1\n{ENV_ID}:\n  n_timesteps: 480\n")
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "pearl", "--env", ENV_ID, "-c", str(conf), "-f", str(tmp_path / "logs")])
    assert exit_info.value.code == 2
    assert f"Unknown key(s) 'kl_lamda' in {conf} ({ENV_ID}, paper scale) for mlp_pearl" in capsys.readouterr().err


def test_precision_auto_is_an_option_as_it_is_a_yaml_value(tmp_path):
    # The paper scale's files set fp32; the option replaces it.
    assert train_cli(tmp_path, "vanilla_pearl", "--scale", "paper", "--precision", "auto") == 0
    content = yaml.safe_load((tmp_path / "vanilla_pearl" / "SocialRL-PointRobot-v0_1" / "config.yml").read_text())
    assert content["hyperparams"]["precision"] == "auto" and content["resolved"]["precision"] in ("fp32", "bf16")


@pytest.mark.skipif(th.cuda.is_available(), reason="needs a machine without CUDA")
def test_device_cuda_without_cuda_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "pearl", "--env", ENV_ID, "--device", "cuda", "-f", str(tmp_path)])
    assert exit_info.value.code == 2 and "has no CUDA device" in capsys.readouterr().err


def test_resume_refuses_options_that_differ_from_the_run(tmp_path, capsys):
    config = tiny_config("rbf_pearl", save_freq=1)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[CrashAfterIteration(1)])
    killed = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    argv = ["--resume", str(killed), "--seed", "7", "--scale", "paper", "--eval-posterior", "sample"]
    with pytest.raises(SystemExit) as exit_info:
        train.main([*argv, "-params", "kl_lambda:1"])
    error = capsys.readouterr().err
    assert exit_info.value.code == 2
    for shown in (
        "--seed 7 (the run has 0)",
        "--scale paper (the run has 'cpu')",
        "--eval-posterior sample",
        "-params",
    ):
        assert shown in error, shown
    # Options equal to the run's settings, and how-to-train options, are fine.
    assert train.main(["--resume", str(killed), "--seed", "0", "--n-explore-steps", "20", "-v", "0"]) == 0
    assert PEARL.load(killed / "model.zip").num_timesteps == config.n_timesteps


def test_precision_flag_reaches_pearl(tmp_path):
    assert train_cli(tmp_path, "vanilla_pearl", "--precision", "bf16") == 0
    run_dir = tmp_path / "vanilla_pearl" / "SocialRL-PointRobot-v0_1"
    assert read_config(run_dir).hyperparams["precision"] == "bf16"
    assert PEARL.load(run_dir / "model.zip").precision == "bf16"


def test_auto_precision_is_recorded_resolved_and_each_iteration_logs_its_time_split(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    content = yaml.safe_load((run_dir / "config.yml").read_text())
    assert content["hyperparams"]["precision"] == "auto", "the request, so that a sweep finds its cell"
    assert content["resolved"]["precision"] == PEARL.load(run_dir / "model.zip").precision
    assert content["resolved"]["precision"] in ("fp32", "bf16") and content["resolved"]["precision_reason"]
    assert content["resolved"]["cpu"] == this_cpu(), "the precision joins the CPU that write_config recorded"
    assert content["n_envs"] == 5 and PEARL.load(run_dir / "model.zip").n_envs == 5
    progress = np.genfromtxt(run_dir / "progress.csv", delimiter=",", names=True, deletechars="")
    for phase in ("collect", "train", "eval"):
        assert np.all(progress[f"time/{phase}_s"] >= 0)
    assert np.all(progress["time/train_s"] > 0)


def test_n_envs_is_a_pearl_setting(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "sac200", "--env", ENV_ID, "-params", "n_envs:2", "-f", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "n_envs (tasks collecting side by side) is a PEARL setting" in capsys.readouterr().err


def test_the_paper_scale_is_selected(tmp_path):
    config = resolve_config("rbf_pearl", "SocialRL/Racer-v0", scale="paper")
    assert config.scale == "paper" and config.hyperparams["policy_kwargs"]["net_arch"] == [300, 300, 300]
    assert resolve_config("rbf_pearl", "SocialRL/Racer-v0").hyperparams["policy_kwargs"]["net_arch"] == [128] * 3


def test_progress_bar(tmp_path, capsys):
    assert train_cli(tmp_path, "vanilla_pearl", "--progress") == 0
    # rich's bar ends at the run's real step count (not n_envs times it).
    assert re.search(r"100% .* 480/480", capsys.readouterr().out), "no finished progress bar was drawn"


def test_the_episode_length_is_an_env_kwarg_too(capsys):
    config = resolve_config("sac200", ENV_ID, overrides=parse_overrides([*TINY_SAC, "env_kwargs.max_episode_steps:7"]))
    env = config.make_env()
    env.reset(seed=0)
    lengths = [env.step(env.action_space.sample())[3] for _ in range(7)]
    assert lengths == [False] * 6 + [True]
    with pytest.raises(SystemExit):
        train.main(["--algo", "pearl", "--env", ENV_ID, "-params", "env_kwargs.max_episode_steps:0"])
    assert "env_kwargs.max_episode_steps must be an integer >= 1, got 0" in capsys.readouterr().err


def test_env_kwargs_reach_the_env():
    config = resolve_config("sac200", ENV_ID, overrides=parse_overrides([*TINY_SAC, "env_kwargs:{goal_range: 0.5}"]))
    env = config.make_env()
    assert isinstance(env, gym.Env) and env.unwrapped.goal_range == 0.5


def test_plots_render_from_tiny_train_runs(tmp_path):
    from sb3_pearl_zoo import plots

    for algo, seed in (("rbf_pearl", "0"), ("rbf_pearl", "1"), ("sac200", "0"), ("sac", "0")):
        assert train_cli(tmp_path, algo, "--seed", seed) == 0
    curves = plots.curves_figure(tmp_path, ENV_ID)
    labels = [line.get_label() for line in curves.axes[0].get_lines()]
    assert labels == ["RBF-PEARL (n=2)", "SAC-200 (n=1)"]
    assert plots.sac_figure(tmp_path, ENV_ID).axes
    table = plots.final_table(tmp_path, reps=50)
    assert "| RBF-PEARL |" in table and "| SAC-200 |" in table and "| SAC |" in table
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    collapse = plots.collapse_figure([run_dir])
    assert len(collapse.axes[0].get_lines()) == 2  # latent_dim 2: one KL line per dimension
    assert len(plots.rbf_figure(run_dir).axes[0].get_lines()) >= DEFAULT_N_RBF
    assert plots.latents_figure(run_dir).axes


def test_trajectory_plot_renders_from_a_tiny_social_navigation_run(tmp_path):
    from sb3_pearl_zoo import plots
    from sb3_pearl_zoo.plots import PlotError

    cli_args, params = TINY_ARGS["rbf_pearl"]
    argv = ["--algo", "rbf_pearl", "--env", "SocialRL/SocialNavigation-v0", "-f", str(tmp_path), "-v", "0"]
    assert train.main([*argv, *cli_args, "-params", *params]) == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-SocialNavigation-v0_1"
    figure = plots.trajectories_figure(run_dir)
    panels = [axis for axis in figure.axes if axis.get_title()]
    assert [axis.get_title().split(" (return")[0] for axis in panels] == list(plots.PAPER_WEIGHTS)
    # Five humans' paths and start markers per panel; the robot's path is a scatter coloured by time step.
    assert all(len(axis.get_lines()) == 10 and axis.collections for axis in panels)
    # Drawn in metres from the scene, not from the (scaled, [-1, 1]) observation: the robot starts at (14, 5).
    assert plots.load_config(run_dir)["env_kwargs"] == {"observation": "scaled"}
    np.testing.assert_allclose(panels[0].collections[0].get_offsets()[0], [14.0, 5.0])
    assert train_cli(tmp_path, "rbf_pearl") == 0
    with pytest.raises(PlotError, match="draws SocialRL/SocialNavigation-v0 runs"):
        plots.trajectories_figure(tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1")


def test_sac_baselines_meet_pearls_meta_test_tasks():
    from sb3_pearl_zoo.sac_baselines import meta_test_tasks

    pearl = PEARL("ContextPolicy", gym.make(ENV_ID), n_train_tasks=4, n_test_tasks=3, task_seed=7, meta_batch_size=2)
    tasks = meta_test_tasks(lambda: gym.make(ENV_ID), {"n_test_tasks": 3, "task_seed": 7})
    np.testing.assert_array_equal(np.stack(tasks), np.stack(pearl.test_tasks))
    first = meta_test_tasks(lambda: gym.make(ENV_ID), {"n_test_tasks": 3, "task_seed": 7, "first_test_tasks": 2})
    np.testing.assert_array_equal(np.stack(first), np.stack(pearl.test_tasks[:2]))


def test_eval_also_scores_further_estimates_and_the_table_reads_them(tmp_path, capsys):
    from sb3_pearl_zoo.plots.cli import main as plots_main

    assert train_cli(tmp_path, "rbf_pearl", "--eval-also", "mean", "online", "-v", "1") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    config = read_config(run_dir)
    assert (config.eval_posterior, config.eval_also) == ("product", ["mean", "online"])  # product by default
    with np.load(run_dir / "evaluations.npz") as data:
        assert data["task_returns_online"].shape == data["task_returns"].shape
        mean_final = data["task_returns_mean"][-1].mean()
    last_line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "with the product z estimate" in last_line
    assert f"{mean_final:.2f} (mean z)" in last_line, "the final line shows every estimate"
    # The tiny run meets 2 of the test tasks, so the levels of hyperparams/references.yml (20 tasks) do not
    # apply; the line says why instead (test_hyperparams checks the levels and their source otherwise).
    assert "task-blind" not in last_line
    assert "measured on other test tasks: n_test_tasks 2 instead of 20" in last_line
    plots_main(["table", str(tmp_path), "--posterior", "mean"])
    assert f"{mean_final:.1f}" in capsys.readouterr().out
    for argv, message in (
        (["--algo", "sac200", "--env", ENV_ID, "--eval-also", "product"], "scores further z estimates of PEARL"),
        (["--algo", "rbf_pearl", "--env", ENV_ID, "--eval-also", "product"], "name each estimate once"),
        (["--resume", str(run_dir), "--eval-also", "product"], "--eval-also product (the run has ['mean'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            train.main([*argv, "-f", str(tmp_path / "bad"), "-v", "0"])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
