"""Pairwise comparisons of algorithms with intervals: does X beat Y on this family?

The final-performance table gives each cell its own interval; whether one algorithm beats another is a
statement about their difference, which needs an interval of its own. For each pair (X, Y) and each env
this module reports

- the difference of the table's means (mean over seeds of each run's mean over the test tasks, X minus
  Y) with Welch's 95 % t interval over the per-seed means: a seed's network is good or bad on all tasks
  at once, so the seeds, not the seed x task cells, are the independent samples (an interval needs at
  least 2 seeds on each side), and
- rliable's probability of improvement P(X > Y): for each task the chance that a random run of X scores
  above a random run of Y (ties count one half: the Mann-Whitney U statistic over ``n_x * n_y``),
  averaged over the tasks, with rliable's 95 % stratified bootstrap interval (each algorithm's runs
  resampled within each task, independently for X and Y). That interval treats the tasks as independent
  and is narrower than the seeds warrant; it is reported as rliable defines it.

The verdict reads the difference's interval: "X better" when it lies above 0, "Y better" when below,
"unclear" when it contains 0, "too few seeds" without an interval. With 3 seeds a verdict summarises these
runs; it is not a claim about the algorithms beyond them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pearl_zoo.plots.bootstrap import interval_estimates
from sb3_pearl_zoo.plots.runs import (
    PEARL_ALGOS,
    PlotError,
    algo_name,
    check_cells,
    describe_available,
    env_name,
    load_env_runs,
)
from sb3_pearl_zoo.plots.table import DEFAULT_BOOTSTRAP_REPS, column_decimals, final_scores, table_envs
from sb3_pearl_zoo.registry import ALGOS, canonical_name

# The paper's questions: does meta-RL beat learning each test task from 200 steps (SAC-200) and ignoring
# the task (the task-blind SAC), and does the RBF layer beat the parameter-matched MLP transform?
META_RL_ALGOS = (*PEARL_ALGOS, "maml_ppo", "rl2")
BASELINE_ALGOS = ("sac200", "blind_sac")


@dataclass(frozen=True)
class Comparison:
    """X against Y on one env: difference of means and probability of improvement, each with a 95 % CI."""

    x: str
    y: str
    difference: float
    difference_ci: tuple[float, float]
    probability: float
    probability_ci: tuple[float, float]
    n_seeds: tuple[int, int]

    @property
    def verdict(self) -> str:
        """Which of the two the difference's interval favours: "unclear" when it contains 0, "too few seeds"
        when a side has one seed (no interval)."""
        if min(self.n_seeds) < 2:
            return "too few seeds"
        low, high = self.difference_ci
        if low > 0:
            return f"{algo_name(self.x)} better"
        if high < 0:
            return f"{algo_name(self.y)} better"
        return "unclear"


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) of two ``[runs, tasks]`` matrices: per task the share of (run of X, run of Y) pairs where X
    scores higher, ties counting one half, averaged over the tasks (rliable's definition, vectorised so
    that thousands of bootstrap resamples stay cheap)."""
    if scores_x.shape[1] != scores_y.shape[1]:
        raise PlotError(f"The two score matrices have {scores_x.shape[1]} and {scores_y.shape[1]} tasks.")
    above = scores_x[:, None, :] > scores_y[None, :, :]
    tied = scores_x[:, None, :] == scores_y[None, :, :]
    return float((above.mean(axis=(0, 1)) + 0.5 * tied.mean(axis=(0, 1))).mean())


def probability_statistic(scores_x: np.ndarray, scores_y: np.ndarray) -> np.ndarray:
    """P(X > Y) of one bootstrap resample of (X, Y), as the 1-D array rliable's bootstrap expects."""
    return np.array([probability_of_improvement(scores_x, scores_y)])


def welch_interval(scores_x: np.ndarray, scores_y: np.ndarray) -> tuple[float, float, float]:
    """The difference of the per-seed means of two ``[seeds, tasks]`` matrices with Welch's 95 % t interval.

    NaN bounds when a side has fewer than 2 seeds; when neither side varies over its seeds the interval is
    the difference itself (the seeds agree exactly, so there is nothing to be uncertain about).
    """
    try:
        from scipy import stats
    except ImportError as error:
        raise PlotError(f"Comparisons need scipy ({error}); it comes with rliable: `pip install rliable`.") from error
    per_seed_x, per_seed_y = scores_x.mean(axis=1), scores_y.mean(axis=1)
    difference = float(per_seed_x.mean() - per_seed_y.mean())
    if min(len(per_seed_x), len(per_seed_y)) < 2:
        return difference, math.nan, math.nan
    if np.ptp(per_seed_x) == 0 and np.ptp(per_seed_y) == 0:
        return difference, difference, difference
    interval = stats.ttest_ind(per_seed_x, per_seed_y, equal_var=False).confidence_interval(0.95)
    return difference, float(interval.low), float(interval.high)


