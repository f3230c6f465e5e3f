"""Pairwise comparisons: P(X > Y) against rliable, Welch's interval against its closed form, verdicts, errors."""

import json
import math

import numpy as np
import pytest
from rliable import metrics
from scipy import stats
from test_plots import META_STEPS, POINT, RACER, write_run

from sb3_pearl_zoo import plots
from sb3_pearl_zoo.plots import PlotError
from sb3_pearl_zoo.plots.compare import Comparison, compare_env, default_pairs, parse_pair, parse_pairs, welch_interval

N_TASKS = 5


def make_logdir(tmp_path, means: dict[str, float], env_id: str = POINT):
    """Three seeds of each algorithm on ``env_id``: every evaluation of every task is its mean plus unit noise."""
    rng = np.random.default_rng(1)
    for algo, mean in means.items():
        steps = np.array([200]) if algo == "sac200" else META_STEPS
        for seed in range(3):
            returns = mean + rng.normal(size=(len(steps), N_TASKS))
            write_run(tmp_path, algo, env_id, seed, returns, steps)
    return tmp_path


def test_probability_of_improvement_is_rliables_with_ties():
    rng = np.random.default_rng(0)
    x, y = rng.integers(0, 4, (3, 6)).astype(float), rng.integers(0, 4, (4, 6)).astype(float)
    assert plots.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    assert plots.probability_of_improvement(x, x) == pytest.approx(0.5)
    assert plots.probability_of_improvement(x + 10, y) == 1.0


