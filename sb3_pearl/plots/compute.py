"""The compute each cell of a grid took, from the runs' ``progress.csv``, as a Markdown table.

Wall time says little on a shared machine (Ray runs its workers niced, several runs share the cores), so
the table reports CPU time (``time/cpu_seconds``, logged by :class:`sb3_pearl.callbacks.ProcessTimeCallback`)
and falls back to SB3's wall clock ``time/time_elapsed`` only for runs that predate that key. Both counters
restart when a killed run resumes; a run's total is the sum of its segments, each segment's last value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_pearl.plots.runs import algo_name, env_name, load_env_runs, read_progress, sort_algos
from sb3_pearl.plots.table import table_envs

CPU_KEY = "time/cpu_seconds"
WALL_KEY = "time/time_elapsed"
# SAC-200 and per-task SAC train one SAC per test task and log each task's time in its own row.
TASK_CPU_KEY = "time/task_cpu_seconds"
TASK_WALL_KEY = "time/task_seconds"


@dataclass(frozen=True)
class RunCompute:
    """What one run took: seconds, whether they are CPU (True) or wall (False), and the steps reached."""

    seconds: float
    is_cpu: bool
    timesteps: int


def segment_total(counter: np.ndarray) -> float:
    """Total of a counter that restarts at each resume: the sum of each segment's last value.

    A segment ends where the next logged value is smaller (the counter restarted). NaN entries (rows
    that did not log the key) are ignored.
    """
    values = counter[~np.isnan(counter)]
    if len(values) == 0:
        return math.nan
    restarts = np.flatnonzero(np.diff(values) < 0)
    return float(values[restarts].sum() + values[-1])


def run_compute(run_dir: Path) -> RunCompute:
    """The CPU seconds (or, for older runs, wall seconds) and final environment steps of one run folder."""
    progress = read_progress(run_dir / "progress.csv")
    steps = progress.get("time/total_timesteps", np.array([math.nan]))
    timesteps = int(np.nanmax(steps)) if not np.all(np.isnan(steps)) else 0
    for key, is_cpu, total in (
        (CPU_KEY, True, segment_total),
        (TASK_CPU_KEY, True, np.nansum),
        (WALL_KEY, False, segment_total),
        (TASK_WALL_KEY, False, np.nansum),
    ):
        if key in progress and not np.all(np.isnan(progress[key])):
            return RunCompute(float(total(progress[key])), is_cpu, timesteps)
    return RunCompute(math.nan, False, timesteps)


def format_compute(runs: Sequence[RunCompute]) -> str:
    """``minutes per run (runs)`` of one cell, mean over its runs; a wall time is marked as such."""
    minutes = [run.seconds / 60 for run in runs if not math.isnan(run.seconds)]
    if not minutes:
        return "n/a"
    kind = "" if all(run.is_cpu for run in runs) else " wall"
    spread = f" ({min(minutes):.0f}-{max(minutes):.0f})" if len(minutes) > 1 else ""
    return f"{np.mean(minutes):.1f}{spread} min{kind}, {len(minutes)} run{'s' if len(minutes) > 1 else ''}"


def compute_table(logdir: str | Path, envs: Sequence[str] | None = None) -> str:
    """Markdown table of the compute per cell: algorithms as rows, environments as columns.

    Each cell is the mean (min-max) CPU minutes per run over the cell's runs that have evaluated, and
    the number of runs; "wall" marks cells with runs that logged only wall time.
    """
    env_ids = table_envs(logdir, envs)
    cells: dict[str, dict[str, str]] = {}
    totals: list[RunCompute] = []
    for env_id in env_ids:
        for algo, runs in load_env_runs(logdir, env_id).items():
            computes = [run_compute(run.path) for run in runs]
            totals += computes
            cells.setdefault(algo, {})[env_id] = format_compute(computes)
    header = ["Algorithm", *(env_name(env_id) for env_id in env_ids)]
    lines = [f"| {' | '.join(header)} |", f"|{'|'.join([':--', *[':-:'] * len(env_ids)])}|"]
    for algo in sort_algos(list(cells)):
        lines.append(f"| {algo_name(algo)} | {' | '.join(cells[algo].get(env_id, 'n/a') for env_id in env_ids)} |")
    cpu_hours = sum(run.seconds for run in totals if run.is_cpu and not math.isnan(run.seconds)) / 3600
    wall_hours = sum(run.seconds for run in totals if not run.is_cpu and not math.isnan(run.seconds)) / 3600
    in_all = [f"{hours:.1f} {kind} hours" for hours, kind in ((cpu_hours, "CPU"), (wall_hours, "wall")) if hours]
    lines += [
        "",
        "Minutes of CPU time per run (mean, with the range over runs), from each run's progress.csv "
        "(`time/cpu_seconds`, summed over the segments of a resumed run; SAC-200: the sum over its test "
        'tasks); "wall": the cell has runs that logged only the wall clock. In all: '
        + (" and ".join(in_all) or "nothing logged")
        + ".",
    ]
    return "\n".join(lines)
