"""What a non-editable install (``pip install .``) holds: every package folder and the YAML files."""

import configparser
import pathlib

import setuptools

ROOT = pathlib.Path(__file__).resolve().parents[1]


def included_packages() -> list[str]:
    """The packages setup.cfg's ``[options.packages.find]`` selects."""
    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    include = setup["options.packages.find"]["include"].split()
    return setuptools.find_packages(str(ROOT), include=include)


def test_every_folder_of_python_code_is_a_package_that_gets_installed():
    # A folder without __init__.py imports from a source checkout (namespace package) but is left out
    # of a wheel: `pip install .` then fails with ModuleNotFoundError.
    packages = set(included_packages())
    for top in ("sb3_pearl", "sb3_pearl_zoo", "envs"):
        for folder in [ROOT / top, *(path for path in (ROOT / top).rglob("*") if path.is_dir())]:
            if folder.name != "__pycache__" and any(folder.glob("*.py")):
                name = ".".join(folder.relative_to(ROOT).parts)
                assert name in packages, f"{name} is not installed (no __init__.py?)"


def test_the_hyperparameter_files_ship_as_package_data():
    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    assert setup["options.package_data"]["sb3_pearl_zoo"].strip() == "hyperparams/*.yml"
    shipped = sorted(path.name for path in (ROOT / "sb3_pearl_zoo" / "hyperparams").glob("*.yml"))
    assert shipped == sorted(path.name for path in (ROOT / "hyperparams").glob("*.yml"))
    assert "rbf_pearl.yml" in shipped
