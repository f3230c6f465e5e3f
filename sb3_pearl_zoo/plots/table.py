"""The paper's final-performance table in Markdown, with rliable's IQM and its bootstrap confidence interval."""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pearl_zoo.plots.bootstrap import interval_estimates
from sb3_pearl_zoo.plots.runs import (
    LEVEL_ALGOS,
    PEARL_ALGOS,
    PER_TASK_ALGOS,
    Evaluations,
    PlotError,
    algo_name,
    available_envs,
    check_cells,
    describe_available,
    env_name,
    estimate_key,
    load_env_runs,
    load_evaluations,
    npz_keys,
    own_estimate,
    sort_algos,
)

DEFAULT_BOOTSTRAP_REPS = 2000
# The paper's final returns (its Table "Final performance", 5 seeds; SAC-200 on the racer read from its
# text, "about 30"). Its MAML and RL2 rows are garage's implementations on the PEARL runs' step budgets.
_PAPER_COLUMNS = ("rbf_pearl", "mlp_pearl", "vanilla_pearl", "rbf_pearl_fp", "sac200", "maml_ppo", "rl2")
_PAPER_ROWS = {
    "SocialRL/GazeControl-v0": (549, 516, 514, 543, None, -99, -89),
    "SocialRL/GazeControlNonLinear-v0": (542, 460, 469, 518, None, 203, -90),
    "SocialRL/SocialNavigation-v0": (344, 297, 253, 322, None, -7, 133),
    "SocialRL/Racer-v0": (65, 56, 56, 72, 30, 51, 48),
}
PAPER_RESULTS = {
    (algo, env_id): value
    for env_id, values in _PAPER_ROWS.items()
    for algo, value in zip(_PAPER_COLUMNS, values, strict=True)
    if value is not None
}
# Rows that do not compete for the bold best mean: per-task SAC and the oracle, which is told the task.
UNRANKED_ALGOS = (*PER_TASK_ALGOS, "oracle_sac")


def final_scores(runs: Sequence[Evaluations], last: int = 1) -> np.ndarray:
    """The score matrix ``[seeds, tasks]`` of the final evaluation, as rliable expects it.

    With ``last`` > 1 each task's score is its mean over the run's last ``last`` evaluations, which steadies
    the ranking where the meta-test return jumps between neighbouring evaluations. SAC-200 evaluates once,
    after its 200 steps per test task, so its one evaluation is used whatever ``last`` is.
    """
    if last < 1:
        raise PlotError(f"last must be >= 1 evaluations, got {last}.")
    for run in runs:
        if run.task_returns is None:
            raise PlotError(f"{run.path / 'evaluations.npz'} has no 'task_returns' [evaluations, tasks, episodes].")
    n_tasks = {run.path.name: run.task_returns.shape[1] for run in runs}  # type: ignore[union-attr]
    if len(set(n_tasks.values())) != 1:
        raise PlotError(f"The {runs[0].algo} runs evaluated different numbers of tasks: {n_tasks}.")
    if runs[0].algo in LEVEL_ALGOS:
        return np.stack([run.task_returns[-1] for run in runs])  # type: ignore[index]
    too_short = [f"{run.path} ({len(run.timesteps)})" for run in runs if len(run.timesteps) < last]
    if too_short:
        raise PlotError(
            f"Averaging the last {last} evaluations needs runs with at least that many; these have fewer: "
            f"{', '.join(too_short)}."
        )
    return np.stack([run.task_returns[-last:].mean(axis=0) for run in runs])  # type: ignore[index]


def aggregate_iqm(scores: np.ndarray) -> np.ndarray:
    """rliable's interquartile mean of a ``[runs, tasks]`` matrix, as the 1-D array a bootstrap statistic returns."""
    from rliable import metrics  # imported here: interval_estimates reports a failed rliable import first

    return np.array([metrics.aggregate_iqm(scores)])