def parse_pair(text: str) -> tuple[str, str]:
    """``"X:Y"`` (algorithm folder names or aliases) as a pair of registry names."""
    parts = [part.strip() for part in text.split(":")]
    if len(parts) != 2 or not all(parts):
        raise PlotError(f"A pair is two algorithm folders joined by ':', e.g. rbf_pearl:mlp_pearl; got {text!r}.")
    first, second = (canonical_name(part) for part in parts)
    for name, given in ((first, parts[0]), (second, parts[1])):
        if name not in ALGOS:
            raise PlotError(f"Unknown algorithm {given!r} in the pair {text!r}; allowed: {', '.join(ALGOS)}.")
    if first == second:
        raise PlotError(f"A pair compares two different algorithms; got {text!r}.")
    return first, second


def parse_pairs(texts: Sequence[str]) -> list[tuple[str, str]]:
    """Every ``"X:Y"`` of ``texts`` parsed (:func:`parse_pair`); a pair given twice is an error."""
    pairs = [parse_pair(text) for text in texts]
    repeated = sorted({f"{x}:{y}" for x, y in pairs if pairs.count((x, y)) > 1})
    if repeated:
        raise PlotError(f"Each pair once, please; given more than once: {', '.join(repeated)}.")
    return pairs


def default_pairs(algos: Sequence[str]) -> list[tuple[str, str]]:
    """The paper's questions among ``algos``: RBF-PEARL against PEARL, each meta-RL algorithm against SAC-200
    and the task-blind SAC."""
    pairs = [("rbf_pearl", "mlp_pearl")]
    pairs += [(algo, baseline) for algo in META_RL_ALGOS for baseline in BASELINE_ALGOS]
    return [(x, y) for x, y in pairs if x in algos and y in algos]


