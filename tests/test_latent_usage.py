"""latent_usage: the per-dimension KL and variance at the end of a run's progress.csv."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from research.experiments.latent_usage import latent_usage, summarise_cells


def write_progress(run_dir, rows: list[dict]) -> None:
    run_dir.mkdir(parents=True)
    pd.DataFrame(rows).to_csv(run_dir / "progress.csv", index=False)
    (run_dir / "config.yml").write_text(
        yaml.safe_dump({"algo": "rbf_pearl", "seed": 3, "hyperparams": {"kl_lambda": 0.01}})
    )


def test_the_last_iterations_are_averaged_and_collapsed_dimensions_counted(tmp_path):
    rows = [
        {
            "train/kl_dim_0": 9.0,
            "train/kl_dim_1": 9.0,
            "train/posterior_var_dim_0": 0.5,
            "train/posterior_var_dim_1": 0.5,
        },
        {"eval/mean_reward": 1.0},  # a meta-test row without training columns
        {
            "train/kl_dim_0": 4.0,
            "train/kl_dim_1": 0.2,
            "train/posterior_var_dim_0": 0.01,
            "train/posterior_var_dim_1": 0.8,
        },
        {
            "train/kl_dim_0": 6.0,
            "train/kl_dim_1": 0.4,
            "train/posterior_var_dim_0": 0.03,
            "train/posterior_var_dim_1": 0.6,
        },
    ]
    write_progress(tmp_path / "run", rows)

    result = latent_usage(tmp_path / "run", last=2, min_kl=1.0)

    np.testing.assert_allclose(result["kl_per_dim"], [5.0, 0.3])
    np.testing.assert_allclose(result["variance_per_dim"], [0.02, 0.7])
    assert result["kl_total"] == pytest.approx(5.3)
    assert (result["dims_used"], result["latent_dim"], result["iterations_averaged"]) == (1, 2, 2)
    assert (result["seed"], result["kl_lambda"]) == (3, 0.01)


def test_a_run_without_kl_columns_is_refused(tmp_path):
    write_progress(tmp_path / "sac", [{"eval/mean_reward": 1.0}])
    with pytest.raises(SystemExit, match="logs no train/kl_dim"):
        latent_usage(tmp_path / "sac", last=5, min_kl=1.0)


def test_the_kl_splits_into_the_variances_part_and_the_means_closed_form(tmp_path):
    # One dimension with variance 0.01 and mean 0 (all KL from the variance), one with variance 1 and mean 3
    # (all from the mean): KL = (var + mean^2 - 1 - ln var) / 2. With a constant variance the bound is exact.
    sharp = (0.01 - 1 - np.log(0.01)) / 2
    row = {
        "train/kl_dim_0": sharp,
        "train/kl_dim_1": 4.5,
        "train/posterior_var_dim_0": 0.01,
        "train/posterior_var_dim_1": 1.0,
    }
    write_progress(tmp_path / "run", [row, row])

    result = latent_usage(tmp_path / "run", last=2, min_kl=1.0)

    assert result["kl_variances"] == pytest.approx(sharp)
    assert result["kl_means_at_most"] == pytest.approx(4.5)
    assert result["kl_variances"] + result["kl_means_at_most"] == pytest.approx(result["kl_total"])


def test_with_varying_variances_the_remainder_bounds_the_means_share_from_above(tmp_path):
    # Two iterations of one dimension with mean 0 and variances 0.01 and 0.5: the means' share is 0, the
    # remainder (ln of the mean variance minus the mean of ln var) / 2 > 0, by Jensen.
    variances = np.array([0.01, 0.5])
    kls = (variances - 1 - np.log(variances)) / 2
    rows = [{"train/kl_dim_0": kl, "train/posterior_var_dim_0": v} for kl, v in zip(kls, variances, strict=True)]
    write_progress(tmp_path / "run", rows)

    result = latent_usage(tmp_path / "run", last=2, min_kl=1.0)

    jensen_gap = (np.log(variances.mean()) - np.log(variances).mean()) / 2
    assert result["kl_means_at_most"] == pytest.approx(jensen_gap)
    assert result["kl_means_at_most"] > 0


def test_runs_are_summed_up_per_cell_with_their_collapsed_seeds(tmp_path):
    def run(name: str, algo: str, seed: int, kls: list[float]) -> dict:
        run_dir = tmp_path / name
        row = {f"train/kl_dim_{dim}": kl for dim, kl in enumerate(kls)}
        row |= {f"train/posterior_var_dim_{dim}": 0.5 for dim in range(len(kls))}
        run_dir.mkdir()
        pd.DataFrame([row]).to_csv(run_dir / "progress.csv", index=False)
        (run_dir / "config.yml").write_text(
            yaml.safe_dump({"algo": algo, "env_id": "SocialRL/Racer-v0", "seed": seed, "hyperparams": {}})
        )
        return latent_usage(run_dir, last=1, min_kl=1.0)

    results = {
        "b1": run("b1", "vanilla_pearl", 1, [3.0, 0.1, 0.2]),
        "a": run("a", "rbf_pearl", 0, [2.0, 2.0, 2.0]),
        "b0": run("b0", "vanilla_pearl", 0, [5.0, 0.5, 1.5]),
    }

    cells = summarise_cells(results)

    assert [(cell["algo"], cell["seeds"]) for cell in cells] == [("rbf_pearl", [0]), ("vanilla_pearl", [0, 1])]
    vanilla = cells[1]
    assert vanilla["dims_used"] == [2, 1]
    assert vanilla["seeds_with_a_collapsed_dim"] == 2
    assert cells[0]["seeds_with_a_collapsed_dim"] == 0
    assert vanilla["kl_total_mean"] == pytest.approx((7.0 + 3.3) / 2)
    assert vanilla["kl_total_std"] == pytest.approx(np.std([7.0, 3.3]))


def test_a_cell_with_a_repeated_seed_is_refused(tmp_path):
    results = {}
    for name in ("first", "second"):
        row = {"train/kl_dim_0": 2.0, "train/posterior_var_dim_0": 0.5}
        write_progress(tmp_path / name, [row])
        results[name] = latent_usage(tmp_path / name, last=1, min_kl=1.0)
    with pytest.raises(SystemExit, match=r"seeds \[3, 3\] repeat"):
        summarise_cells(results)
