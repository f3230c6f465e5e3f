"""Plots and table from run folders: plotted numbers, table layout and IQM, collapse panels, z figures, errors."""

import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import yaml
from conftest import tiny_pearl_kwargs
from scipy.stats import trim_mean

from envs import RacerEnv
from sb3_pearl import PEARL
from sb3_pearl_zoo import plots
from sb3_pearl_zoo.plots import PlotError
from sb3_pearl_zoo.plots.runs import npz_keys
from sb3_pearl_zoo.plots.table import ESTIMATE_ROW, format_cell, seed_note

POINT = "SocialRL/PointRobot-v0"
RACER = "SocialRL/Racer-v0"
N_TASKS = 4
META_STEPS = np.array([100, 200, 300])
SAC_STEPS = np.array([1000, 2000, 3000])
RNG = np.random.default_rng(0)
# Known per-task returns [evaluations, tasks] of every synthetic run, by (algo, env id): one array per seed.
# Point-robot means stay within (-10, 10), so the table prints them with 2 decimals.
RETURNS = {
    ("pearl", POINT): [RNG.normal(-6.0, 1.0, (3, N_TASKS)) for _ in range(2)],
    ("rbf_pearl", POINT): [RNG.normal(-4.0, 1.0, (3, N_TASKS)) for _ in range(3)],
    ("sac200", POINT): [RNG.normal(-8.0, 1.0, (1, N_TASKS)) for _ in range(2)],
    ("sac", POINT): [RNG.normal(-2.0, 1.0, (3, N_TASKS)) for _ in range(2)],
    ("pearl", RACER): [RNG.normal(55.0, 3.0, (3, N_TASKS)) for _ in range(2)],
    ("rbf_pearl", RACER): [RNG.normal(50.0, 3.0, (3, N_TASKS)) for _ in range(2)],
}