def compare_env(
    scores: dict[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    seed: int = 0,
) -> list[Comparison]:
    """The comparisons of ``pairs`` from one env's ``{algo: [seeds, tasks]}`` score matrices (``reps`` and
    ``seed``: the bootstrap of P(X > Y))."""
    compared = {algo for pair in pairs for algo in pair}
    not_finite = sorted(algo_name(algo) for algo in compared if not np.isfinite(scores[algo]).all())
    if not_finite:
        raise PlotError(f"Non-finite meta-test scores in {', '.join(not_finite)}: a comparison needs finite scores.")
    for x, y in pairs:
        if scores[x].shape[1] != scores[y].shape[1]:
            raise PlotError(
                f"{algo_name(x)} was scored on {scores[x].shape[1]} tasks and {algo_name(y)} on "
                f"{scores[y].shape[1]}: a comparison needs the same test tasks."
            )
    estimates = interval_estimates(
        {f"{x}:{y}": [scores[x], scores[y]] for x, y in pairs}, probability_statistic, reps, seed
    )
    comparisons = []
    for x, y in pairs:
        points, low, high = estimates[f"{x}:{y}"]
        difference, difference_low, difference_high = welch_interval(scores[x], scores[y])
        comparisons.append(
            Comparison(
                x=x,
                y=y,
                difference=difference,
                difference_ci=(difference_low, difference_high),
                probability=float(points[0]),
                probability_ci=(float(low[0]), float(high[0])),
                n_seeds=(len(scores[x]), len(scores[y])),
            )
        )
    return comparisons


def comparisons_as_json(results: dict[str, list[Comparison]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``{"X vs Y": {env id: {"difference", "difference_ci", "probability_of_improvement",
    "probability_ci", "n_seeds", "verdict"}}}``, names as the table writes them."""
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for env_id, comparisons in results.items():
        for item in comparisons:
            cells.setdefault(f"{algo_name(item.x)} vs {algo_name(item.y)}", {})[env_id] = {
                "difference": item.difference,
                "difference_ci": [value if math.isfinite(value) else None for value in item.difference_ci],
                "probability_of_improvement": item.probability,
                "probability_ci": list(item.probability_ci),
                "n_seeds": list(item.n_seeds),
                "verdict": item.verdict,
            }
    return cells


def format_env(env_id: str, comparisons: Sequence[Comparison], decimals: int) -> list[str]:
    """One env's comparisons as a Markdown section with a table."""
    lines = [
        f"### {env_name(env_id)}",
        "",
        "| X vs Y | seeds | X - Y [95 % CI] | P(X > Y) [95 % CI] | verdict |",
        "|:--|:-:|:-:|:-:|:--|",
    ]
    for item in comparisons:
        low, high = item.difference_ci
        p_low, p_high = item.probability_ci
        interval = f" [{low:+.{decimals}f}, {high:+.{decimals}f}]" if np.isfinite([low, high]).all() else ""
        lines.append(
            f"| {algo_name(item.x)} vs {algo_name(item.y)} | {item.n_seeds[0]} vs {item.n_seeds[1]} "
            f"| {item.difference:+.{decimals}f}{interval} "
            f"| {item.probability:.2f} [{p_low:.2f}, {p_high:.2f}] | {item.verdict} |"
        )
    return [*lines, ""]


def comparison_report(
    logdir: str | Path,
    envs: Sequence[str] | None = None,
    pairs: Sequence[str] | None = None,
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    bootstrap_seed: int = 0,
    last: int = 1,
    posterior: str | None = None,
    json_path: str | Path | None = None,
    allow_mixed: bool = False,
    score: str = "return",
) -> str:
    """Pairwise comparisons of the algorithms in ``logdir``, one Markdown section per env.

    Runs are scored as the table scores them (``last``, ``posterior``, ``allow_mixed``, ``score``: see
    :func:`~sb3_pearl_zoo.plots.table.final_table`); only the compared algorithms' cells are checked.
    ``pairs`` are ``"X:Y"`` strings; without them every pair of :func:`default_pairs` with runs of an env
    is compared there. A pair without runs of both algorithms on an env is an error if ``envs`` names that
    env, else the report lists it as not compared. ``json_path`` also writes the numbers as JSON
    (:func:`comparisons_as_json`).
    """
    wanted = None if pairs is None else parse_pairs(pairs)
    results: dict[str, list[Comparison]] = {}
    not_compared: list[str] = []
    for env_id in table_envs(logdir, envs):
        runs = load_env_runs(logdir, env_id, posterior=posterior, score=score)
        env_pairs = default_pairs(list(runs)) if wanted is None else [p for p in wanted if set(p) <= set(runs)]
        missing = [] if wanted is None else [f"{x}:{y}" for x, y in wanted if (x, y) not in env_pairs]
        if missing and envs is not None:
            raise PlotError(
                f"{env_name(env_id)}: no runs of both algorithms of {', '.join(missing)} in {logdir}; algorithms "
                f"with runs of it: {', '.join(runs)}."
            )
        if missing or not env_pairs:
            not_compared.append(f"{env_name(env_id)} ({', '.join(missing) if missing else 'no default pair'})")
        if not env_pairs:
            continue
        used = {algo for pair in env_pairs for algo in pair}
        check_cells({algo: algo_runs for algo, algo_runs in runs.items() if algo in used}, env_id, allow_mixed)
        scores = {algo: final_scores(runs[algo], last) for algo in used}
        results[env_id] = compare_env(scores, env_pairs, reps, bootstrap_seed)
    if not results:
        asked = (
            "the pairs asked for"
            if wanted is not None
            else ("a default pair (RBF-PEARL and PEARL, or a meta-RL algorithm and SAC-200 or the task-blind SAC)")
        )
        raise PlotError(f"No env has runs of both algorithms of {asked}. {describe_available(logdir)}")
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(comparisons_as_json(results), indent=2) + "\n")
    lines = []
    for env_id, comparisons in results.items():
        decimals = column_decimals([abs(item.difference) for item in comparisons] + [1.0])
        lines += format_env(env_id, comparisons, decimals)
    measure = "success rate" if score == "success" else "return"
    scored = f"the final meta-test {measure}"
    if last > 1:
        scored = f"the mean of each run's last {last} meta-test {measure}s"
    lines.append(
        f"Runs scored by {scored} (SAC-200: its one evaluation), per test task. X - Y: the difference of "
        "the means over seeds of each run's mean over the test tasks, with Welch's 95 % t interval over the "
        "per-seed means (none with one seed on a side). P(X > Y): rliable's probability of improvement, with its "
        f"95 % stratified bootstrap interval ({reps} resamples; it treats tasks as independent, so it is narrower "
        "than the seeds warrant). Verdict: the side of 0 the difference's interval lies on; each pair is read on "
        "its own, so among many pairs some verdicts are expected by chance."
        + (f" Not compared (no runs of both algorithms): {'; '.join(not_compared)}." if not_compared else "")
    )
    return "\n".join(lines)
