"""Run folders: numbering, config.yml, finding, continuing and resuming runs (the resumed run is the
uninterrupted one, for every algorithm), exporting finished runs, and surviving kills at any moment: atomic
files, what counts as finished, repair on resume."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import os
import pathlib
import random
import signal
import time
import zipfile

import numpy as np
import pytest
import torch as th
import yaml
from conftest import CrashAfterIteration, tiny_config, train_cli
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat

# research/ lives at the repository root, which pytest makes importable (setup.cfg: pythonpath = .).
from research.scripts.export_runs import export
from sb3_pearl import PEARL, IterationCallback
from sb3_pearl.common.atomic_files import partial_path, replaced_on_success, savez_atomically
from sb3_pearl.maml_ppo import MAMLPPO
from sb3_pearl.pearl.latent_transforms import DEFAULT_N_RBF
from sb3_pearl.rl2 import RL2
from sb3_pearl_zoo import config_file
from sb3_pearl_zoo.experiment import (
    configured_runs,
    find_run,
    is_finished,
    read_config,
    resolve_config,
    resume,
    run,
    run_or_continue,
    same_config,
    write_config,
)
from sb3_pearl_zoo.hyperparams import ConfigError
from sb3_pearl_zoo.run_logger import ContinuedCSVOutputFormat, truncate_progress


class CrashAfterSteps(BaseCallback):
    """Raises once the model has taken ``steps`` environment steps."""

    def __init__(self, steps: int):
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        if self.num_timesteps == self.steps:
            raise KeyboardInterrupt("simulated kill")
        return True


# Columns that measure the machine, not the run: they differ between any two runs.
TIMING_COLUMNS = ("time/fps", "time/time_elapsed", "time/cpu_seconds", "time/collect_s", "time/train_s", "time/eval_s")


def assert_same_run(folder: pathlib.Path, reference: pathlib.Path) -> None:
    """The final files of two runs hold the same model, evaluations and log rows."""
    model, expected = PEARL.load(folder / "model.zip"), PEARL.load(reference / "model.zip")
    for key in ("num_timesteps", "n_iterations", "_n_updates", "_episode_num"):
        assert getattr(model, key) == getattr(expected, key), key
    for (name, value), expected_value in zip(
        model.policy.state_dict().items(), expected.policy.state_dict().values(), strict=True
    ):
        assert th.equal(value, expected_value), name
    with np.load(folder / "evaluations.npz") as found, np.load(reference / "evaluations.npz") as wanted:
        assert found.files == wanted.files
        for key in wanted.files:
            np.testing.assert_array_equal(found[key], wanted[key], err_msg=key)
    assert progress_without_timing(folder) == progress_without_timing(reference)


def progress_without_timing(folder: pathlib.Path) -> list[dict[str, str]]:
    lines = (folder / "progress.csv").read_text().splitlines()
    header = lines[0].split(",")
    return [
        {key: value for key, value in zip(header, line.split(","), strict=True) if key not in TIMING_COLUMNS}
        for line in lines[1:]
    ]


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


# -- run folders and their config.yml ---------------------------------------------------------------------
def test_run_folders_count_up(tmp_path):
    for _ in range(2):
        assert train_cli(tmp_path, "sac200", "-params", "n_test_tasks:1") == 0
    assert sorted(path.name for path in (tmp_path / "sac200").iterdir()) == [
        "SocialRL-PointRobot-v0_1",
        "SocialRL-PointRobot-v0_2",
    ]


def test_configured_runs_lists_every_run_folder_with_its_config_and_nothing_else(tmp_path):
    first, second = tiny_config("rbf_pearl", seed=1), tiny_config("sac200", seed=2)
    for config, name in ((first, "SocialRL-PointRobot-v0_1"), (second, "SocialRL-PointRobot-v0_1")):
        (tmp_path / config.algo / name).mkdir(parents=True)
        write_config(tmp_path / config.algo / name, config, ["train.py"])
    (tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_2").mkdir()  # a folder whose run never wrote its config
    (tmp_path / "rbf_pearl" / "events_1").mkdir()
    assert list(configured_runs(tmp_path)) == [
        (tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1", first),
        (tmp_path / "sac200" / "SocialRL-PointRobot-v0_1", second),
    ]


def test_config_round_trip(tmp_path):
    assert train_cli(tmp_path, "rbf_pearl", "--seed", "3") == 0
    run_dir = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    with (run_dir / "config.yml").open() as file:
        content = yaml.safe_load(file)
    assert content["seed"] == 3 and content["scale"] == "cpu" and content["algo"] == "rbf_pearl"
    assert content["command"][content["command"].index("--seed") + 1] == "3"
    assert set(content["versions"]) >= {"sb3_pearl", "stable_baselines3", "torch", "gymnasium"}
    config = read_config(run_dir)
    assert config == tiny_config("rbf_pearl", seed=3)
    # Every constructor argument is recorded, defaults included, and the model was built with them.
    model = PEARL.load(run_dir / "model.zip")
    for key in ("kl_lambda", "reward_scale", "tau", "gamma", "buffer_size", "latent_dim", "context_batch_size"):
        assert getattr(model, key) == config.hyperparams[key], key
    assert model.policy.latent_transform == "rbf"
    assert list(model.policy.actor.transform.centres.shape) == [2, DEFAULT_N_RBF]


def test_config_yml_appears_only_when_complete(tmp_path, monkeypatch):
    # Parallel sweep runs read each other's config.yml (find_run) while one is being written: the file
    # must appear whole, never empty or half-dumped.
    config = tiny_config("rbf_pearl")
    exists_while_dumping = []
    real_dump = yaml.safe_dump

    def watching_dump(*args, **kwargs):
        exists_while_dumping.append((tmp_path / "config.yml").exists())
        return real_dump(*args, **kwargs)

    monkeypatch.setattr(yaml, "safe_dump", watching_dump)
    write_config(tmp_path, config, ["train.py"])
    assert exists_while_dumping == [False]
    assert [path.name for path in tmp_path.iterdir()] == ["config.yml"]
    assert read_config(tmp_path) == config
    (tmp_path / "config.yml").write_text("")
    with pytest.raises(ConfigError, match=r"does not hold a run configuration .* it holds None"):
        read_config(tmp_path)


def test_a_config_from_before_a_new_argument_is_the_same_run():
    # freeze_encoder was added to PEARL after runs had written their config.yml without it: such a run
    # is the same run as today's resolved config (the argument at its default), not a new one.
    config = resolve_config("rbf_pearl", "SocialRL/PointRobot-v0", device="cpu")
    older = dataclasses.replace(
        config, hyperparams={key: value for key, value in config.hyperparams.items() if key != "freeze_encoder"}
    )
    assert same_config(older, config) and same_config(config, older)
    # At a value other than the default it is another run.
    frozen = dataclasses.replace(config, hyperparams={**config.hyperparams, "freeze_encoder": True})
    assert not same_config(older, frozen)
    assert not same_config(config, resolve_config("rbf_pearl", "SocialRL/PointRobot-v0", seed=1, device="cpu"))


# -- finding, continuing and resuming runs ----------------------------------------------------------------
def test_continue_skips_finished_runs_resumes_killed_ones_and_starts_missing_ones(tmp_path):
    config = tiny_config("rbf_pearl", save_freq=1)
    other_seed = tiny_config("rbf_pearl", save_freq=1, seed=1)
    assert find_run(tmp_path, config) is None
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[CrashAfterIteration(3)])
    killed = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    assert find_run(tmp_path, config) == killed
    assert find_run(tmp_path, other_seed) is None  # another seed is another run
    assert find_run(tmp_path, dataclasses.replace(config, device="cpu")) == killed  # the device is not the run

    assert run_or_continue(config, tmp_path, verbose=0) == (killed, "resumed")
    assert PEARL.load(killed / "model.zip").num_timesteps == config.n_timesteps
    assert run_or_continue(config, tmp_path, verbose=0) == (killed, "skipped")
    started, action = run_or_continue(other_seed, tmp_path, verbose=0)
    assert (started.name, action) == ("SocialRL-PointRobot-v0_2", "started")
    assert sorted(path.name for path in (tmp_path / "rbf_pearl").iterdir()) == [killed.name, started.name]


def test_resume_continues_where_the_killed_run_stopped(tmp_path):
    config = tiny_config("rbf_pearl", save_freq=1)
    straight = run(config, tmp_path / "straight", verbose=0)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path / "killed", verbose=0, callbacks=[CrashAfterIteration(3)])
    killed = tmp_path / "killed" / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    assert (killed / "checkpoint" / "model.zip").is_file() and not (killed / "model.zip").exists()
    assert PEARL.load(killed / "checkpoint" / "model.zip").n_iterations == 3
    resume(killed, verbose=0)
    # A resume on the CPU the run started on notes nothing; the run stays the one its seed gives there.
    assert "resumed_on" not in yaml.safe_load((killed / "config.yml").read_text())["resolved"]

    # The counters continue, and with the restored random states the resumed run is the uninterrupted one.
    assert_same_run(killed, straight)
    steps = [line.split(",") for line in (killed / "progress.csv").read_text().splitlines()]
    column = steps[0].index("time/total_timesteps")
    assert [int(row[column]) for row in steps[1:]] == [240, 320, 400, 480]


def test_multitask_sac_resumes_from_its_last_checkpoint(tmp_path):
    config = tiny_config("oracle_sac", save_freq=40)

    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[CrashAfterSteps(60)])
    killed = tmp_path / "oracle_sac" / "SocialRL-PointRobot-v0_1"
    # The point robot's episodes are 20 steps: the checkpoint is the episode end at step 40.
    assert SAC.load(killed / "checkpoint" / "model.zip").num_timesteps == 40
    resume(killed, verbose=0)
    assert SAC.load(killed / "model.zip").num_timesteps == 80
    with np.load(killed / "evaluations.npz") as evaluations:
        assert list(evaluations["timesteps"]) == [40, 80]
    assert not (killed / "checkpoint").exists()


def test_maml_ppo_resumes_where_the_killed_run_stopped(tmp_path):
    config = tiny_config("maml_ppo", save_freq=1)
    straight = run(config, tmp_path / "straight", verbose=0)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path / "killed", verbose=0, callbacks=[CrashAfterIteration(1)])
    killed = tmp_path / "killed" / "maml_ppo" / "SocialRL-PointRobot-v0_1"
    assert MAMLPPO.load(killed / "checkpoint" / "model.zip").n_iterations == 1
    resume(killed, verbose=0)
    resumed_model, straight_model = MAMLPPO.load(killed / "model.zip"), MAMLPPO.load(straight / "model.zip")
    assert resumed_model.num_timesteps == straight_model.num_timesteps == 160
    for (name, resumed), straight_parameter in zip(
        resumed_model.policy.state_dict().items(), straight_model.policy.state_dict().values(), strict=True
    ):
        assert th.equal(resumed, straight_parameter), name
    with np.load(killed / "evaluations.npz") as resumed, np.load(straight / "evaluations.npz") as uninterrupted:
        np.testing.assert_array_equal(resumed["task_returns"], uninterrupted["task_returns"])


def test_rl2_resumes_from_its_last_checkpoint(tmp_path):
    config = tiny_config("rl2", save_freq=40)

    class RecordStart(BaseCallback):
        """Keeps the weights and the trial wrapper's task generator as training starts."""

        def _on_training_start(self) -> None:
            self.weights = {name: value.clone() for name, value in self.model.policy.state_dict().items()}
            self.task_rng_state = self.training_env.get_attr("task_rng")[0].bit_generator.state

        def _on_step(self) -> bool:
            return True

    start = RecordStart()
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[start, CrashAfterSteps(60)])
    killed = tmp_path / "rl2" / "SocialRL-PointRobot-v0_1"
    checkpoint = RL2.load(killed / "checkpoint" / "model.zip")
    # At the second rollout's start: the first rollout (40 steps) and its update are in it.
    assert checkpoint.num_timesteps == 40
    assert any(not th.equal(value, start.weights[name]) for name, value in checkpoint.policy.state_dict().items())
    # The trial wrapper's task draws are saved with the other generators, as they were after the rollout.
    rng_states = json.loads((killed / "checkpoint" / "rng_states.json").read_text())
    assert len(rng_states["wrappers"]["task_rng"]) == 1
    assert rng_states["wrappers"]["task_rng"][0] != start.task_rng_state
    resume(killed, verbose=0)
    assert RL2.load(killed / "model.zip").num_timesteps == 80
    with np.load(killed / "evaluations.npz") as evaluations:
        assert list(evaluations["timesteps"]) == [40, 80]