def write_config(run_dir: Path, algo: str, env_id: str, seed: int, n_explore_steps: int = 200) -> None:
    config = dict(
        algo=algo,
        env_id=env_id,
        seed=seed,
        scale="cpu",
        env_kwargs={},
        hyperparams={},
        eval=dict(n_explore_steps=n_explore_steps, posterior="product"),
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yml").write_text(yaml.safe_dump(config))


def write_run(logdir: Path, algo: str, env_id: str, seed: int, task_returns: np.ndarray, timesteps: np.ndarray) -> Path:
    """A run folder as train.py writes it, with one evaluation episode per task."""
    run_dir = logdir / algo / f"{plots.env_slug(env_id)}_{seed}"
    write_config(run_dir, algo, env_id, seed)
    np.savez(
        run_dir / "evaluations.npz",
        timesteps=timesteps,
        results=task_returns,
        ep_lengths=np.full(task_returns.shape, 20),
        task_returns=task_returns[:, :, None],
    )
    return run_dir


def timesteps_of(algo: str) -> np.ndarray:
    return {"sac200": np.array([200]), "sac": SAC_STEPS}.get(algo, META_STEPS)


@pytest.fixture
def logdir(tmp_path: Path) -> Path:
    for (algo, env_id), runs in RETURNS.items():
        for seed, task_returns in enumerate(runs, start=1):
            write_run(tmp_path / "logs", algo, env_id, seed, task_returns, timesteps_of(algo))
    return tmp_path / "logs"


def seed_mean_std(algo: str, env_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std over seeds of the mean over tasks, per evaluation."""
    per_seed = np.stack([returns.mean(axis=1) for returns in RETURNS[algo, env_id]])
    return per_seed.mean(axis=0), per_seed.std(axis=0)


# -- curves and the SAC figure -------------------------------------------------------------------------


def test_curves_one_line_per_algorithm_and_sac200_as_level(logdir):
    axis = plots.curves_figure(logdir, POINT).axes[0]
    lines = {line.get_label(): line for line in axis.get_lines()}
    assert list(lines) == ["PEARL (n=2)", "RBF-PEARL (n=3)", "SAC-200 (n=2)"]  # full SAC has another x axis
    for algo, label in (("pearl", "PEARL (n=2)"), ("rbf_pearl", "RBF-PEARL (n=3)")):
        np.testing.assert_array_equal(lines[label].get_xdata(), META_STEPS)
        np.testing.assert_allclose(lines[label].get_ydata(), seed_mean_std(algo, POINT)[0])
    np.testing.assert_allclose(lines["SAC-200 (n=2)"].get_ydata(), seed_mean_std("sac200", POINT)[0][-1])


def test_curves_align_seeds_on_shared_timesteps(tmp_path):
    long_run, short_run = np.array([[1.0, 3.0], [2.0, 4.0], [5.0, 5.0]]), np.array([[3.0, 5.0], [4.0, 6.0]])
    write_run(tmp_path, "pearl", POINT, 1, long_run, META_STEPS)
    write_run(tmp_path, "pearl", POINT, 2, short_run, META_STEPS[:2])
    (line,) = plots.curves_figure(tmp_path, POINT).axes[0].get_lines()
    np.testing.assert_array_equal(line.get_xdata(), META_STEPS[:2])
    np.testing.assert_allclose(line.get_ydata(), [3.0, 4.0])


def test_curves_algos_selects_folders(logdir):
    axis = plots.curves_figure(logdir, POINT, algos=["rbf_pearl"]).axes[0]
    assert [line.get_label() for line in axis.get_lines()] == ["RBF-PEARL (n=3)"]


def test_sac_figure_has_the_sac_curve_and_pearl_levels(logdir):
    axis = plots.sac_figure(logdir, POINT).axes[0]
    lines = {line.get_label(): line for line in axis.get_lines()}
    assert list(lines) == ["SAC (n=2)", "PEARL (200 steps) (n=2)", "RBF-PEARL (200 steps) (n=3)"]
    np.testing.assert_array_equal(lines["SAC (n=2)"].get_xdata(), SAC_STEPS)
    np.testing.assert_allclose(lines["SAC (n=2)"].get_ydata(), seed_mean_std("sac", POINT)[0])
    np.testing.assert_allclose(
        lines["RBF-PEARL (200 steps) (n=3)"].get_ydata(), seed_mean_std("rbf_pearl", POINT)[0][-1]
    )


# -- table ---------------------------------------------------------------------------------------------


def table_rows(table: str) -> dict[str, list[str]]:
    rows = [line.strip("|").split(" | ") for line in table.splitlines() if line.startswith("| ")]
    return {row[0].strip(): [cell.strip() for cell in row[1:]] for row in rows}


def test_table_has_the_papers_layout_and_numbers(logdir):
    table = plots.final_table(logdir, reps=200)
    rows = table_rows(table)
    assert list(rows) == ["Algorithm", "PEARL", "RBF-PEARL", "SAC-200", "SAC"]
    assert rows["Algorithm"] == ["Racer", "Point robot"]
    assert rows["SAC-200"][0] == rows["SAC"][0] == "n/a"
    for algo, name in (("pearl", "PEARL"), ("rbf_pearl", "RBF-PEARL"), ("sac200", "SAC-200"), ("sac", "SAC")):
        mean, std = seed_mean_std(algo, POINT)
        assert rows[name][1].replace("**", "").startswith(f"{mean[-1]:.2f} ± {std[-1]:.2f} (IQM ")
    mean, std = seed_mean_std("pearl", RACER)
    assert rows["PEARL"][0].startswith(f"**{mean[-1]:.1f}** ± {std[-1]:.1f}")  # best of the Racer column
    # Full SAC has the highest point-robot mean but is not ranked: RBF-PEARL is bold.
    assert rows["RBF-PEARL"][1].startswith("**") and "**" not in rows["SAC"][1]
    assert "Seeds per cell: 2, except RBF-PEARL / Point robot 3." in table


def test_table_cell_of_one_seed_shows_neither_a_std_nor_an_interval():
    one_seed = np.array([[1.0, 2.0, 3.0]])
    assert format_cell(one_seed, (2.0, 2.0, 2.0), decimals=1, bold=False) == "2.0 (1 seed, IQM 2.0)"
    assert format_cell(one_seed, (2.0, 2.0, 2.0), decimals=1, bold=True) == "**2.0** (1 seed, IQM 2.0)"
    two_seeds = np.array([[1.0, 3.0], [3.0, 5.0]])
    assert format_cell(two_seeds, (3.0, 2.0, 4.0), decimals=1, bold=False) == "3.0 ± 1.0 (IQM 3.0 [2.0, 4.0])"


def test_table_seed_note_names_the_usual_count_and_lists_the_others():
    def runs(n_seeds: int) -> np.ndarray:
        return np.zeros((n_seeds, 4))

    columns = {
        RACER: {"mlp_pearl": runs(3), "rbf_pearl": runs(3), f"rbf_pearl{ESTIMATE_ROW}mean": runs(3)},
        POINT: {"mlp_pearl": runs(1), "rbf_pearl": runs(3), f"rbf_pearl{ESTIMATE_ROW}mean": runs(3)},
    }
    assert seed_note(columns) == "Seeds per cell: 3, except PEARL / Point robot 1."
    columns[POINT]["mlp_pearl"] = runs(3)
    assert seed_note(columns) == "Seeds per cell: 3."


def test_table_can_show_the_papers_numbers(logdir):
    rows = table_rows(plots.final_table(logdir, reps=50, with_paper=True))
    assert rows["RBF-PEARL"][0].endswith("; paper 65") and rows["PEARL"][0].endswith("; paper 56")
    assert "paper" not in rows["RBF-PEARL"][1]  # the paper has no point-robot column


def test_table_iqm_interval_contains_the_iqm(logdir):
    rows = table_rows(plots.final_table(logdir, envs=[POINT], reps=200))
    scores = np.stack([returns[-1] for returns in RETURNS["rbf_pearl", POINT]])
    iqm, low, high = map(float, re.search(r"IQM (\S+) \[(\S+), (\S+)\]", rows["RBF-PEARL"][0]).groups())
    assert iqm == pytest.approx(trim_mean(scores, 0.25, axis=None), abs=0.005)
    assert low <= iqm <= high and low < high


def test_table_is_the_same_on_every_call_and_leaves_the_global_random_state_alone(logdir):
    np.random.seed(123)
    expected_next = np.random.random()
    np.random.seed(123)
    first = plots.final_table(logdir, reps=100)
    assert np.random.random() == expected_next
    assert plots.final_table(logdir, reps=100) == first
    assert plots.final_table(logdir, reps=100, bootstrap_seed=1) != first


def test_a_cells_interval_does_not_depend_on_the_other_cells():
    rng = np.random.default_rng(0)
    cell = rng.normal(size=(3, N_TASKS))
    alone = plots.iqm_intervals({"pearl": cell}, reps=200)
    with_others = plots.iqm_intervals({"sac200": rng.normal(size=(2, N_TASKS)), "pearl": cell}, reps=200)
    assert with_others["pearl"] == alone["pearl"]


def test_table_can_average_each_runs_last_evaluations(logdir):
    rows = table_rows(plots.final_table(logdir, envs=[POINT], reps=50, last=2))
    per_seed = np.array([returns[-2:].mean() for returns in RETURNS["rbf_pearl", POINT]])
    assert rows["RBF-PEARL"][0].replace("**", "").startswith(f"{per_seed.mean():.2f} ± {per_seed.std():.2f} (IQM ")
    # SAC-200 evaluates once per test task: its one evaluation, whatever `last` is.
    mean, std = seed_mean_std("sac200", POINT)
    assert rows["SAC-200"][0].startswith(f"{mean[-1]:.2f} ± {std[-1]:.2f}")
    assert "Mean of each run's last 2 meta-test returns" in plots.final_table(logdir, envs=[POINT], reps=10, last=2)


def test_table_refuses_to_average_more_evaluations_than_a_run_has(logdir):
    with pytest.raises(PlotError, match=r"last 4 evaluations needs runs with at least that many.*pearl.*\(3\)"):
        plots.final_table(logdir, envs=[POINT], reps=10, last=4)
    with pytest.raises(PlotError, match="last must be >= 1"):
        plots.final_table(logdir, envs=[POINT], reps=10, last=0)


def test_table_needs_task_returns(tmp_path):
    run_dir = write_run(tmp_path, "pearl", POINT, 1, np.zeros((3, N_TASKS)), META_STEPS)
    np.savez(run_dir / "evaluations.npz", timesteps=META_STEPS, results=np.zeros((3, N_TASKS)))
    with pytest.raises(PlotError, match="has no 'task_returns'"):
        plots.final_table(tmp_path, reps=10)


# -- errors --------------------------------------------------------------------------------------------


def test_missing_env_names_what_is_there(logdir):
    expected = r"No runs of SocialRL/GazeControl-v0 .*has runs of: SocialRL/Racer-v0 \(mlp_pearl"
    with pytest.raises(PlotError, match=expected):
        plots.curves_figure(logdir, "SocialRL/GazeControl-v0")
    with pytest.raises(PlotError, match=r"No runs of SocialRL/PointRobot-v0 for maml_ppo .*pearl, rbf_pearl"):
        plots.curves_figure(logdir, POINT, algos=["maml_ppo"])


def test_empty_or_missing_logdir(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(PlotError, match="has no run folders at all"):
        plots.final_table(tmp_path / "empty")
    with pytest.raises(PlotError, match="is not a folder; expected a log folder"):
        plots.curves_figure(tmp_path / "missing", POINT)


def test_cli_error_exits_with_the_message(logdir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        plots.main(["sac", str(logdir), "--env", RACER, "-o", "sac.png"])
    assert exit_info.value.code == 2
    assert "No per-task SAC runs (folder sac/) of SocialRL/Racer-v0" in capsys.readouterr().err


def test_cli_table_rejects_a_last_below_one(logdir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        plots.main(["table", str(logdir), "--last", "0"])
    assert exit_info.value.code == 2
    assert "--last must be >= 1 meta-tests, got 0." in capsys.readouterr().err


def test_cli_table_names_the_z_estimates_it_knows(logdir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        plots.main(["table", str(logdir), "--also-posterior", "meen"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --also-posterior: invalid choice: 'meen'" in err and "product" in err


def test_cli_refuses_a_figure_format_matplotlib_does_not_write(logdir, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        plots.main(["curves", str(logdir), "--env", POINT, "-o", str(tmp_path / "curves.foo")])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err
    assert "'foo' is not one matplotlib writes; use one of" in error and ".png" in error
    assert not (tmp_path / "curves.foo").exists()


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda run: (run / "evaluations.npz").write_bytes(b"not a zip"), "is not a readable .npz archive of arrays"),
        (
            lambda run: np.savez(run / "evaluations.npz", timesteps=np.array([1]), results=np.array([[None]])),
            "is not a readable .npz archive of arrays",
        ),
        (lambda run: (run / "config.yml").write_text("seed: [1,\n"), "config.yml is not valid YAML"),
    ],
)
def test_cli_names_a_damaged_run_file(logdir, capsys, damage, message):
    damage(logdir / "rbf_pearl" / f"{plots.env_slug(RACER)}_2")
    with pytest.raises(SystemExit) as exit_info:
        plots.main(["table", str(logdir), "--envs", RACER])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err
    assert message in error and f"{plots.env_slug(RACER)}_2" in error


def test_cli_writes_a_png(logdir, tmp_path):
    output = tmp_path / "figures" / "curves.png"
    command = [sys.executable, "-m", "sb3_pearl_zoo.plots", "curves", str(logdir), "--env", POINT, "-o", str(output)]
    subprocess.run(command, check=True, capture_output=True)
    assert output.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# -- posterior collapse --------------------------------------------------------------------------------

PROGRESS_HEADER = ["rollout/ep_rew_mean", "time/total_timesteps", "train/kl", "train/kl_dim_0", "train/kl_dim_1"]
PROGRESS_HEADER += [
    "train/kl_dim_2",
    "train/posterior_var_dim_0",
    "train/posterior_var_dim_1",
    "train/posterior_var_dim_2",
]


def write_progress(run_dir: Path) -> None:
    """SB3's CSV layout: the first row was logged before any training key existed, so its train/ cells are empty."""
    rows = [["-10.0", "40", "", "", "", "", "", "", ""]]
    rows += [["-9.0", str(80 + 40 * i), "0.6", "0.1", "0.2", "0.3", "0.5", str(0.9 - 0.1 * i), "1.0"] for i in range(3)]
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "progress.csv").write_text("\n".join(",".join(row) for row in [PROGRESS_HEADER, *rows]) + "\n")


def test_collapse_has_one_line_per_dimension_and_skips_empty_rows(tmp_path):
    run_dirs = [tmp_path / "rbf_pearl" / f"SocialRL-PointRobot-v0_{seed}" for seed in (1, 2)]
    for run_dir in run_dirs:
        write_progress(run_dir)
    figure = plots.collapse_figure(run_dirs)
    assert len(figure.axes) == 4
    for axis in figure.axes:
        assert len(axis.get_lines()) == 3
    variance_line = figure.axes[3].get_lines()[1]  # bottom row, second run, dim 1
    np.testing.assert_array_equal(variance_line.get_xdata(), [80, 120, 160])
    np.testing.assert_allclose(variance_line.get_ydata(), [0.9, 0.8, 0.7])


def test_collapse_errors_for_a_missing_log_or_a_non_pearl_log(tmp_path):
    with pytest.raises(PlotError, match=r"progress\.csv does not exist"):
        plots.collapse_figure([tmp_path])
    (tmp_path / "progress.csv").write_text("time/total_timesteps,rollout/ep_rew_mean\n10,1.0\n")
    with pytest.raises(PlotError, match="no train/kl_dim_<j> columns"):
        plots.collapse_figure([tmp_path])


# -- task colours --------------------------------------------------------------------------------------


def test_task_colours_by_type():
    weights = [np.array([0.7, 0.2, 0.1]), np.array([0.1, 0.1, 0.8])]
    gaze_env = SimpleNamespace(unwrapped=SimpleNamespace(task_components=("vis", "aud", "mov")))
    colours = plots.task_colours(weights, gaze_env)
    assert colours.categories == ("vis", "aud", "mov") and colours.values.tolist() == [0, 2]

    racer = RacerEnv()
    racer_tasks = racer.sample_tasks(10, seed=0)
    expected = [int(np.argmax([max(t["mu"][m, : t["n_components"][m]]) for m in range(3)])) for t in racer_tasks]
    assert plots.task_colours(racer_tasks, racer).values.tolist() == expected

    plain_env = SimpleNamespace(unwrapped=SimpleNamespace())
    goals = plots.task_colours([np.array([0.0, 1.0]), np.array([-1.0, 0.0])], plain_env)
    assert goals.categories is None and goals.values == pytest.approx([np.pi / 2, np.pi])
    fallback = plots.task_colours([{"weights": []}] * 3, plain_env)
    assert fallback.title == "task index" and fallback.values.tolist() == [0, 1, 2]


# -- z and RBF figures from a trained model ------------------------------------------------------------


@pytest.fixture(scope="module")
def trained_runs(tmp_path_factory) -> dict[str, Path]:
    """A tiny RBF-PEARL and a tiny vanilla PEARL run folder of the point robot, with model.zip and config.yml."""
    root = tmp_path_factory.mktemp("logs")
    runs = {}
    for algo, policy in (("rbf_pearl", "RBFContextPolicy"), ("vanilla_pearl", "ContextPolicy")):
        model = PEARL(policy, gym.make(POINT), device="cpu", **tiny_pearl_kwargs())
        model.learn(total_timesteps=250)
        run_dir = root / algo / "SocialRL-PointRobot-v0_1"
        write_config(run_dir, algo, POINT, seed=1, n_explore_steps=20)
        model.save(run_dir / "model.zip")
        runs[algo] = run_dir
    return runs


def scattered_points(axis) -> np.ndarray:
    return np.concatenate([collection.get_offsets() for collection in axis.collections])


def test_latents_one_marker_per_task_at_the_adapted_z(trained_runs):
    run_dir = trained_runs["rbf_pearl"]
    model, env, config = plots.load_run_model(run_dir)
    expected = plots.adapted_latents(model, env, model.train_tasks, config)
    points = scattered_points(plots.latents_figure(run_dir, dims=(1, 0)).axes[0])
    np.testing.assert_allclose(points, expected[:, [1, 0]], rtol=1e-6)
    test_points = scattered_points(plots.latents_figure(run_dir, task_set="test").axes[0])
    assert len(test_points) == len(model.test_tasks) == 2
    with pytest.raises(PlotError, match=r"dimension\(s\) \[2\] do not exist"):
        plots.latents_figure(run_dir, dims=(0, 2))
    with pytest.raises(PlotError, match=r"two different latent dimensions to plot, got \[1, 1\]"):
        plots.latents_figure(run_dir, dims=(1, 1))


def test_rbf_figure_draws_k_gaussians_and_the_tasks(trained_runs):
    axis = plots.rbf_figure(trained_runs["rbf_pearl"], dim=1).axes[0]
    assert len(axis.get_lines()) == 9  # the default n_rbf
    assert len(scattered_points(axis)) == tiny_pearl_kwargs()["n_train_tasks"]
    assert max(line.get_ydata().max() for line in axis.get_lines()) == pytest.approx(1.0, abs=1e-3)


def test_rbf_figure_needs_an_rbf_policy(trained_runs):
    with pytest.raises(PlotError, match="uses IdentityTransform as latent transform, not the RBF layer"):
        plots.rbf_figure(trained_runs["vanilla_pearl"])


def test_latents_needs_model_and_config(tmp_path):
    write_config(tmp_path, "rbf_pearl", POINT, seed=1)
    with pytest.raises(PlotError, match=r"model\.zip does not exist"):
        plots.latents_figure(tmp_path)


# -- ablation ------------------------------------------------------------------------------------------


def write_ablation_run(logdir: Path, number: int, k: int, returns: list[float]) -> Path:
    """An RBF-PEARL racer run with ``n_rbf = k`` whose meta-test return is ``returns[i]`` at evaluation i."""
    task_returns = np.repeat(np.array(returns, dtype=float)[:, None], N_TASKS, axis=1)
    run_dir = write_run(logdir, "rbf_pearl", RACER, number, task_returns, META_STEPS[: len(returns)])
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    # k = 9 is the policy's default, which a run's config does not spell out.
    config["hyperparams"] = {"policy_kwargs": {} if k == 9 else {"n_rbf": k}}
    (run_dir / "config.yml").write_text(yaml.safe_dump(config))
    return run_dir


def test_ablation_groups_final_returns_by_the_hyperparameter(tmp_path):
    finals = {3: [1.0, 3.0], 9: [5.0], 15: [2.0, 2.0, 2.0]}
    runs = [(k, value) for k, values in finals.items() for value in values]
    for number, (k, value) in enumerate(runs, start=1):
        write_ablation_run(tmp_path, number, k, [0.0, value])
    figure = plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", references=())
    line = figure.axes[0].get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), [3, 9, 15])
    np.testing.assert_allclose(line.get_ydata(), [2.0, 5.0, 2.0])
    # A second log folder (the main grid's default-k runs) adds its runs to the points.
    write_run(tmp_path / "main", "rbf_pearl", RACER, 1, np.full((2, N_TASKS), 8.0), META_STEPS[:2])
    figure = plots.ablation_figure([tmp_path, tmp_path / "main"], RACER, "policy_kwargs.n_rbf", references=())
    np.testing.assert_allclose(figure.axes[0].get_lines()[0].get_ydata(), [2.0, 6.5, 2.0])
    with pytest.raises(PlotError, match="does not set 'kl_lambda'"):
        plots.ablation_figure(tmp_path, RACER, "kl_lambda", references=())
    with pytest.raises(PlotError, match="No runs of SocialRL/Racer-v0 for mlp_pearl"):
        plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", algo="pearl", references=())


