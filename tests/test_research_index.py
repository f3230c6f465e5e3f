"""research/README.md is the index of every study, probe and tool under research/: none may be missing."""

from __future__ import annotations

import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Modules that other research scripts import, not scripts one runs.
HELPERS = {"__init__.py", "run_arguments.py"}


def test_every_research_script_has_a_row_in_the_index():
    index = (ROOT / "research" / "README.md").read_text()
    scripts = [
        path
        for folder in ("experiments", "scripts")
        for path in sorted((ROOT / "research" / folder).iterdir())
        if path.suffix in (".py", ".sh") and path.name not in HELPERS
    ]
    assert scripts, "research/experiments and research/scripts hold the scripts"
    names = [f"{path.parent.name}/{path.name}" for path in scripts]
    missing = [name for name in names if f"`{name}`" not in index]
    assert not missing, f"research/README.md has no row for {missing}"
