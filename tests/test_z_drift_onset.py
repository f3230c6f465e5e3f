"""z_drift_onset: the probe's records on a cheap env, and the critics' pull it reads from train()."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from research.experiments import z_drift_onset

POINT = "SocialRL/PointRobot-v0"


def test_the_probe_records_each_chunk_after_the_first_iteration(tmp_path):
    out = tmp_path / "onset.json"
    z_drift_onset.main(
        ["--env", POINT, "--n-train-tasks", "10", "--steps", "4", "--chunk", "2", "--only", "PEARL", "--out", str(out)]
    )
    result = json.loads(out.read_text())
    assert (result["env_id"], result["n_train_tasks"], list(result["runs"])) == (POINT, 10, ["PEARL"])
    rows = result["runs"]["PEARL"]["rows"]
    first_iteration = rows[0]["gradient_steps"] - 2  # the first iteration's gradient steps ran in build()
    assert first_iteration > 0
    assert [row["gradient_steps"] for row in rows] == [first_iteration + 2, first_iteration + 4]
    for row in rows:
        assert set(row) == {"gradient_steps", "kl", "critic_loss", "critic_pull", "kl_pull", "dq_dz"}
        assert all(np.isfinite(value) and value >= 0 for value in row.values())


def test_the_kl_pull_is_kl_lambda_times_the_posterior_means_and_the_critic_pull_is_recorded_per_step():
    model = z_drift_onset.build(POINT, "mlp_pearl", {"kl_lambda": 0.5}, n_train_tasks=10, seed=0)
    pull = z_drift_onset.CriticPull(model)
    model.train(3, model.batch_size)
    assert len(pull.values) == 3  # one record per gradient step: only the encoder's z requires a gradient
    assert pull.take() > 0 and pull.values == []
    pull.handle.remove()
    state = np.random.get_state()
    measures = z_drift_onset.fresh_batch_measures(model)
    np.random.set_state(state)
    tasks = np.random.choice(model.n_train_tasks, model.meta_batch_size, replace=False)
    with torch.no_grad():
        mean, _ = model.encoder.posterior(model.replay_buffer.sample_context(tasks, model.context_batch_size))
    assert measures["kl_pull"] == pytest.approx(0.5 * float(mean.abs().mean()), rel=1e-5)


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit, match="--chunk"):
        z_drift_onset.main(["--steps", "5", "--chunk", "10"])
    with pytest.raises(SystemExit, match="Unknown configurations"):
        z_drift_onset.main(["--only", "SAC"])