def test_ablation_last_averages_each_runs_last_meta_tests(tmp_path):
    write_ablation_run(tmp_path, 1, 3, [0.0, 2.0, 4.0])
    write_ablation_run(tmp_path, 2, 3, [0.0, 6.0, 8.0])
    write_ablation_run(tmp_path, 3, 9, [9.0, 1.0, 3.0])
    figure = plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", last=2, references=())
    # k = 3: the runs' last-two means are 3 and 7; k = 9: 2.
    np.testing.assert_allclose(figure.axes[0].get_lines()[0].get_ydata(), [5.0, 2.0])
    assert "mean of the last 2" in figure.axes[0].get_ylabel()
    with pytest.raises(PlotError, match="at least that many"):
        plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", last=4, references=())
    with pytest.raises(PlotError, match="last must be >= 1"):
        plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", last=0, references=())


def test_ablation_draws_the_references_mean_and_std_as_levels(tmp_path):
    write_ablation_run(tmp_path, 1, 3, [0.0, 2.0])
    for seed, value in enumerate([10.0, 14.0], start=1):
        write_run(tmp_path, "oracle_sac", RACER, seed, np.full((2, N_TASKS), value), META_STEPS[:2])
    write_run(tmp_path, "pearl", RACER, 1, np.full((2, N_TASKS), -1.0), META_STEPS[:2])
    with pytest.warns(UserWarning, match="for the reference\\(s\\) blind_sac"):
        figure = plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf")
    axis = figure.axes[0]
    levels = {line.get_label(): line.get_ydata()[0] for line in axis.get_lines() if line.get_linestyle() == "--"}
    assert levels == {"PEARL (n=1)": -1.0, "Oracle SAC (n=2)": 12.0}
    # The oracle's band spans one standard deviation (2) either side of its mean.
    assert sorted((patch.get_y(), patch.get_height()) for patch in axis.patches) == [(-1.0, 0.0), (10.0, 4.0)]
    with pytest.raises(PlotError, match="cannot also be a reference"):
        plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", references=["rbf_pearl"])
    with pytest.raises(PlotError, match=r"Unknown algorithm\(s\) orcale_sac; allowed: .*oracle_sac"):
        plots.ablation_figure(tmp_path, RACER, "policy_kwargs.n_rbf", references=["orcale_sac"])