def test_welch_interval_matches_its_closed_form():
    x, y = np.array([[1.0, 3.0], [2.0, 4.0], [4.0, 6.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])
    per_x, per_y = x.mean(axis=1), y.mean(axis=1)
    vx, vy = per_x.var(ddof=1) / 3, per_y.var(ddof=1) / 2
    dof = (vx + vy) ** 2 / (vx**2 / 2 + vy**2 / 1)
    half = stats.t.ppf(0.975, dof) * math.sqrt(vx + vy)
    difference, low, high = welch_interval(x, y)
    assert difference == pytest.approx(per_x.mean() - per_y.mean())
    assert (low, high) == pytest.approx((difference - half, difference + half))


def test_welch_interval_needs_two_seeds_a_side_and_is_a_point_without_spread():
    _, low, high = welch_interval(np.ones((1, 3)), np.zeros((3, 3)) + np.arange(3)[:, None])
    assert math.isnan(low) and math.isnan(high)
    assert welch_interval(np.full((3, 2), 2.0), np.full((2, 2), 0.5)) == (1.5, 1.5, 1.5)


@pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")  # arch, called by rliable
def test_probability_interval_is_rliables_seeded_bootstrap_whatever_the_other_pairs():
    from rliable import library

    rng = np.random.default_rng(3)
    scores = {
        "rbf_pearl": rng.normal(1, 1, (3, 4)),
        "mlp_pearl": rng.normal(0, 1, (3, 4)),
        "sac200": rng.normal(size=(2, 4)),
    }
    alone = compare_env(scores, [("rbf_pearl", "mlp_pearl")], reps=300, seed=5)[0]
    with_others = compare_env(scores, [("rbf_pearl", "sac200"), ("rbf_pearl", "mlp_pearl")], reps=300, seed=5)[1]
    assert alone == with_others
    np.random.seed(5)  # rliable 1.2 resamples from NumPy's global generator
    points, intervals = library.get_interval_estimates(
        {"pair": [scores["rbf_pearl"], scores["mlp_pearl"]]},
        lambda x, y: np.array([metrics.probability_of_improvement(x, y)]),
        reps=300,
        random_state=np.random.RandomState(5),
    )
    assert alone.probability == pytest.approx(points["pair"][0])
    assert alone.probability_ci == pytest.approx((intervals["pair"][0, 0], intervals["pair"][1, 0]))


@pytest.mark.parametrize(
    ("interval", "verdict"),
    [((1.0, 2.0), "RBF-PEARL better"), ((-2.0, -1.0), "PEARL better"), ((-1.0, 1.0), "unclear")],
)
def test_verdict_reads_the_side_of_zero(interval, verdict):
    item = Comparison("rbf_pearl", "mlp_pearl", sum(interval) / 2, interval, 0.5, (0.4, 0.6), (3, 3))
    assert item.verdict == verdict
    assert Comparison("rbf_pearl", "mlp_pearl", 1.0, (math.nan, math.nan), 0.5, (0.5, 0.5), (1, 3)).verdict == (
        "too few seeds"
    )
    assert Comparison("rbf_pearl", "mlp_pearl", 1.0, (1.0, 1.0), 1.0, (1.0, 1.0), (3, 3)).verdict == "RBF-PEARL better"


def test_default_pairs_ask_the_papers_questions_among_the_algorithms_present():
    assert default_pairs(["rbf_pearl", "mlp_pearl", "sac200", "oracle_sac"]) == [
        ("rbf_pearl", "mlp_pearl"),
        ("mlp_pearl", "sac200"),
        ("rbf_pearl", "sac200"),
    ]
    assert default_pairs(["rl2", "maml_ppo", "blind_sac", "vanilla_pearl"]) == [
        ("vanilla_pearl", "blind_sac"),
        ("maml_ppo", "blind_sac"),
        ("rl2", "blind_sac"),
    ]


def test_parse_pair_resolves_aliases_and_refuses_bad_text():
    assert parse_pair("rbf_pearl:pearl") == ("rbf_pearl", "mlp_pearl")
    assert parse_pair(" rbf_pearl : sac200 ") == ("rbf_pearl", "sac200")
    for text in ("rbf_pearl", "rbf_pearl:", "a:b:c", "pearl:mlp_pearl"):
        with pytest.raises(PlotError, match="pair"):
            parse_pair(text)
    with pytest.raises(PlotError, match="more than once: rbf_pearl:mlp_pearl"):
        parse_pairs(["rbf_pearl:pearl", "rbf_pearl:mlp_pearl"])
    # A misspelt name is an error, not a pair dropped for lack of runs.
    with pytest.raises(
        PlotError, match=r"Unknown algorithm 'rbf_perl' in the pair 'rbf_perl:sac200'; allowed: .*mlp_pearl"
    ):
        parse_pairs(["rbf_pearl:mlp_pearl", "rbf_perl:sac200"])


def test_report_separates_clearly_different_algorithms_and_writes_json(tmp_path):
    logdir = make_logdir(tmp_path / "logs", {"rbf_pearl": 10.0, "mlp_pearl": 0.0, "sac200": 9.9})
    report = plots.comparison_report(logdir, reps=200, json_path=tmp_path / "compare.json")
    assert "| RBF-PEARL vs PEARL | 3 vs 3 |" in report
    cells = json.loads((tmp_path / "compare.json").read_text())
    assert set(cells) == {"RBF-PEARL vs PEARL", "PEARL vs SAC-200", "RBF-PEARL vs SAC-200"}
    clear = cells["RBF-PEARL vs PEARL"][POINT]
    assert clear["verdict"] == "RBF-PEARL better" and clear["probability_of_improvement"] == 1.0
    assert 0 < clear["difference_ci"][0] < clear["difference_ci"][1] < 20
    assert cells["PEARL vs SAC-200"][POINT]["verdict"] == "SAC-200 better"
    assert cells["RBF-PEARL vs SAC-200"][POINT]["verdict"] == "unclear"


def test_report_scores_the_last_meta_tests_as_the_table_does(tmp_path):
    logdir = make_logdir(tmp_path, {"rbf_pearl": 10.0, "mlp_pearl": 0.0})
    report = plots.comparison_report(logdir, pairs=["rbf_pearl:pearl"], last=2, reps=50)
    runs = plots.load_env_runs(logdir, POINT)
    expected = np.mean([run.task_returns[-2:].mean() for run in runs["rbf_pearl"]]) - np.mean(
        [run.task_returns[-2:].mean() for run in runs["mlp_pearl"]]
    )
    assert f"| RBF-PEARL vs PEARL | 3 vs 3 | {expected:+.2f} [" in report


def test_report_refuses_pairs_without_runs_and_bad_scores(tmp_path):
    logdir = make_logdir(tmp_path, {"rbf_pearl": 1.0, "mlp_pearl": 0.0})
    with pytest.raises(PlotError, match="No env has runs of both algorithms of the pairs asked for"):
        plots.comparison_report(logdir, pairs=["rbf_pearl:sac200"])
    with pytest.raises(PlotError, match="Point robot: no runs of both algorithms of rbf_pearl:sac200"):
        plots.comparison_report(logdir, envs=[POINT], pairs=["rbf_pearl:sac200"])
    with pytest.raises(PlotError, match="same test tasks"):
        compare_env({"rbf_pearl": np.zeros((3, 4)), "mlp_pearl": np.zeros((3, 5))}, [("rbf_pearl", "mlp_pearl")])
    with pytest.raises(PlotError, match="Non-finite meta-test scores in PEARL"):
        compare_env({"rbf_pearl": np.zeros((3, 4)), "mlp_pearl": np.full((3, 4), np.nan)}, [("rbf_pearl", "mlp_pearl")])
    only_reference = make_logdir(tmp_path / "other", {"oracle_sac": 1.0})
    with pytest.raises(PlotError, match="a default pair"):
        plots.comparison_report(only_reference)


def test_report_names_envs_a_pair_could_not_be_compared_on(tmp_path):
    logdir = make_logdir(tmp_path, {"rbf_pearl": 1.0, "mlp_pearl": 0.0})
    make_logdir(tmp_path, {"rbf_pearl": 1.0}, env_id=RACER)
    report = plots.comparison_report(logdir, pairs=["rbf_pearl:pearl"], reps=20)
    assert "### Point robot" in report and "### Racer" not in report
    assert "Not compared (no runs of both algorithms): Racer (rbf_pearl:mlp_pearl)." in report


def test_report_checks_only_the_compared_cells(tmp_path):
    logdir = make_logdir(tmp_path, {"rbf_pearl": 1.0, "mlp_pearl": 0.0})
    first = write_run(logdir, "oracle_sac", POINT, 0, np.zeros((3, N_TASKS)), META_STEPS)
    first.rename(first.with_name(f"{plots.env_slug(POINT)}_5"))
    write_run(logdir, "oracle_sac", POINT, 0, np.zeros((3, N_TASKS)), META_STEPS)  # seed 0 again: a bad cell
    with pytest.raises(PlotError, match="seed 0 appears"):
        plots.final_table(logdir)
    assert "RBF-PEARL vs PEARL" in plots.comparison_report(logdir, reps=20)


def test_compare_command_prints_the_report(tmp_path, capsys):
    logdir = make_logdir(tmp_path, {"rbf_pearl": 10.0, "mlp_pearl": 0.0})
    plots.main(["compare", str(logdir), "--reps", "50", "--last", "3"])
    assert "RBF-PEARL vs PEARL" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        plots.main(["compare", str(logdir), "--reps", "0"])
    assert "--reps must be >= 1, got 0" in capsys.readouterr().err