def test_a_wrappers_task_generator_is_captured_and_restored_through_json():
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_pearl.common.safe_storage import rng_states_from_plain, rng_states_to_plain
    from sb3_pearl.rl2.trial import RL2TrialWrapper
    from sb3_pearl_zoo.checkpoints import capture_rng_states, restore_rng_states

    env = DummyVecEnv([lambda: RL2TrialWrapper(gym.make("SocialRL/PointRobot-v0"), 5, tasks=[0, 1, 2], seed=3)])
    plain = json.loads(json.dumps(rng_states_to_plain(capture_rng_states(env))))
    first_draws = env.get_attr("task_rng")[0].integers(1000, size=5)
    restore_rng_states(rng_states_from_plain(plain), env)
    np.testing.assert_array_equal(env.get_attr("task_rng")[0].integers(1000, size=5), first_draws)


def test_resume_of_sac_baselines_skips_finished_tasks(tmp_path):
    config = tiny_config("sac200")

    class CrashOnSecondTask(IterationCallback):
        def _on_training_start(self) -> None:
            if (self.model.logger.dir or "").endswith("task_01"):
                raise KeyboardInterrupt("simulated kill")

    straight = run(config, tmp_path / "straight", verbose=0)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path / "killed", verbose=0, callbacks=[CrashOnSecondTask()])
    killed = tmp_path / "killed" / "sac200" / "SocialRL-PointRobot-v0_1"
    assert (killed / "tasks" / "task_00" / "result.npz").is_file()
    assert not (killed / "evaluations.npz").exists()
    resume(killed, verbose=0)
    with np.load(killed / "evaluations.npz") as resumed, np.load(straight / "evaluations.npz") as uninterrupted:
        np.testing.assert_array_equal(resumed["task_returns"], uninterrupted["task_returns"])


