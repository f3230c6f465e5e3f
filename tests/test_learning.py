"""Slow learning check: PEARL on the point robot closes most of the gap between task-blind SAC and the oracle.

Runs ``python -m research.experiments.point_robot_learning_check`` (about 15-20 minutes on 2 cores) from the
repository root; excluded from the default suite, run it with ``python -m pytest -m slow``.
"""

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]  # the repository root, where ``research`` is importable
MODULE = "research.experiments.point_robot_learning_check"


@pytest.mark.slow
def test_pearl_closes_70_percent_of_the_gap_on_the_point_robot(tmp_path):
    subprocess.run([sys.executable, "-m", MODULE, "--out", str(tmp_path)], check=True, cwd=ROOT)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in ("rbf_pearl", "vanilla_pearl"):
        assert summary[name]["gap_closed"] >= 0.7, (name, summary[name])
    assert summary["oracle"]["mean"] > summary["blind_sac"]["mean"]