def iqm_intervals(
    scores: dict[str, np.ndarray], reps: int = DEFAULT_BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """rliable's interquartile mean of each ``[seeds, tasks]`` matrix with its 95 % bootstrap CI.

    The stratified bootstrap resamples seeds within each task. Each matrix is bootstrapped on its own from the
    same ``seed``, so a cell's interval does not change when other cells gain runs. Returns
    ``{key: (iqm, low, high)}``.
    """
    estimates = interval_estimates(scores, aggregate_iqm, reps, seed)
    return {key: (float(points[0]), float(low[0]), float(high[0])) for key, (points, low, high) in estimates.items()}


def column_decimals(values: Sequence[float]) -> int:
    """Decimals for a column: 0 from |value| 100 on (like the paper), 1 from 10 on, else 2."""
    largest = max(abs(value) for value in values)
    return 0 if largest >= 100 else 1 if largest >= 10 else 2


def format_cell(scores: np.ndarray, iqm: tuple[float, float, float], decimals: int, bold: bool) -> str:
    """``mean ± std (IQM iqm [low, high])`` of a ``[seeds, tasks]`` matrix, the mean bold if it is the best.

    A cell of one seed reads ``mean (1 seed, IQM iqm)``: its std over seeds would print as 0 and its
    bootstrap interval, resampling one run per task, as a single point, and both would look like precision.
    """
    per_seed = scores.mean(axis=1)
    mean = f"{per_seed.mean():.{decimals}f}"
    shown = f"**{mean}**" if bold else mean
    if len(per_seed) == 1:
        return f"{shown} (1 seed, IQM {iqm[0]:.{decimals}f})"
    iqm_text = ", ".join(f"{value:.{decimals}f}" for value in iqm[1:])
    return f"{shown} ± {per_seed.std():.{decimals}f} (IQM {iqm[0]:.{decimals}f} [{iqm_text}])"


# A row of a PEARL variant scored with a further z estimate: ``<algorithm>@<estimate>``.
ESTIMATE_ROW = "@"


def row_name(row: str) -> str:
    """The display name of a table row: the algorithm's, with ``(<estimate> estimate)`` for an estimate row."""
    algo, _, estimate = row.partition(ESTIMATE_ROW)
    return f"{algo_name(algo)} ({estimate} estimate)" if estimate else algo_name(algo)


def sort_rows(rows: Sequence[str]) -> list[str]:
    """Rows in the paper's order, each estimate row right after its algorithm's row."""
    bases = sort_algos(sorted({row.partition(ESTIMATE_ROW)[0] for row in rows}))
    return [
        row
        for base in bases
        for row in sorted(rows, key=lambda r: ESTIMATE_ROW in r)
        if row.partition(ESTIMATE_ROW)[0] == base
    ]


def scored(run_dir: Path, estimate: str) -> bool:
    """Whether a PEARL run's meta-tests scored the z estimate ``estimate`` (its own or ``--eval-also``)."""
    try:
        estimate_key(run_dir, estimate, npz_keys(run_dir / "evaluations.npz"))
    except PlotError:
        return False
    return True


def estimate_rows(
    runs: dict[str, list[Evaluations]], estimate: str, shown: str | None, last: int, score: str
) -> tuple[dict[str, np.ndarray], list[str]]:
    """The score matrices of the PEARL variants whose every run also scored ``estimate``, as rows
    ``<algorithm>@<estimate>``, and the variants left out because some run did not score it.

    ``shown`` is the estimate of the table's own rows (``--posterior``; None: each run's own, and then a
    variant whose runs score ``estimate`` as their own is refused: its row shows it already).
    """
    rows, left_out = {}, []
    for algo, algo_runs in runs.items():
        if algo not in PEARL_ALGOS:
            continue
        if shown is None and any(own_estimate(run.path) == estimate for run in algo_runs):
            raise PlotError(
                f"The table's {algo_name(algo)} row shows the {estimate!r} estimate already; --also-posterior "
                "adds a row for another estimate that its runs also scored (train.py --eval-also)."
            )
        if not all(scored(run.path, estimate) for run in algo_runs):
            left_out.append(algo_name(algo))
            continue
        again = [load_evaluations(run.path, algo, posterior=estimate, score=score) for run in algo_runs]
        rows[f"{algo}{ESTIMATE_ROW}{estimate}"] = final_scores(again, last)
    return rows, left_out


def table_envs(logdir: str | Path, envs: Sequence[str] | None) -> list[str]:
    """The env ids of the table's columns: the requested ones, or every env with runs, in the paper's order."""
    found = available_envs(logdir)
    if not found:
        raise PlotError(describe_available(logdir))
    return list(found) if envs is None else list(envs)


def column_cells(scores: dict[str, np.ndarray], intervals: dict[str, tuple[float, float, float]]) -> dict[str, str]:
    """The formatted cells of one environment's column, by algorithm, with the best mean in bold.

    Full SAC and the oracle are not ranked: the first learns every test task from scratch with far more
    steps than the others, the second is told the task.
    """
    means = {algo: float(matrix.mean()) for algo, matrix in scores.items()}
    decimals = column_decimals(list(means.values()))
    ranked = {algo for algo in means if algo not in UNRANKED_ALGOS and ESTIMATE_ROW not in algo}
    best = max((means[algo] for algo in ranked), default=math.nan)
    return {
        algo: format_cell(matrix, intervals[algo], decimals, algo in ranked and means[algo] == best)
        for algo, matrix in scores.items()
    }


def cells_as_json(
    columns: dict[str, dict[str, np.ndarray]], intervals: dict[str, dict[str, tuple[float, float, float]]]
) -> dict[str, dict[str, dict[str, Any]]]:
    """The table's cells as plain data: ``{algorithm name: {env id: {"mean", "std", "n_seeds", "iqm",
    "iqm_ci": [low, high]}}}``, mean and std over seeds of each seed's mean over the tasks."""
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for env_id, scores in columns.items():
        for algo, matrix in scores.items():
            per_seed = matrix.mean(axis=1)
            iqm, low, high = intervals[env_id][algo]
            cells.setdefault(row_name(algo), {})[env_id] = {
                "mean": float(per_seed.mean()),
                "std": float(per_seed.std()),
                "n_seeds": len(matrix),
                "iqm": iqm,
                "iqm_ci": [low, high],
            }
    return cells


def seed_note(columns: dict[str, dict[str, np.ndarray]]) -> str:
    """The note on seeds: the count most cells have, then the cells that have another.

    Estimate rows (``--also-posterior``) are left out: they score the runs of the row above them.
    """
    counts = {
        (algo, env_id): len(matrix)
        for env_id, scores in columns.items()
        for algo, matrix in scores.items()
        if ESTIMATE_ROW not in algo
    }
    tally = Counter(counts.values())
    usual = max(tally, key=lambda count: (tally[count], count))
    cells = [(algo, env_id) for algo in sort_rows(sorted({algo for algo, _ in counts})) for env_id in columns]
    others = [f"{row_name(a)} / {env_name(e)} {counts[a, e]}" for a, e in cells if counts.get((a, e), usual) != usual]
    return f"Seeds per cell: {usual}" + (f", except {', '.join(others)}." if others else ".")


def estimate_note(estimate: str | None, not_scored: dict[str, list[str]]) -> str:
    """The table note on ``--also-posterior`` rows: what they are, and which variants lack them where."""
    if estimate is None:
        return ""
    note = (
        f" ({estimate} estimate): the same runs meta-tested with the {estimate} z estimate on the same "
        "exploration, not ranked."
    )
    if not_scored:
        listed = "; ".join(f"{name} on {', '.join(envs)}" for name, envs in not_scored.items())
        note += f" Without such a row (some run did not score the {estimate} estimate): {listed}."
    return note


def final_table(
    logdir: str | Path,
    envs: Sequence[str] | None = None,
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    bootstrap_seed: int = 0,
    with_paper: bool = False,
    last: int = 1,
    posterior: str | None = None,
    json_path: str | Path | None = None,
    allow_mixed: bool = False,
    score: str = "return",
    also_posterior: str | None = None,
) -> str:
    """The paper's final-performance table in Markdown: algorithms as rows, environments as columns.

    A cell is the final meta-test return (mean over the test tasks) as mean ± std over seeds, then
    rliable's IQM over seeds x tasks with its 95 % stratified-bootstrap CI. The best mean of each column
    is bold, as in the paper; an algorithm without runs of an env has "n/a". With ``with_paper`` a cell
    also shows the paper's number (:data:`PAPER_RESULTS`) where it reports one. With ``last`` > 1 a run's
    score is its mean over its last ``last`` meta-tests (:func:`final_scores`). ``posterior`` scores the
    PEARL runs with that meta-test z estimate (:func:`~sb3_pearl_zoo.plots.runs.load_evaluations`; None: each
    run's own). ``json_path`` also writes the same cells as JSON (:func:`cells_as_json`), for scripts.
    A cell whose runs are not seeds of one experiment (duplicate seeds, unfinished runs, other settings,
    non-finite scores) is refused, or with ``allow_mixed`` averaged with a warning
    (:func:`~sb3_pearl_zoo.plots.runs.check_cells`). ``score="success"`` tabulates the success rate (runs on
    envs that report ``info["success"]``) in place of the return. ``also_posterior`` adds, under each PEARL
    variant whose runs also scored that z estimate (train.py ``--eval-also``), a row scored with it, so that
    one table shows both the run's own estimate and, say, the paper's mean estimate (not ranked for bold).
    """
    if also_posterior is not None and also_posterior == posterior:
        raise PlotError(
            f"--also-posterior {also_posterior} repeats --posterior: the table's rows show that estimate already."
        )
    env_ids = table_envs(logdir, envs)
    columns = {}
    not_scored: dict[str, list[str]] = {}
    for env_id in env_ids:
        runs = load_env_runs(logdir, env_id, posterior=posterior, score=score)
        check_cells(runs, env_id, allow_mixed)
        columns[env_id] = {algo: final_scores(algo_runs, last) for algo, algo_runs in runs.items()}
        if also_posterior is not None:
            rows, left_out = estimate_rows(runs, also_posterior, posterior, last, score)
            columns[env_id].update(rows)
            for name in left_out:
                not_scored.setdefault(name, []).append(env_name(env_id))
    intervals = {env_id: iqm_intervals(scores, reps, bootstrap_seed) for env_id, scores in columns.items()}
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(cells_as_json(columns, intervals), indent=2) + "\n")
    cells = {env_id: column_cells(scores, intervals[env_id]) for env_id, scores in columns.items()}
    if with_paper:
        for env_id, column in cells.items():
            for algo in column:
                if (algo, env_id) in PAPER_RESULTS:
                    column[algo] += f"; paper {PAPER_RESULTS[algo, env_id]}"
    rows = sort_rows(sorted({algo for scores in columns.values() for algo in scores}))
    header = ["Algorithm", *(env_name(env_id) for env_id in env_ids)]
    lines = [f"| {' | '.join(header)} |", f"|{'|'.join([':--', *[':-:'] * len(env_ids)])}|"]
    for algo in rows:
        lines.append(f"| {row_name(algo)} | {' | '.join(cells[env_id].get(algo, 'n/a') for env_id in env_ids)} |")
    measure = "success rate" if score == "success" else "return"
    scored = (
        f"Final meta-test {measure} (mean over the test tasks)"
        if last == 1
        else f"Mean of each run's last {last} meta-test {measure}s (SAC-200: its one evaluation; mean over the "
        "test tasks)"
    )
    lines += [
        "",
        f"{scored} as mean ± std over seeds; IQM: rliable's interquartile "
        f"mean over seeds x tasks with its 95 % stratified-bootstrap confidence interval ({reps} resamples). "
        "Bold: the best mean of a column (full SAC, trained on each task from scratch, and the oracle, told the "
        "task, are not ranked). "
        + seed_note(columns)
        + (' "paper": the paper\'s reported return of that cell.' if with_paper else "")
        + estimate_note(also_posterior, not_scored),
    ]
    return "\n".join(lines)