def test_resume_of_a_finished_run_is_an_error(tmp_path):
    run_dir = run(tiny_config("sac200"), tmp_path, verbose=0)
    with pytest.raises(ConfigError, match="is finished"):
        resume(run_dir, verbose=0)


# -- exporting finished runs ------------------------------------------------------------------------------
def test_export_copies_the_small_files_of_finished_runs_once(tmp_path):
    assert train_cli(tmp_path / "runs", "sac200") == 0
    with pytest.raises(KeyboardInterrupt):
        run(tiny_config("rbf_pearl", save_freq=1), tmp_path / "runs", verbose=0, callbacks=[CrashAfterIteration(1)])
    copied, unfinished, _ = export(tmp_path / "runs", tmp_path / "results")
    assert [path.parent.name for path in copied] == ["sac200"] and [path.parent.name for path in unfinished] == [
        "rbf_pearl"
    ]
    exported = tmp_path / "results" / "sac200" / "SocialRL-PointRobot-v0_1"
    assert sorted(path.name for path in exported.iterdir()) == ["config.yml", "evaluations.npz", "progress.csv"]
    assert export(tmp_path / "runs", tmp_path / "results")[0] == []  # already there


def test_a_resume_from_a_checkpoint_on_another_cpu_is_noted_once(tmp_path, monkeypatch):
    config = tiny_config("rbf_pearl", save_freq=1)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[CrashAfterIteration(1)])
    killed = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    started_on = yaml.safe_load((killed / "config.yml").read_text())["resolved"]["cpu"]
    monkeypatch.setattr(config_file, "this_cpu", lambda: "Other CPU")
    with pytest.raises(KeyboardInterrupt):  # the second crash: a second resume on that CPU adds nothing
        resume(killed, verbose=0, callbacks=[CrashAfterIteration(3)])
    resume(killed, verbose=0)
    resolved = yaml.safe_load((killed / "config.yml").read_text())["resolved"]
    assert (resolved["cpu"], resolved["resumed_on"]) == (started_on, ["Other CPU"])
    assert same_config(read_config(killed), config), "the note does not change which cell the run is"