def test_ablation_cli_prints_each_seeds_point_and_the_references(tmp_path, capsys):
    # write_ablation_run's number is also the run's seed.
    write_ablation_run(tmp_path, 2, 3, [0.0, 3.0])
    write_ablation_run(tmp_path, 1, 3, [0.0, 1.0])
    write_ablation_run(tmp_path, 3, 9, [0.0, 5.0])
    write_run(tmp_path, "pearl", RACER, 4, np.full((2, N_TASKS), -1.0), META_STEPS[:2])
    output = tmp_path / "ablation.png"
    plots.main(["ablation", str(tmp_path), "--env", RACER, "--references", "pearl", "-o", str(output)])
    assert output.is_file()
    assert capsys.readouterr().out.splitlines() == [
        "| RBF-PEARL: policy_kwargs.transform_units | runs | score per seed | mean ± std |",
        "|---|---|---|---|",
        "| 3 | 2 | 1: 1.00, 2: 3.00 | 2.0 ± 1.0 |",
        "| 9 | 1 | 3: 5.00 | 5.0 ± 0.0 |",
        "| PEARL (reference) | 1 | 4: -1.00 | -1.0 ± 0.0 |",
    ]


def test_ablation_cli_rejects_last_below_one(tmp_path, capsys):
    write_ablation_run(tmp_path, 1, 3, [0.0, 2.0])
    with pytest.raises(SystemExit):
        plots.main(["ablation", str(tmp_path), "--env", RACER, "--last", "0", "--references", "-o", "a.png"])
    assert "--last must be >= 1 meta-tests, got 0." in capsys.readouterr().err


