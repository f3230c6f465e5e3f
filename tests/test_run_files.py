"""A run folder survives kills at any moment: atomic files, what counts as finished, repair on resume."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pathlib
import random
import signal
import time
import zipfile

import numpy as np
import pytest
from stable_baselines3.common.logger import CSVOutputFormat
from test_train import CrashAfterIteration, assert_same_run, tiny_config

from sb3_pearl.common.atomic_files import partial_path, replaced_on_success, savez_atomically
from sb3_pearl_zoo.experiment import find_run, is_finished, resume, run, run_or_continue
from sb3_pearl_zoo.run_logger import ContinuedCSVOutputFormat, truncate_progress


def killed_run(tmp_path: pathlib.Path, iterations: int = 3) -> tuple[pathlib.Path, object]:
    """A tiny RBF-PEARL run stopped after ``iterations`` iterations, with its checkpoint."""
    config = tiny_config("rbf_pearl", save_freq=1)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path / "killed", verbose=0, callbacks=[CrashAfterIteration(iterations)])
    return tmp_path / "killed" / "rbf_pearl" / "SocialRL-PointRobot-v0_1", config


# -- atomic writes ------------------------------------------------------------------------------------
def test_a_failed_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "evaluations.npz"
    savez_atomically(path, timesteps=np.arange(3))
    with pytest.raises(RuntimeError, match="disk full"), replaced_on_success(path) as partial:
        partial.write_bytes(b"half")
        raise RuntimeError("disk full")
    with np.load(path) as data:
        np.testing.assert_array_equal(data["timesteps"], np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluations.npz"]
    assert partial_path(path).name == ".evaluations.partial.npz"  # keeps the suffix savez would add


def test_csv_rows_match_sb3s_writer_and_new_columns_are_added(tmp_path):
    rows = [({"a": 1, "s": 'say "hi"'}, 0), ({"a": 2.5, "b": None}, 1), ({"c": 3, "a": 4}, 2)]
    ours, sb3 = ContinuedCSVOutputFormat(tmp_path / "ours.csv"), CSVOutputFormat(str(tmp_path / "sb3.csv"))
    for values, step in rows:
        for writer in (ours, sb3):
            writer.write(values, dict.fromkeys(values, ()), step)
    ours.close(), sb3.close()

    def table(name: str) -> list[dict[str, str]]:
        lines = (tmp_path / name).read_text().splitlines()
        header = lines[0].split(",")
        return [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]

    assert table("ours.csv") == table("sb3.csv")  # same cells (SB3 orders new columns by a set's order)
    continued = ContinuedCSVOutputFormat(tmp_path / "ours.csv")  # a resumed run appends
    continued.write({"a": 5}, {"a": ()}, 3)
    continued.close()
    assert [row["a"] for row in table("ours.csv")] == ["1", "2.5", "4", "5"]


def test_a_partial_last_progress_row_is_dropped(tmp_path):
    path = tmp_path / "progress.csv"
    path.write_text("time/total_timesteps,x\n100,1\n200,2\n300,3\n40")  # killed while writing row 4
    assert truncate_progress(path, max_timesteps=200) == 2
    assert path.read_text() == "time/total_timesteps,x\n100,1\n200,2\n"
    path.write_text("time/total_timesteps,x\n100,1\n200\n")  # a row with too few fields
    assert truncate_progress(path, max_timesteps=1000) == 1
    assert path.read_text() == "time/total_timesteps,x\n100,1\n"


# -- what counts as finished, and repair on resume ------------------------------------------------------
@pytest.mark.parametrize("damage", ["empty", "half", "missing data"])
def test_a_model_cut_short_is_not_finished_and_the_run_resumes(tmp_path, damage):
    reference = run(tiny_config("rbf_pearl", save_freq=1), tmp_path / "straight", verbose=0)
    folder, config = killed_run(tmp_path)
    whole = (reference / "model.zip").read_bytes()
    if damage == "empty":
        (folder / "model.zip").write_bytes(b"")
    elif damage == "half":
        (folder / "model.zip").write_bytes(whole[: len(whole) // 2])
    else:
        with zipfile.ZipFile(folder / "model.zip", "w") as archive:
            archive.writestr("policy.pth", b"")
    assert is_finished(reference, config)
    assert not is_finished(folder, config)
    assert find_run(tmp_path / "killed", config) == folder
    assert run_or_continue(config, tmp_path / "killed", verbose=0) == (folder, "resumed")
    assert_same_run(folder, reference)


def test_a_model_of_fewer_steps_is_not_finished(tmp_path):
    reference = run(tiny_config("rbf_pearl"), tmp_path, verbose=0)
    config = tiny_config("rbf_pearl")
    longer = tiny_config("rbf_pearl")
    longer.n_timesteps = config.n_timesteps * 2
    assert is_finished(reference, config) and not is_finished(reference, longer)


@pytest.mark.parametrize("log", ["evaluations.npz", "progress.csv"])
def test_logs_damaged_after_the_checkpoint_are_restored_from_it(tmp_path, log):
    reference = run(tiny_config("rbf_pearl", save_freq=1), tmp_path / "straight", verbose=0)
    folder, _ = killed_run(tmp_path)
    (folder / log).write_bytes(b"")  # a kill while an older version rewrote it in place
    resume(folder, verbose=0)
    assert_same_run(folder, reference)


def test_damaged_evaluations_without_a_copy_are_refused_with_the_file_named(tmp_path):
    folder, _ = killed_run(tmp_path)
    (folder / "checkpoint" / "evaluations.npz").unlink()  # a checkpoint from before copies were kept
    (folder / "evaluations.npz").write_bytes(b"")
    with pytest.raises(RuntimeError, match=r"evaluations.npz is damaged .* Delete .* to resume"):
        resume(folder, verbose=0)


# -- kill anywhere --------------------------------------------------------------------------------------
def _train_in_child(config, log_folder: str) -> None:
    try:
        run_or_continue(config, log_folder, verbose=0)
    finally:
        os._exit(0)


def kill_anywhere(tmp_path: pathlib.Path, n_kills: int, seed: int) -> None:
    """Kill a tiny run (in a forked child, so no import time) with SIGKILL at ``n_kills`` random moments, each in its
    own folder, resume each (repeatedly if killed again), and compare the final files."""
    config = tiny_config("rbf_pearl", save_freq=1)
    start = time.perf_counter()
    reference = run(config, tmp_path / "straight", verbose=0)
    duration = time.perf_counter() - start
    # A fork server that has imported the package but run no torch operation: forking this process
    # instead would deadlock the child in torch's thread pool; spawning would import for seconds per kill.
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["sb3_pearl_zoo.experiment", "envs"])
    warm_up = context.Process(target=os.getpid)  # starts the fork server, so that no kill lands in its start-up
    warm_up.start()
    warm_up.join()
    generator = random.Random(seed)
    actions = []
    for index in range(n_kills):
        log_folder = tmp_path / f"killed_{index}"
        child = context.Process(target=_train_in_child, args=(config, str(log_folder)))
        child.start()
        time.sleep(generator.uniform(0.0, 1.2 * duration))
        with contextlib.suppress(ProcessLookupError):  # it finished (the fork server has reaped it)
            os.kill(child.pid, signal.SIGKILL)
        child.join()
        assert child.exitcode in (0, -signal.SIGKILL), f"the child failed: exit code {child.exitcode}"
        folder, action = run_or_continue(config, log_folder, verbose=0)
        actions.append(action)
        assert_same_run(folder, reference)
        leftovers = [path.name for path in folder.iterdir() if ".partial" in path.name or "checkpoint" in path.name]
        assert leftovers == [], leftovers
    # The kills fell before the run folder existed ("started"), while it trained ("resumed") or after it
    # finished ("skipped"); most must have interrupted training for the test to mean anything.
    assert actions.count("resumed") >= n_kills // 2, actions


def test_kill_anywhere_then_resume_gives_the_uninterrupted_run(tmp_path):
    kill_anywhere(tmp_path, n_kills=6, seed=0)


@pytest.mark.slow
def test_kill_anywhere_many_times(tmp_path):
    kill_anywhere(tmp_path, n_kills=40, seed=1)
