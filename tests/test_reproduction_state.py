"""The re-run's state table: per-seed scores, CPU letters, costs and gap shares read from run folders."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import yaml

from research.scripts import reproduction_state
from sb3_pearl_zoo.plots.runs import PlotError

ENV_ID = "SocialRL/Racer-v0"
SLUG = "SocialRL-Racer-v0"


def write_run(
    results: pathlib.Path,
    algo: str,
    seed: int,
    returns: list[float],
    cpu: str | None = "AMD EPYC",
    mean_returns: list[float] | None = None,
    cpu_seconds: float = 600.0,
    number: int | None = None,
    resumed_on: list[str] | None = None,
) -> pathlib.Path:
    """A finished run folder (``<slug>_<number>``, by default seed + 1): one meta-test return per
    evaluation, equal on both of its two test tasks."""
    run_dir = results / algo / f"{SLUG}_{seed + 1 if number is None else number}"
    run_dir.mkdir(parents=True)
    config = {"algo": algo, "env_id": ENV_ID, "seed": seed, "eval": {"posterior": "product", "also": []}}
    if cpu is not None:
        config["resolved"] = {"cpu": cpu, **({"resumed_on": resumed_on} if resumed_on else {})}
    arrays = {"timesteps": np.arange(1, len(returns) + 1) * 1000}
    per_task = np.repeat(np.asarray(returns, dtype=float)[:, None], 2, axis=1)
    arrays.update(results=per_task, task_returns=per_task[:, :, None])
    if mean_returns is not None:
        config["eval"]["also"] = ["mean"]
        arrays["task_returns_mean"] = np.repeat(np.asarray(mean_returns, dtype=float)[:, None], 2, axis=1)[:, :, None]
    (run_dir / "config.yml").write_text(yaml.safe_dump(config))
    np.savez(run_dir / "evaluations.npz", **arrays)
    (run_dir / "progress.csv").write_text(
        f"time/cpu_seconds,time/time_elapsed\n{cpu_seconds / 2},{cpu_seconds}\n{cpu_seconds},{cpu_seconds * 2}\n"
    )
    return run_dir


@pytest.fixture
def results(tmp_path: pathlib.Path) -> pathlib.Path:
    """RBF-PEARL with two seeds (one on each CPU kind) and one seed each of the two references."""
    write_run(tmp_path, "rbf_pearl", 0, [0.0, 50.0, 60.0], cpu="Intel(R) Xeon(R) Processor", mean_returns=[0, 40, 50])
    write_run(tmp_path, "rbf_pearl", 1, [0.0, 60.0, 70.0], mean_returns=[0, 50, 60], cpu_seconds=1200.0)
    write_run(tmp_path, "blind_sac", 0, [10.0, 40.0, 40.0])
    write_run(tmp_path, "oracle_sac", 0, [10.0, 80.0, 80.0])
    return tmp_path


def test_rows_give_each_seed_its_score_estimate_cpu_and_cost(results):
    table = reproduction_state.state_table(results, last=2)
    rows = {line.split(" | ")[0].removeprefix("| "): line for line in table.splitlines() if line.startswith("| ")}
    # Seed 0: last 2 of [0, 50, 60] is 55 (mean estimate 45) on the Xeon; seed 1: 65 (55) on the EPYC.
    assert rows["RBF-PEARL, Racer"] == (
        "| RBF-PEARL, Racer | 55.0 (45.0) X | 65.0 (55.0) E | - | 60.0 ± 5.0 (50.0 ± 5.0) | 65.0 ± 5.0 "
        "| 10.0 X, 20.0 E |"
    )
    assert rows["Task-blind SAC, Racer"] == "| Task-blind SAC, Racer | 40.0 E | - | - |  |  | 10.0 E |"


def test_the_gap_share_is_the_closed_form_of_the_seed_means(results):
    table = reproduction_state.state_table(results, last=2)
    # (60 - 40) / (80 - 40) = 50 %; half the gap is 60.
    assert "- Racer: task-blind 40.0, oracle 80.0 (1/1 seeds), half the gap 60.0; RBF-PEARL 50% (2 seeds)." in table
    planned = len(reproduction_state.planned_cells())
    assert table.endswith(
        f"4 of the {planned} planned cells are exported (SAC-200's 0 runs are carried over and not counted)."
    )


def test_noted_cpus_fill_in_runs_that_did_not_record_one_and_must_agree(results):
    write_run(results, "blind_sac", 1, [40.0], cpu=None)
    assert "| 40.0 E | 40.0 ? |" in reproduction_state.state_table(results, last=1)
    (results / "cpus.yml").write_text("blind_sac/SocialRL-Racer-v0_2: Intel(R) Xeon(R) Processor\n")
    assert "| 40.0 E | 40.0 X |" in reproduction_state.state_table(results, last=1)
    (results / "cpus.yml").write_text("blind_sac/SocialRL-Racer-v0_1: Intel(R) Xeon(R) Processor\n")
    with pytest.raises(PlotError, match=r"records CPU 'AMD EPYC', but cpus\.yml notes"):
        reproduction_state.state_table(results, last=1)
    (results / "cpus.yml").write_text("blind_sac/SocialRL-Racer-v0_9: AMD EPYC\n")
    with pytest.raises(PlotError, match=r"names run folders that .* does not hold: blind_sac/SocialRL-Racer-v0_9"):
        reproduction_state.state_table(results, last=1)
    (results / "cpus.yml").write_text("blind_sac/SocialRL-Racer-v0_2: [unclosed\n")
    with pytest.raises(PlotError, match=r"cpus\.yml is not valid YAML"):
        reproduction_state.state_table(results, last=1)


def test_a_repeated_seed_is_an_error_not_a_silent_choice(results):
    run_dir = write_run(results, "oracle_sac", 1, [80.0])
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    (run_dir / "config.yml").write_text(yaml.safe_dump({**config, "seed": 0}))
    with pytest.raises(PlotError, match="not seeds of one finished cell: Oracle SAC: seed 0 appears 2 times"):
        reproduction_state.state_table(results, last=1)


def test_a_seed_without_a_column_is_an_error(results):
    write_run(results, "oracle_sac", 3, [80.0, 80.0])
    with pytest.raises(PlotError, match=r"has seed 3; the state table has columns for seeds 0, 1, 2 only"):
        reproduction_state.state_table(results, last=1)


def test_sac200_levels_seeds_from_config_and_a_resume_on_another_cpu_kind(results):
    # SAC-200 evaluates once; it is scored whatever --last is, and is no meta-RL method to set against the gap.
    write_run(results, "sac200", 0, [30.0], number=7)
    write_run(results, "sac200", 2, [50.0], number=3, resumed_on=["Intel(R) Xeon(R) Processor"])
    write_run(results, "rbf_pearl", 2, [0.0, 70.0, 80.0], mean_returns=[0, 60, 70])
    table = reproduction_state.state_table(results, last=2)
    assert "| SAC-200, Racer | 30.0 E | - | 50.0 E+X | 40.0 ± 10.0 | 40.0 ± 10.0 | 10.0 E, 10.0 E+X |" in table
    assert (
        "| RBF-PEARL, Racer | 55.0 (45.0) X | 65.0 (55.0) E | 75.0 (65.0) E | 65.0 ± 8.2 (55.0 ± 8.2) | 70.0 ± 8.2 |"
        in table
    )
    assert "RBF-PEARL 62% (3 seeds)." in table and "SAC-200 " not in table.split("seed means):")[1]
    assert "(SAC-200's 2 runs are carried over and not counted)" in table


def test_a_resume_on_another_model_of_the_same_cpu_kind_keeps_one_letter(results):
    write_run(results, "sac200", 0, [30.0], resumed_on=["AMD EPYC 9B14", "Intel Xeon", "AMD EPYC 7B13"])
    write_run(results, "sac200", 1, [50.0], resumed_on=["AMD EPYC 7B13"])
    table = reproduction_state.state_table(results, last=1)
    assert "| SAC-200, Racer | 30.0 E+X | 50.0 E | - |" in table


def test_an_oracle_level_with_the_blind_sac_has_no_gap_share(tmp_path):
    write_run(tmp_path, "rbf_pearl", 0, [50.0])
    write_run(tmp_path, "blind_sac", 0, [40.0])
    write_run(tmp_path, "oracle_sac", 0, [40.0])
    assert "RBF-PEARL n/a (oracle = task-blind) (1 seed)." in reproduction_state.state_table(tmp_path, last=1)


def test_write_replaces_only_the_marked_block(results, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"before\n{reproduction_state.START}\nold table\n{reproduction_state.END}\nafter\n")
    reproduction_state.main([str(results), "--last", "2", "--write", str(readme)])
    text = readme.read_text()
    assert text.startswith(f"before\n{reproduction_state.START}\n| run |") and text.endswith(
        f"{reproduction_state.END}\nafter\n"
    )
    assert "old table" not in text
    readme.write_text("no markers\n")
    with pytest.raises(SystemExit, match="needs exactly one"):
        reproduction_state.main([str(results), "--last", "2", "--write", str(readme)])
    with pytest.raises(SystemExit, match="does not exist; --write replaces the state-table block"):
        reproduction_state.main([str(results), "--last", "2", "--write", str(tmp_path / "missing.md")])


def test_a_cell_whose_runs_differ_in_settings_is_refused(results):
    # A seed scored without the mean estimate is another configuration: its cell is not averaged.
    write_run(results, "rbf_pearl", 2, [0.0, 70.0, 80.0])
    with pytest.raises(PlotError, match=r"rbf_pearl/SocialRL-Racer-v0_3 differs from .* in eval\.also"):
        reproduction_state.state_table(results, last=2)


def write_task_inference(
    run_dir: pathlib.Path, seed: int, test: tuple[float, float], train=(70.0, 60.0), still=None, **changes
):
    """A run's task-inference file (the keys the state table reads; ``still``: the zero action's test and
    training returns, which older files lack), with ``changes`` to its header."""
    header = {"algo": "rbf_pearl", "env_id": ENV_ID, "seed": seed, "posterior": "product", **changes}
    returns = {"test_own": test[0], "test_other": test[1], "train_own": train[0], "train_other": train[1]}
    # Per task: the mean again, +-5 around it on own z (two tasks), so each difference has standard error 5.
    for name, (own, other) in (("test", test), ("train", train)):
        returns.update({f"{name}_own_per_task": [own - 5, own + 5], f"{name}_other_per_task": [other, other]})
    if still is not None:
        returns.update(test_still=still[0], train_still=still[1])
    (run_dir / "task_inference_product.json").write_text(json.dumps({**header, **returns}))


def test_kept_task_inference_shows_own_z_against_another_tasks_z_over_the_seeds_that_have_it(results):
    assert "adapted z" not in reproduction_state.state_table(results, last=2)  # no run kept the check yet
    write_task_inference(results / "rbf_pearl" / f"{SLUG}_1", 0, test=(55.0, 50.0))
    write_task_inference(results / "rbf_pearl" / f"{SLUG}_2", 1, test=(60.0, 45.0), train=(80.0, 50.0), still=(48, 58))
    table = reproduction_state.state_table(results, last=2)
    # Test tasks: own 57.5 against other 47.5; training tasks: 75 against 55; the zero action from seed 1 alone.
    assert (
        "- RBF-PEARL, Racer (seeds 0, 1; 2 test and 2 training tasks): test tasks 57.5 against 47.5 (+10.0; "
        "seeds +5.0 ± 5.0, +15.0 ± 5.0); training tasks 75.0 against 55.0 (+20.0; seeds +10.0 ± 5.0, +30.0 ± 5.0); "
        "the zero action 48.0 and 58.0."
    ) in table


@pytest.mark.parametrize("changes", [{"posterior": "mean"}, {"env_id": "SocialRL/GazeControl-v0"}])
def test_a_task_inference_file_of_another_run_or_estimate_is_refused(results, changes):
    write_task_inference(results / "rbf_pearl" / f"{SLUG}_1", 0, test=(55.0, 50.0), **changes)
    with pytest.raises(PlotError, match="not this run"):
        reproduction_state.state_table(results, last=2)


def test_a_task_inference_file_of_another_seed_is_refused(results):
    write_task_inference(results / "rbf_pearl" / f"{SLUG}_1", 1, test=(55.0, 50.0))  # the folder holds seed 0
    with pytest.raises(PlotError, match="not this run"):
        reproduction_state.state_table(results, last=2)


def test_the_budget_rule_reads_only_runs_made_whole_on_the_epyc(results):
    # rbf_pearl seed 1 (20 min) and both references (10 min) ran on the EPYC; seed 0's 10 minutes on the Xeon
    # and a resume on the Xeon are not the rule's machine, even when they cost more.
    write_run(results, "mlp_pearl", 0, [0.0, 50.0, 60.0], cpu_seconds=3000.0)
    write_run(results, "vanilla_pearl", 0, [0.0, 50.0, 60.0], cpu_seconds=6000.0, resumed_on=["Intel Xeon"])
    write_run(results, "rbf_pearl_fp", 0, [0.0, 50.0, 60.0], cpu="Intel(R) Xeon(R)", cpu_seconds=9000.0)
    table = reproduction_state.state_table(results, last=2)
    assert "- Racer: 4 runs, the costliest 50.0 (PEARL seed 0); 1 above 45: PEARL seed 0 50.0." in table
    # PEARL seed 0 cut to 20 minutes and a seed 1 of 40: none above the rule.
    write_run(results, "mlp_pearl", 1, [0.0, 50.0, 60.0], cpu_seconds=2400.0)
    (results / "mlp_pearl" / f"{SLUG}_1" / "progress.csv").write_text("time/cpu_seconds\n1200.0\n")
    assert "- Racer: 5 runs, the costliest 40.0 (PEARL seed 1); none above 45." in (
        reproduction_state.state_table(results, last=2)
    )
    # A run that logged only the wall clock has no CPU minutes to hold against the rule, however long it took.
    wall = write_run(results, "mlp_pearl", 2, [0.0, 50.0, 60.0])
    (wall / "progress.csv").write_text("time/time_elapsed\n9000.0\n")
    assert "- Racer: 5 runs, the costliest 40.0 (PEARL seed 1); none above 45." in (
        reproduction_state.state_table(results, last=2)
    )