# -- compute per cell ----------------------------------------------------------------------------------


def test_segment_total_sums_the_segments_of_a_resumed_counter():
    # Two segments (killed at 30 s, resumed from 0) with unlogged rows in between: 30 + 25.
    counter = np.array([np.nan, 10.0, 30.0, np.nan, 5.0, 25.0])
    assert plots.segment_total(counter) == pytest.approx(55.0)
    assert np.isnan(plots.segment_total(np.array([np.nan, np.nan])))


def write_csv(run_dir: Path, header: list[str], rows: list[list[str]]) -> None:
    (run_dir / "progress.csv").write_text("\n".join(",".join(row) for row in [header, *rows]) + "\n")


def test_compute_table_reports_cpu_minutes_per_cell(logdir):
    # Every run of the fixture gets a progress.csv: PEARL runs with time/cpu_seconds (PEARL seed 2 resumed
    # once), SAC-200 runs with per-task CPU seconds, the racer's RBF-PEARL with SB3's wall clock only.
    for (algo, env_id), runs in RETURNS.items():
        for seed in range(1, len(runs) + 1):
            run_dir = logdir / algo / f"{plots.env_slug(env_id)}_{seed}"
            if algo == "sac200":
                header = ["time/total_timesteps", "time/task_seconds", "time/task_cpu_seconds"]
                write_csv(run_dir, header, [["200", "50", "30"], ["400", "50", "30"]])
            elif algo == "rbf_pearl" and env_id == RACER:
                write_csv(run_dir, ["time/total_timesteps", "time/time_elapsed"], [["100", "60"], ["300", "600"]])
            elif algo == "pearl" and seed == 2 and env_id == POINT:
                # Killed at 120 s wall before CPU time was logged, resumed with it: 120 s wall + 120 s CPU.
                rows = [["100", "60", ""], ["200", "120", ""], ["200", "10", "30"], ["300", "100", "120"]]
                write_csv(run_dir, ["time/total_timesteps", "time/time_elapsed", "time/cpu_seconds"], rows)
            elif algo == "pearl" and seed == 2:
                rows = [["100", "60"], ["200", "120"], ["200", "30"], ["300", "120"]]
                write_csv(run_dir, ["time/total_timesteps", "time/cpu_seconds"], rows)
            else:
                write_csv(run_dir, ["time/total_timesteps", "time/cpu_seconds"], [["100", "60"], ["300", "180"]])
    table = plots.compute_table(logdir)
    rows = table_rows(table)
    # 180 s, and 120 + 120 s of CPU on the racer, 120 s wall + 120 s CPU on the point robot.
    assert rows["PEARL"] == ["3.5 (3-4) min, 2 runs", "3.5 (3-4) min wall, 2 runs"]
    # Columns in the paper's order: the racer, then the point robot.
    assert rows["SAC-200"] == ["n/a", "1.0 (1-1) min, 2 runs"]
    assert rows["RBF-PEARL"] == ["10.0 (10-10) min wall, 2 runs", "3.0 (3-3) min, 3 runs"]
    # CPU: 7 runs x 180 s + 240 s + 120 s + SAC-200 2 x 60 s = 1740 s; wall: 2 x 600 s + 120 s = 1320 s.
    assert "In all: 0.5 CPU hours and 0.4 wall hours." in table


