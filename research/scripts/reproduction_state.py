"""The re-run's state table: each finished seed's score, its CPU and its cost, read from the exported runs.

The state of ``research/results/reproduction_v2/`` changes every session as the queue exports more cells.
Copying per-seed numbers into its README by hand is slow and invites slips, so this script writes the
table from the run folders themselves:

    python -m research.scripts.reproduction_state research/results/reproduction_v2 --last 5 \\
        --write research/results/reproduction_v2/README.md

One row per algorithm and env with a finished seed: each seed's mean meta-test return over the last
``--last`` evaluations (PEARL variants: the run's own z estimate, in brackets the paper's mean estimate when
the run also scored it) and the CPU it ran on (X an Intel Xeon, E an AMD EPYC, ? not recorded, E+X started
on one and resumed on the other; runs made before every run recorded its CPU take the one noted in the
results folder's ``cpus.yml``); then mean ± std over the seeds of that score and of the final evaluation's,
and each seed's CPU minutes. Under the table, per env, the share of the task-blind-to-oracle gap that each
meta-RL method closes, from the seed means of the same score; and, for the PEARL runs that kept one
(``research/scripts/run_task_inference.py``), the final model's return on the first test and training
tasks with its own adapted z against another task's (issue 19 asks the test tasks' own z to be clearly
above); and, per env, the costliest run on the AMD EPYC against issue 19's 45-minute rule. ``--write``
replaces the lines between ``<!-- state-table:start -->`` and ``<!-- state-table:end -->`` of a Markdown
file; the prose around them stays the author's.
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import yaml

from research.scripts.reproduction_v2_queue import RESULTS, planned_cells
from research.scripts.run_task_inference import result_file
from sb3_pearl_zoo.plots.compute import run_compute
from sb3_pearl_zoo.plots.runs import (
    LEVEL_ALGOS,
    PEARL_ALGOS,
    PER_TASK_ALGOS,
    Evaluations,
    PlotError,
    algo_name,
    cell_problems,
    env_name,
    load_config,
    load_evaluations,
    require_file,
    run_folders,
    slug_env_id,
    sort_algos,
    sort_envs,
)
from sb3_pearl_zoo.plots.table import final_scores

START, END = "<!-- state-table:start -->", "<!-- state-table:end -->"
# Where the CPU of runs that did not record it is noted: ``{<algo folder>/<run folder>: <CPU model name>}``.
NOTED_CPUS_FILE = "cpus.yml"
# The CPU kinds these runs share, by a part of their model name; any other is written out.
CPU_LETTERS = {"EPYC": "E", "Xeon": "X"}
REFERENCE_ALGOS = ("blind_sac", "oracle_sac")
SEEDS = (0, 1, 2)
# Issue 19's budget rule: every cpu-scale run in at most this many CPU minutes (one core, fp32) on a CPU
# without bf16 units, the machine class CI runs on: here the AMD EPYC.
RULE_CPU, RULE_MINUTES = "E", 45.0


@dataclass(frozen=True)
class SeedResult:
    """One finished run: its last-N score (and the mean estimate's), its final score, its CPU and cost."""

    seed: int
    score: float
    mean_estimate: float | None
    final: float
    cpu: str
    cpu_minutes: float
    wall_clock: bool = False  # whether part of the run logged only wall-clock time, not CPU time
    inference: TaskInference | None = None  # the run's task-inference file, if it has one


@dataclass(frozen=True)
class SetInference:
    """One task set of a task-inference file: mean returns with the run's own z and with the next task's,
    the standard error of their per-task difference, the number of tasks, and the zero action's mean
    return (None in files written before it was recorded)."""

    own: float
    other: float
    standard_error: float
    n_tasks: int
    still: float | None


@dataclass(frozen=True)
class TaskInference:
    """A run's task-inference result on its test and training tasks."""

    test: SetInference
    train: SetInference


def noted_cpus(results: pathlib.Path) -> dict[str, str]:
    """The CPUs noted in ``results/cpus.yml`` for runs that did not record theirs (empty without the file)."""
    path = results / NOTED_CPUS_FILE
    if not path.is_file():
        return {}
    try:
        noted = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise PlotError(f"{path} is not valid YAML: {error}") from error
    if not isinstance(noted, dict) or not all(isinstance(value, str) for value in noted.values()):
        raise PlotError(f"{path} must map '<algo>/<run folder>' to a CPU model name, got {noted!r}.")
    unknown = sorted(key for key in noted if not (results / key / "config.yml").is_file())
    if unknown:
        raise PlotError(f"{path} names run folders that {results} does not hold: {', '.join(unknown)}.")
    return noted


def cpu_letter(name: str | None) -> str:
    """The one-letter kind of a CPU model name (the name itself for other kinds, ``?`` for None)."""
    if not name:
        return "?"
    return next((letter for part, letter in CPU_LETTERS.items() if part in name), name)


def run_cpu(run_dir: pathlib.Path, config: dict, noted: dict[str, str]) -> str:
    """The run's CPU letter: its own ``resolved.cpu``, else the one noted for it (both must agree if both
    exist), joined by ``+`` to those of resumes on other kinds of CPU (``resolved.resumed_on``).

    A resume on another model of the same kind (two EPYCs) adds no letter: the letters name kinds, and the
    45-minute rule is read on runs of the rule's kind alone."""
    resolved = config.get("resolved") or {}
    recorded = resolved.get("cpu")
    key = f"{run_dir.parent.name}/{run_dir.name}"
    if recorded and key in noted and noted[key] != recorded:
        raise PlotError(f"{run_dir} records CPU {recorded!r}, but {NOTED_CPUS_FILE} notes {noted[key]!r} for it.")
    names = [recorded or noted.get(key), *(resolved.get("resumed_on") or [])]
    return "+".join(dict.fromkeys(cpu_letter(name) for name in names))


def task_inference(run_dir: pathlib.Path, config: dict) -> TaskInference | None:
    """The own-z and other-task-z returns on training and test tasks of the run's task-inference file for
    its own z estimate, with the standard error of their per-task difference, or None without a file; a
    file for another run or estimate is an error."""
    posterior = (config.get("eval") or {}).get("posterior")
    path = result_file(run_dir, posterior)
    if not path.is_file():
        return None
    result = json.loads(path.read_text())
    expected = {"algo": config.get("algo"), "env_id": config.get("env_id"), "seed": config.get("seed")}
    found = {key: result.get(key) for key in expected}
    if found != expected or result.get("posterior") != posterior:
        raise PlotError(f"{path} describes {found} with z estimate {result.get('posterior')!r}, not this run.")
    sets = {}
    for name in ("test", "train"):
        differences = np.subtract(result[f"{name}_own_per_task"], result[f"{name}_other_per_task"])
        sets[name] = SetInference(
            own=result[f"{name}_own"],
            other=result[f"{name}_other"],
            standard_error=float(np.std(differences, ddof=1) / np.sqrt(len(differences))),
            n_tasks=len(differences),
            still=result.get(f"{name}_still"),
        )
    return TaskInference(**sets)


def seed_result(
    run_dir: pathlib.Path,
    algo: str,
    last: int,
    noted: dict[str, str] | None = None,
    own: Evaluations | None = None,
) -> SeedResult:
    """Read one run folder's scores, CPU and CPU minutes (``noted``: CPUs of runs that did not record theirs;
    ``own``: the run's evaluations when the caller has already loaded them)."""
    config = load_config(run_dir)
    seed = config.get("seed")
    if not isinstance(seed, int) or seed not in SEEDS:
        raise PlotError(
            f"{run_dir / 'config.yml'} has seed {seed!r}; the state table has columns for seeds "
            f"{', '.join(map(str, SEEDS))} only."
        )
    if own is None:
        own = load_evaluations(run_dir, algo)
    mean_estimate = None
    if algo in PEARL_ALGOS and "mean" in ((config.get("eval") or {}).get("also") or []):
        mean_estimate = float(final_scores([load_evaluations(run_dir, algo, posterior="mean")], last).mean())
    require_file(run_dir / "progress.csv", "the run's CPU minutes come from its progress.csv")
    compute = run_compute(run_dir)
    return SeedResult(
        seed=seed,
        score=float(final_scores([own], last).mean()),
        mean_estimate=mean_estimate,
        final=float(final_scores([own], 1).mean()),
        cpu=run_cpu(run_dir, config, noted or {}),
        cpu_minutes=compute.seconds / 60,
        wall_clock=not compute.is_cpu,
        inference=task_inference(run_dir, config) if algo in PEARL_ALGOS else None,
    )


def collect(results: pathlib.Path, last: int) -> dict[str, dict[str, dict[int, SeedResult]]]:
    """``{env id: {algorithm: {seed: result}}}`` of every run folder under ``results``.

    The runs of one cell must be seeds of one configuration, finished, with finite scores (the checks of
    ``plots table``); otherwise the error lists what is wrong.
    """
    cells: dict[str, dict[str, dict[int, SeedResult]]] = {}
    noted = noted_cpus(results)
    for (algo, slug), run_dirs in run_folders(results).items():
        env_id = slug_env_id(slug, run_dirs[0])
        evaluations = [load_evaluations(run_dir, algo) for run_dir in run_dirs]
        problems = cell_problems(algo, evaluations)
        if problems:
            raise PlotError(
                f"The runs of {algo} on {env_id} are not seeds of one finished cell: " + "; ".join(problems)
            )
        results_by_seed = [
            seed_result(run_dir, algo, last, noted, own) for run_dir, own in zip(run_dirs, evaluations, strict=True)
        ]
        cells.setdefault(env_id, {})[algo] = {result.seed: result for result in results_by_seed}
    return cells


def mean_std(values: Sequence[float], decimals: int) -> str:
    """``mean ± std`` (population std, as the results table) of two or more values, else empty."""
    if len(values) < 2:
        return ""
    return f"{np.mean(values):.{decimals}f} ± {np.std(values):.{decimals}f}"


def seed_cell(result: SeedResult | None, decimals: int) -> str:
    """A seed's column: ``score (mean estimate) CPU``, or ``-`` for a seed not yet exported."""
    if result is None:
        return "-"
    also = "" if result.mean_estimate is None else f" ({result.mean_estimate:.{decimals}f})"
    return f"{result.score:.{decimals}f}{also} {result.cpu}"


def table_row(algo: str, env_id: str, seeds: dict[int, SeedResult], decimals: int) -> str:
    """One Markdown row of the state table."""
    ordered = [seeds[seed] for seed in sorted(seeds)]
    scores = mean_std([result.score for result in ordered], decimals)
    mean_estimates = [result.mean_estimate for result in ordered if result.mean_estimate is not None]
    if scores and len(mean_estimates) == len(ordered):
        scores += f" ({mean_std(mean_estimates, decimals)})"
    minutes = ", ".join(
        f"{result.cpu_minutes:.1f}{' (wall)' if result.wall_clock else ''} {result.cpu}" for result in ordered
    )
    columns = [
        f"{algo_name(algo)}, {env_name(env_id)}",
        *(seed_cell(seeds.get(seed), decimals) for seed in SEEDS),
        scores,
        mean_std([result.final for result in ordered], decimals),
        minutes,
    ]
    return "| " + " | ".join(columns) + " |"


def gap_line(env_id: str, algos: dict[str, dict[int, SeedResult]], decimals: int) -> str | None:
    """The share of the task-blind-to-oracle gap each meta-RL method closes on ``env_id`` (None without both)."""
    if not all(name in algos for name in REFERENCE_ALGOS):
        return None
    blind, oracle = (float(np.mean([r.score for r in algos[name].values()])) for name in REFERENCE_ALGOS)
    seeds = "/".join(str(len(algos[name])) for name in REFERENCE_ALGOS)
    parts = []
    for algo in sort_algos(list(algos)):
        if algo in (*REFERENCE_ALGOS, *LEVEL_ALGOS, *PER_TASK_ALGOS):  # the gap is the meta-learners' to close
            continue
        score = float(np.mean([result.score for result in algos[algo].values()]))
        share = f"{(score - blind) / (oracle - blind):.0%}" if oracle != blind else "n/a (oracle = task-blind)"
        n_seeds = len(algos[algo])
        parts.append(f"{algo_name(algo)} {share} ({n_seeds} seed{'s' if n_seeds > 1 else ''})")
    half = (blind + oracle) / 2
    line = (
        f"- {env_name(env_id)}: task-blind {blind:.{decimals}f}, oracle {oracle:.{decimals}f} ({seeds} seeds), "
        f"half the gap {half:.{decimals}f}"
    )
    return line + ("; " + ", ".join(parts) if parts else "") + "."


def cost_line(env_id: str, algos: dict[str, dict[int, SeedResult]]) -> str | None:
    """The budget rule on ``env_id``: how many runs ran whole on the rule's machine class, the costliest of
    them, and those above the limit (None when no run did). Runs that started or resumed on another CPU kind
    are left out: their CPU minutes are not the rule's machine's."""
    ruled = [
        (result.cpu_minutes, algo, result.seed)
        for algo, seeds in algos.items()
        for result in seeds.values()
        if result.cpu == RULE_CPU and not result.wall_clock
    ]
    if not ruled:
        return None
    minutes, algo, seed = max(ruled)
    over = sorted((item for item in ruled if item[0] > RULE_MINUTES), reverse=True)
    verdict = (
        f"none above {RULE_MINUTES:.0f}"
        if not over
        else f"{len(over)} above {RULE_MINUTES:.0f}: "
        + ", ".join(f"{algo_name(name)} seed {number} {cost:.1f}" for cost, name, number in over)
    )
    return (
        f"- {env_name(env_id)}: {len(ruled)} run{'s' if len(ruled) > 1 else ''}, the costliest "
        f"{minutes:.1f} ({algo_name(algo)} seed {seed}); {verdict}."
    )


def inference_line(algo: str, env_id: str, seeds: dict[int, SeedResult], decimals: int) -> str | None:
    """Own z against another task's on the test and training tasks, over the seeds that kept the check (per
    seed the difference ± its standard error over the tasks)."""
    kept = {seed: result.inference for seed, result in sorted(seeds.items()) if result.inference is not None}
    if not kept:
        return None
    parts, stills = [], []
    for label, task_sets in (
        ("test tasks", [inference.test for inference in kept.values()]),
        ("training tasks", [inference.train for inference in kept.values()]),
    ):
        own, other = float(np.mean([s.own for s in task_sets])), float(np.mean([s.other for s in task_sets]))
        per_seed = ", ".join(f"{s.own - s.other:+.{decimals}f} ± {s.standard_error:.{decimals}f}" for s in task_sets)
        parts.append(
            f"{label} {own:.{decimals}f} against {other:.{decimals}f} ({own - other:+.{decimals}f}; seeds {per_seed})"
        )
        recorded = [s.still for s in task_sets if s.still is not None]
        stills.append(float(np.mean(recorded)) if recorded else None)
    if None not in stills:  # the same tasks and start states in every seed, so one number per set
        parts.append(f"the zero action {stills[0]:.{decimals}f} and {stills[1]:.{decimals}f}")
    seed_list = ", ".join(map(str, kept))
    counts = sorted({f"{i.test.n_tasks} test and {i.train.n_tasks} training" for i in kept.values()})
    return (
        f"- {algo_name(algo)}, {env_name(env_id)} (seed{'s' if len(kept) > 1 else ''} {seed_list}; "
        f"{' or '.join(counts)} tasks): " + "; ".join(parts) + "."
    )


def state_table(results: pathlib.Path, last: int = 5, decimals: int = 1) -> str:
    """The Markdown state table of ``results``, with the gap shares under it and the count of cells done."""
    cells = collect(results, last)
    header = (
        f"| run | seed 0 | seed 1 | seed 2 | last {last}, mean ± std | final, mean ± std | CPU min |\n"
        "|---|---|---|---|---|---|---|"
    )
    rows, gaps, inferences, costs = [], [], [], []
    for env_id in sort_envs(list(cells)):
        for algo in sort_algos(list(cells[env_id])):
            rows.append(table_row(algo, env_id, cells[env_id][algo], decimals))
            inference = inference_line(algo, env_id, cells[env_id][algo], decimals)
            if inference:
                inferences.append(inference)
        gap = gap_line(env_id, cells[env_id], decimals)
        if gap:
            gaps.append(gap)
        cost = cost_line(env_id, cells[env_id])
        if cost:
            costs.append(cost)
    planned = planned_cells()
    done = sum(seed in cells.get(env_id, {}).get(algo, {}) for algo, env_id, seed in planned)
    carried = sum(len(algos.get("sac200", {})) for algos in cells.values())
    footer = [
        "",
        f"Share of the gap from the task-blind to the oracle SAC closed (last {last}, seed means):",
        *gaps,
    ]
    if inferences:
        footer += [
            "",
            "The final model's return with its own adapted z against the next task's z, on the first test "
            "and training tasks (`task_inference_<z estimate>.json` in the run folders; mean over the seeds "
            "that kept it; per seed the difference ± its standard error over the tasks), and the zero action's "
            "return from the same start states (test, training):",
            *inferences,
        ]
    if costs:
        footer += [
            "",
            f"The {RULE_MINUTES:.0f}-minute rule on the AMD EPYC (E, no bf16 units; CPU minutes of the runs that ran "
            "there whole):",
            *costs,
        ]
    footer += [
        "",
        f"{done} of the {len(planned)} planned cells are exported (SAC-200's {carried} runs are carried over and "
        "not counted).",
    ]
    return "\n".join([header, *rows, *footer])


def replace_block(text: str, block: str, path: pathlib.Path) -> str:
    """``text`` with the lines between the state-table markers replaced by ``block``."""
    if text.count(START) != 1 or text.count(END) != 1 or text.index(START) > text.index(END):
        raise SystemExit(f"{path} needs exactly one {START} line followed by one {END} line.")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{block}\n{END}{tail}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="?", type=pathlib.Path, default=RESULTS, help="exported run folders")
    parser.add_argument("--last", type=int, default=5, help="evaluations averaged per seed (default 5)")
    parser.add_argument("--write", type=pathlib.Path, help="Markdown file whose state-table block to replace")
    args = parser.parse_args(argv)
    try:
        block = state_table(args.results, args.last)
    except PlotError as error:
        raise SystemExit(str(error)) from error
    if args.write is None:
        print(block)
        return
    if not args.write.is_file():
        raise SystemExit(f"{args.write} does not exist; --write replaces the state-table block of a Markdown file.")
    args.write.write_text(replace_block(args.write.read_text(), block, args.write))
    print(f"Wrote the state table of {args.results} into {args.write}.")


if __name__ == "__main__":
    main()
