"""The generalisation study's summary: cells by changed setting, and the gap against same-budget references."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import yaml

from research.experiments import generalisation_summary
from sb3_pearl_zoo.experiment import resolve_config

ENV_ID = "SocialRL/GazeControl-v0"
SLUG = "SocialRL-GazeControl-v0"


def write_run(
    grid: pathlib.Path,
    algo: str,
    number: int,
    returns: list[float],
    n_timesteps: int | None = None,
    overrides: dict | None = None,
) -> None:
    """A run folder with the config.yml keys and the evaluations.npz arrays that the summary reads."""
    config = resolve_config(algo, ENV_ID, overrides=overrides, n_timesteps=n_timesteps)
    run_dir = grid / algo / f"{SLUG}_{number}"
    run_dir.mkdir(parents=True)
    record = {
        "algo": algo,
        "env_id": ENV_ID,
        "seed": number - 1,
        "n_timesteps": config.n_timesteps,
        "eval_freq": config.eval_freq,
        "env_kwargs": config.env_kwargs,
        "hyperparams": config.hyperparams,
        "eval": {"posterior": "product"},
    }
    (run_dir / "config.yml").write_text(yaml.safe_dump(record))
    task_returns = np.repeat(np.asarray(returns, dtype=np.float64)[:, None, None], 4, axis=1)
    np.savez(
        run_dir / "evaluations.npz",
        timesteps=np.arange(1, len(returns) + 1) * 1000,
        results=task_returns[..., 0],
        task_returns=task_returns,
    )


def test_a_budget_grid_scores_against_its_own_references(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    grid = tmp_path / "budget"
    changes = {"n_train_tasks": 1000}
    write_run(grid, "rbf_pearl", 1, [0, 0, 880, 880], n_timesteps=300_000, overrides=changes)
    write_run(grid, "rbf_pearl", 2, [0, 0, 900, 900], n_timesteps=300_000, overrides=changes)
    write_run(grid, "blind_sac", 1, [0, 0, 850, 850], n_timesteps=300_000)
    write_run(grid, "oracle_sac", 1, [0, 0, 950, 950], n_timesteps=300_000)

    result = generalisation_summary.summarise(tmp_path, last=2)

    (cell,) = result["cells"]  # the references are not cells of their own
    assert cell["changed"] == {"n_timesteps": 300_000, "n_train_tasks": 1000}
    assert cell["n_seeds"] == 2
    assert cell["references"]["blind"] == pytest.approx(850)
    assert cell["references"]["oracle"] == pytest.approx(950)
    assert cell["product"]["mean"] == pytest.approx(890)
    assert cell["product"]["gap_closed"] == pytest.approx(0.4)
    assert {run["seed"] for run in result["runs"]} == {0, 1}


def test_without_references_a_cell_has_no_gap(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    write_run(tmp_path / "tasks", "rbf_pearl", 1, [800, 820])

    (cell,) = generalisation_summary.summarise(tmp_path, last=2)["cells"]

    assert cell["changed"] == {}
    assert "references" not in cell
    assert "gap_closed" not in cell["product"]
    assert cell["product"]["mean"] == pytest.approx(810)


def test_references_at_another_budget_are_not_used(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    grid = tmp_path / "budget"
    write_run(grid, "rbf_pearl", 1, [880, 880], n_timesteps=300_000)
    write_run(grid, "blind_sac", 1, [850, 850])  # the cpu scale's 250,000 steps
    write_run(grid, "oracle_sac", 1, [950, 950])

    (cell,) = generalisation_summary.summarise(tmp_path, last=2)["cells"]

    assert "references" not in cell
    assert "gap_closed" not in cell["product"]


def test_reference_runs_are_listed_per_setting(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    grid = tmp_path / "refcheck"  # a grid of reference runs only
    write_run(grid, "oracle_sac", 1, [900, 940], overrides={"n_train_tasks": 1000})
    write_run(grid, "oracle_sac", 2, [920, 960], overrides={"n_train_tasks": 1000})
    write_run(grid, "oracle_sac", 3, [800, 800])

    result = generalisation_summary.summarise(tmp_path, last=1)

    assert result["cells"] == []
    by_change = {json.dumps(row["changed"]): row for row in result["reference_cells"]}
    default, more_tasks = by_change["{}"], by_change['{"n_train_tasks": 1000}']
    assert default["changed"] == {} and default["seeds"] == {"2": pytest.approx(800)}
    assert more_tasks["changed"] == {"n_train_tasks": 1000}
    assert more_tasks["n_seeds"] == 2
    assert more_tasks["mean"] == pytest.approx(950)
    assert more_tasks["std"] == pytest.approx(10)
    assert "Oracle SAC" in generalisation_summary.reference_markdown(result)


def test_another_task_family_is_a_changed_setting(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    family = {"env_kwargs": {"pan_step": 0.08}}
    write_run(tmp_path / "family", "rbf_pearl", 1, [800, 820], overrides=family)

    (cell,) = generalisation_summary.summarise(tmp_path, last=2)["cells"]

    assert cell["changed"] == {"env_kwargs": {"pan_step": 0.08}}


def test_references_of_another_task_family_are_not_used(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    grid, family = tmp_path / "family", {"env_kwargs": {"pan_step": 0.08}}
    write_run(grid, "rbf_pearl", 1, [880, 880], overrides=family)
    write_run(grid, "blind_sac", 1, [850, 850])  # the default family
    write_run(grid, "oracle_sac", 1, [950, 950])
    write_run(grid, "rbf_pearl", 2, [900, 900])

    cells = {json.dumps(cell["changed"]): cell for cell in generalisation_summary.summarise(tmp_path, last=2)["cells"]}

    assert "references" not in cells[json.dumps(family)]
    assert cells["{}"]["references"]["blind"] == pytest.approx(850)


def test_references_run_with_two_settings_at_one_budget_are_refused(tmp_path, monkeypatch):
    """Pooling an oracle on 400 tasks with one on 1000 would score the cell against neither."""
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    grid = tmp_path / "budget"
    write_run(grid, "rbf_pearl", 1, [880, 880])
    write_run(grid, "blind_sac", 1, [850, 850])
    write_run(grid, "oracle_sac", 1, [950, 950])
    write_run(grid, "oracle_sac", 2, [970, 970], overrides={"n_train_tasks": 1000})

    with pytest.raises(SystemExit, match=r"oracle_sac references .* different settings"):
        generalisation_summary.summarise(tmp_path, last=2)


def test_a_changed_policy_argument_is_named_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(generalisation_summary, "REFERENCES", tmp_path / "no_table.json")
    change = {"policy_kwargs": {"context_aggregation": "mean_pool"}}
    write_run(tmp_path / "set_encoder", "rbf_pearl", 1, [800, 820], overrides=change)

    (cell,) = generalisation_summary.summarise(tmp_path, last=2)["cells"]

    assert cell["changed"] == {"policy_kwargs.context_aggregation": "mean_pool"}
