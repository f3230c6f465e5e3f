"""The zoo's algorithm registry: every name resolves to a spec whose file ships, old names stay aliases."""

import pathlib

import pytest

from sb3_pearl import PEARL
from sb3_pearl_zoo.config_file import write_config
from sb3_pearl_zoo.experiment import HYPERPARAMS_DIR, find_run, resolve_config
from sb3_pearl_zoo.registry import ALGOS, ALIASES, PEARL_ALGORITHMS, canonical_name, get_algorithm, names_of

POINT = "SocialRL/PointRobot-v0"


@pytest.mark.parametrize("name", ALGOS)
def test_every_algorithm_has_its_hyperparameter_file_and_a_trainer(name):
    spec = ALGOS[name]
    assert spec.name == name
    assert (HYPERPARAMS_DIR / f"{spec.hyperparams_file}.yml").is_file()
    assert callable(spec.trainer) and callable(spec.check)
    assert spec.final_file in ("model.zip", "evaluations.npz")


def test_the_pearl_variants_are_one_algorithm_in_four_configurations():
    assert PEARL_ALGORITHMS == ("rbf_pearl", "rbf_pearl_fp", "mlp_pearl", "vanilla_pearl")
    assert all(ALGOS[name].algorithm is PEARL and ALGOS[name].iterative for name in PEARL_ALGORITHMS)
    assert [name for name, spec in ALGOS.items() if spec.is_pearl] == list(PEARL_ALGORITHMS)


def test_the_hyperparameter_files_ship_inside_the_zoo_package():
    # In a source checkout sb3_pearl_zoo/hyperparams is the repository's hyperparams/; a wheel holds the files.
    import sb3_pearl_zoo

    assert pathlib.Path(sb3_pearl_zoo.__file__).resolve().parent / "hyperparams" == HYPERPARAMS_DIR
    assert {path.stem for path in HYPERPARAMS_DIR.glob("*.yml")} >= {spec.hyperparams_file for spec in ALGOS.values()}


def test_an_old_name_stands_for_its_new_one():
    assert ALIASES == {"pearl": "mlp_pearl"}
    assert get_algorithm("pearl") is ALGOS["mlp_pearl"]
    assert canonical_name("pearl") == "mlp_pearl" and canonical_name("rbf_pearl") == "rbf_pearl"
    assert names_of("mlp_pearl") == names_of("pearl") == ("mlp_pearl", "pearl")
    assert resolve_config("pearl", POINT).algo == "mlp_pearl"


def test_an_unknown_name_lists_the_names_and_the_aliases():
    expected = r"Unknown algorithm 'ppo'; allowed: rbf_pearl, .*maml_ppo, pearl \(= mlp_pearl\)"
    with pytest.raises(KeyError, match=expected):
        get_algorithm("ppo")


def test_a_run_filed_under_the_old_name_is_found_again(tmp_path):
    """A grid started as ``--algos pearl`` before the rename continues from its ``pearl/`` folders."""
    config = resolve_config("mlp_pearl", POINT)
    old_folder = tmp_path / "pearl" / "SocialRL-PointRobot-v0_1"
    old_folder.mkdir(parents=True)
    old_config = resolve_config("mlp_pearl", POINT)
    old_config.algo = "pearl"
    write_config(old_folder, old_config, ["train.py", "--algo", "pearl"])
    assert find_run(tmp_path, config) == old_folder
    assert find_run(tmp_path, resolve_config("rbf_pearl", POINT)) is None


def test_train_py_help_lists_every_algorithm_and_old_name():
    from sb3_pearl_zoo.train import algorithm_list

    listed = algorithm_list()
    assert all(f"  {name} " in listed and ALGOS[name].description in listed for name in ALGOS)
    assert "pearl          old name of mlp_pearl" in listed
