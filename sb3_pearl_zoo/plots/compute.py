"""The compute each cell of a grid took, from the runs' ``progress.csv``, as a Markdown table.

Wall time says little on a shared machine (Ray runs its workers niced, several runs share the cores), so
the table reports CPU time (``time/cpu_seconds``, logged by :class:`sb3_pearl.common.callbacks.ProcessTimeCallback`)
and falls back to SB3's wall clock ``time/time_elapsed`` only for runs that predate that key. Both counters
restart when a killed run resumes; a run's total is the sum of its segments, each segment's last value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_pearl_zoo.plots.runs import algo_name, env_name, load_env_runs, read_progress, sort_algos
from sb3_pearl_zoo.plots.table import table_envs

CPU_KEY = "time/cpu_seconds"
WALL_KEY = "time/time_elapsed"
# SAC-200 and per-task SAC train one SAC per test task and log each task's time in its own row.
TASK_CPU_KEY = "time/task_cpu_seconds"
TASK_WALL_KEY = "time/task_seconds"
# PEARL's CPU seconds per phase and iteration (sb3_pearl.common.callbacks.PhaseClock).
PHASE_KEYS = {"collect": "time/collect_s", "train": "time/train_s", "eval": "time/eval_s"}


@dataclass(frozen=True)
class RunCompute:
    """What one run took: CPU seconds, and wall seconds of the parts that logged no CPU time."""

    cpu_seconds: float
    wall_seconds: float

    @property
    def seconds(self) -> float:
        """All of the run's time, CPU and wall together (NaN if it logged neither)."""
        return self.cpu_seconds + self.wall_seconds

    @property
    def is_cpu(self) -> bool:
        """Whether every part of the run logged CPU time."""
        return self.wall_seconds == 0


def segment_ends(counter: np.ndarray) -> list[int]:
    """Row indices where the segments of a counter that restarts at each resume end.

    A segment ends where the next logged value is smaller (the counter restarted); NaN entries (rows
    that did not log the key) are skipped. The last logged row ends the last segment.
    """
    logged = np.flatnonzero(~np.isnan(counter))
    if len(logged) == 0:
        return []
    restarts = np.flatnonzero(np.diff(counter[logged]) < 0)
    return [int(logged[i]) for i in restarts] + [int(logged[-1])]


def segment_total(counter: np.ndarray) -> float:
    """Total of a counter that restarts at each resume: the sum of each segment's last value (NaN if unlogged)."""
    ends = segment_ends(counter)
    return float(counter[ends].sum()) if ends else math.nan


def run_compute(run_dir: Path) -> RunCompute:
    """The compute of one run folder: CPU seconds where they were logged, else wall seconds.

    A resumed run is cut into segments where SB3's wall clock restarts; each segment counts its CPU time
    if it logged ``time/cpu_seconds`` (runs made before that key existed did not) and its wall time
    otherwise, so a run that was started without the key and resumed with it is counted whole.
    """
    progress = read_progress(run_dir / "progress.csv")
    nan = np.full(len(next(iter(progress.values()))), math.nan)  # a key the run did not log
    if not np.all(np.isnan(progress.get(TASK_WALL_KEY, nan))):  # SAC-200: one row per test task
        task_cpu = progress.get(TASK_CPU_KEY, nan)
        if not np.any(np.isnan(task_cpu)):
            return RunCompute(float(task_cpu.sum()), 0.0)
        return RunCompute(0.0, float(np.nansum(progress[TASK_WALL_KEY])))
    wall, cpu = progress.get(WALL_KEY, nan), progress.get(CPU_KEY, nan)
    if np.all(np.isnan(wall)):
        return RunCompute(segment_total(cpu), 0.0)  # NaN if it logged no time at all
    cpu_seconds, wall_seconds, start = 0.0, 0.0, 0
    for end in segment_ends(wall):
        segment_cpu = cpu[start : end + 1]
        if np.all(np.isnan(segment_cpu)):
            wall_seconds += float(wall[end])
        else:
            cpu_seconds += segment_total(segment_cpu)
        start = end + 1
    return RunCompute(cpu_seconds, wall_seconds)


def phase_seconds(run_dir: Path) -> dict[str, float] | None:
    """A PEARL run's CPU seconds per phase (summed over its iterations), or None if it logged no split."""
    progress = read_progress(run_dir / "progress.csv")
    if not all(key in progress for key in PHASE_KEYS.values()):
        return None
    return {phase: float(np.nansum(progress[key])) for phase, key in PHASE_KEYS.items()}


def format_phases(splits: Sequence[dict[str, float] | None]) -> str:
    """``; collect a %, train b %, eval c %`` over the runs that logged a split (empty if none did)."""
    logged = [split for split in splits if split is not None]
    if not logged:
        return ""
    totals = {phase: sum(split[phase] for split in logged) for phase in PHASE_KEYS}
    whole = sum(totals.values()) or 1.0
    return "; " + ", ".join(f"{phase} {100 * seconds / whole:.0f} %" for phase, seconds in totals.items())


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
            phases = format_phases([phase_seconds(run.path) for run in runs])
            cells.setdefault(algo, {})[env_id] = format_compute(computes) + phases
    header = ["Algorithm", *(env_name(env_id) for env_id in env_ids)]
    lines = [f"| {' | '.join(header)} |", f"|{'|'.join([':--', *[':-:'] * len(env_ids)])}|"]
    for algo in sort_algos(list(cells)):
        lines.append(f"| {algo_name(algo)} | {' | '.join(cells[algo].get(env_id, 'n/a') for env_id in env_ids)} |")
    cpu_hours = sum(run.cpu_seconds for run in totals if not math.isnan(run.seconds)) / 3600
    wall_hours = sum(run.wall_seconds for run in totals if not math.isnan(run.seconds)) / 3600
    in_all = [f"{hours:.1f} {kind} hours" for hours, kind in ((cpu_hours, "CPU"), (wall_hours, "wall")) if hours]
    lines += [
        "",
        "Minutes of CPU time per run (mean, with the range over runs), from each run's progress.csv "
        "(`time/cpu_seconds`, summed over the segments of a resumed run; SAC-200: the sum over its test "
        'tasks); "wall": the cell has runs (or parts of runs) that logged only the wall clock; PEARL runs that '
        "logged their time per phase (`time/collect_s`, `time/train_s`, `time/eval_s`) add each phase's share "
        "of it. In all: " + (" and ".join(in_all) or "nothing logged") + ".",
    ]
    return "\n".join(lines)