def test_table_json_holds_the_markdown_cells_as_numbers(logdir, tmp_path):
    import json

    table = plots.final_table(logdir, reps=200, json_path=tmp_path / "table.json")
    cells = json.loads((tmp_path / "table.json").read_text())
    assert set(cells) == {"PEARL", "RBF-PEARL", "SAC-200", "SAC"}
    cell = cells["RBF-PEARL"][POINT]
    mean, std = seed_mean_std("rbf_pearl", POINT)
    assert cell["mean"] == pytest.approx(mean[-1]) and cell["std"] == pytest.approx(std[-1])
    assert cell["n_seeds"] == 3 and cell["iqm_ci"][0] <= cell["iqm"] <= cell["iqm_ci"][1]
    assert (
        f"(IQM {cell['iqm']:.2f} [{cell['iqm_ci'][0]:.2f}, {cell['iqm_ci'][1]:.2f}])"
        in table_rows(table)["RBF-PEARL"][1]
    )


def add_mean_estimate(run_dir: Path, shift: float) -> None:
    """Give a synthetic PEARL run a ``task_returns_mean`` (its own returns + ``shift``), as --eval-also mean does."""
    with np.load(run_dir / "evaluations.npz") as file:
        arrays = dict(file)
    np.savez(run_dir / "evaluations.npz", **arrays, task_returns_mean=arrays["task_returns"] + shift)
    edit_config(run_dir, eval={"n_explore_steps": 200, "posterior": "product", "also": ["mean"]})