def test_a_per_task_run_that_keeps_finished_tasks_notes_the_new_cpu(tmp_path, monkeypatch):
    run_dir = run(tiny_config("sac200"), tmp_path, verbose=0)
    (run_dir / "evaluations.npz").unlink()  # killed before its last task: the first stays finished
    (sorted((run_dir / "tasks").iterdir())[-1] / "result.npz").unlink()
    monkeypatch.setattr(config_file, "this_cpu", lambda: "Other CPU")
    resume(run_dir, verbose=0)
    assert yaml.safe_load((run_dir / "config.yml").read_text())["resolved"]["resumed_on"] == ["Other CPU"]


def test_a_restart_from_the_beginning_on_another_cpu_is_that_cpu_s_run(tmp_path, monkeypatch):
    # Killed before its first checkpoint, the run starts again from zero there: it is wholly the new CPU's.
    for algo in ("rbf_pearl", "oracle_sac", "sac200"):
        config = tiny_config(algo)
        run_dir = tmp_path / algo
        run_dir.mkdir()
        write_config(run_dir, config, ["train.py"])
        monkeypatch.setattr(config_file, "this_cpu", lambda: "Other CPU")
        resume(run_dir, verbose=0)
        resolved = yaml.safe_load((run_dir / "config.yml").read_text())["resolved"]
        assert resolved["cpu"] == "Other CPU" and "resumed_on" not in resolved, algo
        monkeypatch.undo()


def test_every_evaluation_of_the_long_sac_baseline_starts_from_the_meta_tests_state(tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_pearl_zoo.sac_baselines import SeededEvalCallback

    starts = []

    class RecordResets(gym.Wrapper):
        def reset(self, **kwargs):
            observation, info = self.env.reset(**kwargs)
            starts.append(observation.copy())
            return observation, info

    eval_env = DummyVecEnv([lambda: RecordResets(gym.make("SocialRL/PointRobot-v0"))])
    model = SAC("MlpPolicy", gym.make("SocialRL/PointRobot-v0"), learning_starts=10, seed=0)
    evaluation = SeededEvalCallback(
        eval_env, eval_seed=7, n_eval_episodes=1, eval_freq=20, log_path=str(tmp_path), verbose=0
    )
    model.learn(60, callback=evaluation)
    expected = gym.make("SocialRL/PointRobot-v0").reset(seed=7)[0]
    assert len(evaluation.evaluations_results) == 3 and len(starts) == 6
    # Each evaluation's first reset (the DummyVecEnv also resets after the episode ends: not an evaluation).
    for start in starts[::2]:
        np.testing.assert_array_equal(start, expected)
