"""Loading a model or resuming a checkpoint unpickles nothing: pickled payloads are refused, data is data."""

from __future__ import annotations

import base64
import json
import pathlib
import zipfile

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import CrashAfterIteration, tiny_config, tiny_pearl_kwargs
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pearl import PEARL
from sb3_pearl.common.safe_storage import from_plain, to_plain
from sb3_pearl_zoo.experiment import resume, run

ENV_IDS = [
    "SocialRL/PointRobot-v0",
    "SocialRL/Racer-v0",
    "SocialRL/GazeControl-v0",
    "SocialRL/GazeControlNonLinear-v0",
    "SocialRL/SocialNavigation-v0",
]


class CrashAtTimestep(BaseCallback):
    """Raises at the first step at or after ``timestep`` (after at least one checkpoint)."""

    def __init__(self, timestep: int):
        super().__init__()
        self.timestep = timestep

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.timestep:
            raise KeyboardInterrupt("simulated kill")
        return True


class Payload:
    """Unpickling this writes a marker file: the stand-in for arbitrary code in an untrusted file."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.write_text, (self.marker, "ran"))


def saved_model(tmp_path: pathlib.Path) -> pathlib.Path:
    model = PEARL("RBFContextPolicy", gym.make("SocialRL/PointRobot-v0"), **tiny_pearl_kwargs())
    model.learn(240)
    model.save(tmp_path / "model.zip")
    return tmp_path / "model.zip"


def rewrite_data(path: pathlib.Path, edit) -> None:
    """Rewrite the zip's ``data`` entry with ``edit(data)``, every other entry unchanged."""
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    edit(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)


def pickled(value) -> dict:
    return {":type:": "<class 'object'>", ":serialized:": base64.b64encode(cloudpickle.dumps(value)).decode()}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_envs_tasks_round_trip_as_plain_data(env_id):
    tasks = gym.make(env_id).unwrapped.sample_tasks(3, 0)
    restored = from_plain(json.loads(json.dumps(to_plain(tasks))))
    assert repr(restored) == repr(tasks)  # same types, dtypes, shapes and values


def test_a_saved_model_loads_without_unpickling_and_is_the_same_model(tmp_path):
    path = saved_model(tmp_path)
    loaded = PEARL.load(path)
    original = PEARL.load(path, safe=False)
    for key in ("observation_space", "action_space", "policy_class", "num_timesteps", "n_iterations"):
        assert getattr(loaded, key) == getattr(original, key), key
    assert repr(loaded.train_tasks) == repr(original.train_tasks)
    assert list(loaded.ep_info_buffer) == list(original.ep_info_buffer)
    for value, expected in zip(loaded.policy.state_dict().values(), original.policy.state_dict().values(), strict=True):
        assert th.equal(value, expected)


def test_a_pickled_payload_in_the_zip_is_refused_and_never_runs(tmp_path):
    path = saved_model(tmp_path)
    marker = tmp_path / "marker"
    rewrite_data(path, lambda data: data.update(evil=pickled(Payload(marker))))
    with pytest.raises(ValueError, match=r"stores evil pickled, which PEARL.load\(safe=True\) does not unpickle"):
        PEARL.load(path)
    assert not marker.exists()
    PEARL.load(path, safe=False)  # SB3's own loading: the payload runs
    assert marker.read_text() == "ran"


def test_a_payload_in_place_of_a_rebuilt_entry_is_never_unpickled(tmp_path):
    path = saved_model(tmp_path)
    marker = tmp_path / "marker"
    rewrite_data(path, lambda data: data.update(observation_space=pickled(Payload(marker))))
    assert PEARL.load(path).observation_space.shape == (2,)
    assert not marker.exists()


def test_a_zip_without_the_plain_copy_is_refused(tmp_path):
    path = saved_model(tmp_path)
    rewrite_data(path, lambda data: data.pop("stored_as_data"))
    with pytest.raises(ValueError, match=r"no plain copy of its pickled entries .*safe=False only if you trust"):
        PEARL.load(path)


def test_checkpoints_are_data_and_a_pickled_buffer_is_refused(tmp_path):
    config = tiny_config("rbf_pearl", save_freq=1)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path, verbose=0, callbacks=[CrashAfterIteration(2)])
    folder = tmp_path / "rbf_pearl" / "SocialRL-PointRobot-v0_1"
    checkpoint = folder / "checkpoint"
    assert sorted(path.name for path in checkpoint.iterdir()) == [
        "evaluations.npz",
        "model.zip",
        "progress.csv",
        "replay_buffer.npz",
        "rng_states.json",
    ]
    json.loads((checkpoint / "rng_states.json").read_text())
    with np.load(checkpoint / "replay_buffer.npz", allow_pickle=False) as arrays:
        assert arrays["layout"].tolist()[0] == 4
    marker = tmp_path / "marker"
    np.savez(checkpoint / "replay_buffer.npz", observations=np.array([Payload(marker)], dtype=object))
    with pytest.raises(ValueError, match="allow_pickle"):
        resume(folder, verbose=0)
    assert not marker.exists()


@pytest.mark.parametrize("algo", ["blind_sac", "rl2", "maml_ppo"])
def test_resuming_an_sb3_algorithm_never_unpickles_its_checkpoint(tmp_path, algo):
    config = tiny_config(algo, save_freq=40 if algo != "maml_ppo" else 1)
    reference = run(config, tmp_path / "straight", verbose=0)
    with pytest.raises(KeyboardInterrupt):
        run(config, tmp_path / "killed", verbose=0, callbacks=[CrashAtTimestep(config.n_timesteps // 2 + 1)])
    folder = tmp_path / "killed" / algo / "SocialRL-PointRobot-v0_1"
    marker = tmp_path / "marker"
    rewrite_data(
        folder / "checkpoint" / "model.zip", lambda data: data.update(observation_space=pickled(Payload(marker)))
    )
    resume(folder, verbose=0)
    assert not marker.exists()
    with np.load(folder / "evaluations.npz") as found, np.load(reference / "evaluations.npz") as wanted:
        assert found["timesteps"].tolist() == wanted["timesteps"].tolist()