def test_table_also_posterior_adds_an_unranked_row_per_variant_that_scored_it(logdir, tmp_path):
    import json

    for seed in (1, 2):
        add_mean_estimate(logdir / "rbf_pearl" / f"{plots.env_slug(RACER)}_{seed}", shift=10.0)
        edit_config(logdir / "pearl" / f"{plots.env_slug(RACER)}_{seed}", eval={"posterior": "product"})
    table = plots.final_table(logdir, envs=[RACER], reps=50, also_posterior="mean", json_path=tmp_path / "t.json")
    rows = [line.split(" | ")[0].removeprefix("| ") for line in table.splitlines() if line.startswith("| ")][1:]
    assert rows == ["PEARL", "RBF-PEARL", "RBF-PEARL (mean estimate)"]
    cells = json.loads((tmp_path / "t.json").read_text())
    mean, _ = seed_mean_std("rbf_pearl", RACER)
    assert cells["RBF-PEARL (mean estimate)"][RACER]["mean"] == pytest.approx(mean[-1] + 10.0)
    # 10 above every other row, yet not bold: it is the same runs scored another way.
    assert "**" not in table_rows(table)["RBF-PEARL (mean estimate)"][0]
    assert "Without such a row (some run did not score the mean estimate): PEARL on Racer." in table
    own = plots.final_table(logdir, envs=[RACER], reps=50)
    assert table_rows(own)["RBF-PEARL"] == table_rows(table)["RBF-PEARL"], "the other rows do not change"
    with pytest.raises(PlotError, match="row shows the 'product' estimate already"):
        plots.final_table(logdir, envs=[RACER], reps=50, also_posterior="product")
    with pytest.raises(PlotError, match="--also-posterior mean repeats --posterior"):
        plots.final_table(logdir, envs=[RACER], reps=50, posterior="mean", also_posterior="mean")


def test_compute_table_adds_each_phases_share_where_runs_logged_it(logdir):
    header = ["time/total_timesteps", "time/cpu_seconds", "time/collect_s", "time/train_s", "time/eval_s"]
    for (algo, env_id), runs in RETURNS.items():
        for seed in range(1, len(runs) + 1):
            run_dir = logdir / algo / f"{plots.env_slug(env_id)}_{seed}"
            if algo == "rbf_pearl":  # two iterations: 10 + 5 s collecting, 60 + 60 s training, 0 + 15 s testing
                write_csv(run_dir, header, [["100", "70", "10", "60", "0"], ["300", "150", "5", "60", "15"]])
            else:
                write_csv(run_dir, ["time/total_timesteps", "time/cpu_seconds"], [["100", "60"], ["300", "180"]])
    rows = table_rows(plots.compute_table(logdir, envs=[POINT]))
    assert rows["RBF-PEARL"] == ["2.5 (2-2) min, 3 runs; collect 10 %, train 80 %, eval 10 %"]
    assert rows["PEARL"] == ["3.0 (3-3) min, 2 runs"], "no split where none was logged"


def edit_config(run_dir: Path, **changes) -> None:
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    config.update(changes)
    (run_dir / "config.yml").write_text(yaml.safe_dump(config))


def test_settings_an_algorithm_never_reads_do_not_split_its_cell(logdir):
    # SAC-200 runs recorded a meta-test z estimate before train.py refused it; SAC never read it.
    edit_config(logdir / "sac200" / f"{plots.env_slug(POINT)}_2", eval_posterior="mean", eval={"posterior": "mean"})
    assert "SAC-200" in table_rows(plots.final_table(logdir, envs=[POINT], reps=50))
    edit_config(logdir / "rbf_pearl" / f"{plots.env_slug(POINT)}_2", eval_posterior="mean", eval={"posterior": "mean"})
    with pytest.raises(PlotError, match=r"_2 differs from rbf_pearl/SocialRL-PointRobot-v0_1 in eval"):
        plots.final_table(logdir, envs=[POINT], reps=50)


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        (lambda run: edit_config(run, seed=1), r"seed 1 appears 2 times \(rbf_pearl/SocialRL-Racer-v0_1, "),
        (lambda run: edit_config(run, n_timesteps=1000), r"_2 is unfinished \(last evaluation at 300 of 1000 steps\)"),
        (
            lambda run: edit_config(run, hyperparams={"kl_lambda": 1.0}),
            r"_2 differs from rbf_pearl/SocialRL-Racer-v0_1 in hyperparams.kl_lambda \(None vs 1.0\)",
        ),
        (
            lambda run: write_run(run.parent.parent, "rbf_pearl", RACER, 2, np.full((3, N_TASKS), np.nan), META_STEPS),
            r"_2 has non-finite meta-test returns",
        ),
    ],
)
def test_table_and_curves_refuse_runs_that_are_not_seeds_of_one_experiment(logdir, capsys, spoil, message):
    spoil(logdir / "rbf_pearl" / f"{plots.env_slug(RACER)}_2")
    with pytest.raises(PlotError, match=message):
        plots.final_table(logdir, envs=[RACER])
    with pytest.raises(PlotError, match="--allow-mixed"):
        plots.curves_figure(logdir, RACER)
    with pytest.warns(UserWarning, match=message):
        plots.final_table(logdir, envs=[RACER], allow_mixed=True)
    with pytest.raises(SystemExit):
        plots.main(["table", str(logdir), "--envs", RACER])
    assert "--allow-mixed" in capsys.readouterr().err


def test_a_finished_run_and_default_valued_keys_pass_the_cell_check(logdir):
    for number in (1, 2):
        edit_config(logdir / "rbf_pearl" / f"{plots.env_slug(RACER)}_{number}", n_timesteps=300)  # evaluated at the end
    edit_config(logdir / "rbf_pearl" / f"{plots.env_slug(RACER)}_1", hyperparams={"freeze_encoder": False})
    assert "Racer" in plots.final_table(logdir, envs=[RACER])


def test_table_and_curves_score_the_success_rate_where_runs_recorded_it(tmp_path):
    reach = "MetaWorldML1/reach-v3"
    for seed, rate in ((1, 0.25), (2, 0.75)):
        run_dir = write_run(tmp_path, "rbf_pearl", reach, seed, np.full((3, N_TASKS), 100.0), META_STEPS)
        with np.load(run_dir / "evaluations.npz") as data:
            arrays = dict(data)
        successes = (np.arange(N_TASKS) < rate * N_TASKS).astype(float)
        arrays["task_successes"] = np.tile(successes, (3, 1))[:, :, None]
        np.savez(run_dir / "evaluations.npz", **arrays)
    table = plots.final_table(tmp_path, [reach], reps=50, score="success")
    assert "| RBF-PEARL | 0.50 ± 0.25" in table.replace("**", "")
    assert "Final meta-test success rate" in table  # the caption names what the cells hold
    assert "last 2 meta-test success rates" in plots.final_table(tmp_path, [reach], reps=50, score="success", last=2)
    returns = plots.final_table(tmp_path, [reach], reps=50)
    assert "100" in returns and "Final meta-test return" in returns  # the return, as before
    figure = plots.curves_figure(tmp_path, reach, score="success")
    assert figure.axes[0].get_ylabel() == "meta-test success rate"
    plain = write_run(tmp_path / "plain", "rbf_pearl", reach, 1, np.zeros((3, N_TASKS)), META_STEPS)
    with pytest.raises(PlotError, match=r"no success record \('task_successes'\)"):
        plots.final_table(plain.parents[1], [reach], reps=50, score="success")


def test_npz_keys_lists_the_arrays_without_loading_them_and_names_a_damaged_file(tmp_path):
    np.savez(tmp_path / "evaluations.npz", timesteps=np.array([1]), task_returns_mean=np.zeros((1, 2, 1)))
    assert sorted(npz_keys(tmp_path / "evaluations.npz")) == ["task_returns_mean", "timesteps"]
    (tmp_path / "damaged.npz").write_bytes(b"not a zip")
    with pytest.raises(PlotError, match=r"damaged\.npz is not a readable \.npz archive of arrays"):
        npz_keys(tmp_path / "damaged.npz")
