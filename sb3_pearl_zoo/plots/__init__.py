"""The paper's figures and final-performance table, drawn from ``train.py``'s run folders.

A log folder holds one folder per algorithm and one per run below it::

    LOGDIR/<algo>/<env id with "/" replaced by "-">_<n>/
        config.yml         algo, env_id, seed, scale, env_kwargs, hyperparams, eval (n_explore_steps, posterior)
        evaluations.npz    timesteps [E], results [E, tasks * episodes], task_returns [E, tasks, episodes], ...
        progress.csv       SB3's CSV log (train/kl_dim_j, train/posterior_var_dim_j per latent dimension j)
        model.zip          PEARL runs: the trained model

Subcommands (``python -m sb3_pearl_zoo.plots SUBCOMMAND --help``):

- ``curves``: meta-test return vs meta-training environment steps, mean and std over seeds, one line per
  algorithm; SAC-200 is a level line (``sac``, the per-task SAC learning curves, belongs to ``sac``).
- ``sac``: per-task SAC return vs environment steps on each task, with the final returns of the PEARL
  variants as level lines ("<algo> (200 steps)"): SAC needs far more steps.
- ``table``: the final-performance table in Markdown, in the paper's layout (rows PEARL, Vanilla PEARL,
  RBF-PEARL, RBF-PEARL-fp, SAC-200, SAC, MAML, RL2; one column per environment), with mean +- std over
  seeds and rliable's interquartile mean with a 95 % stratified-bootstrap confidence interval.
- ``compare``: pairwise comparisons in Markdown (RBF-PEARL against PEARL, each meta-RL algorithm against
  SAC-200 and the task-blind SAC, or the pairs asked for): the difference of means with Welch's interval
  over seeds and rliable's probability of improvement with its bootstrap interval, and a verdict.
- ``compute``: the CPU minutes per run of each cell, in the table's layout (from ``progress.csv``).
- ``collapse``: per-latent-dimension KL (top) and posterior variance (bottom) over meta-training, one
  panel column per run (seeds collapse at different times, so they are not averaged).
- ``latents``: the adapted z of the training (or test) tasks, coloured by each task's type (see
  :func:`task_colours`).
- ``rbf``: the RBF Gaussians of one latent dimension of the actor with the tasks' z on them.
- ``frozen``: the encoder analysis: runs trained on another run's frozen encoder (dashed, in the
  source algorithm's colour) next to ordinary runs.
- ``ablation``: final meta-test return against the values of one hyperparameter (the paper's RBF
  ablation over k), mean and std over seeds; it also prints the points, seed by seed, in Markdown
  (:func:`~sb3_pearl_zoo.plots.ablation.ablation_table`).
- ``trajectories``: social navigation: the adapted robot's path (coloured by time step) and the humans'
  paths for the paper's four reward weightings.

Conventions: a run's curve is the mean over meta-test tasks (and episodes) of each evaluation; seeds are
aligned on the timesteps that all of an algorithm's runs evaluated (runs of different lengths are cut to
the shared ones, nothing is interpolated); std is over seeds with numpy's default ``ddof=0``. Figures are
:class:`matplotlib.figure.Figure` objects built without pyplot, so importing this package changes
no backend and saving needs no display.

Modules: :mod:`~sb3_pearl_zoo.plots.runs` (reading run folders, names and colours, :class:`PlotError`),
:mod:`~sb3_pearl_zoo.plots.curves` (``curves``, ``sac``), :mod:`~sb3_pearl_zoo.plots.table` (``table``),
:mod:`~sb3_pearl_zoo.plots.compare` (``compare``), :mod:`~sb3_pearl_zoo.plots.compute` (``compute``),
:mod:`~sb3_pearl_zoo.plots.bootstrap` (rliable's intervals, seeded),
:mod:`~sb3_pearl_zoo.plots.collapse` (``collapse``), :mod:`~sb3_pearl_zoo.plots.latents` (``latents``, ``rbf``),
:mod:`~sb3_pearl_zoo.plots.trajectories` (``trajectories``), :mod:`~sb3_pearl_zoo.plots.ablation` (``ablation``)
and :mod:`~sb3_pearl_zoo.plots.cli` (the command line that ``python -m`` runs).
"""

from sb3_pearl_zoo.plots.ablation import ablation_figure, ablation_scores, ablation_table
from sb3_pearl_zoo.plots.cli import build_parser, main
from sb3_pearl_zoo.plots.collapse import collapse_figure
from sb3_pearl_zoo.plots.compare import Comparison, comparison_report, probability_of_improvement
from sb3_pearl_zoo.plots.compute import compute_table, run_compute, segment_total
from sb3_pearl_zoo.plots.curves import curves_figure, frozen_encoder_figure, sac_figure
from sb3_pearl_zoo.plots.latents import TaskColours, adapted_latents, latents_figure, rbf_figure, task_colours
from sb3_pearl_zoo.plots.runs import (
    Evaluations,
    PlotError,
    algo_name,
    env_name,
    env_slug,
    load_config,
    load_env_runs,
    load_evaluations,
    load_run_model,
    read_progress,
)
from sb3_pearl_zoo.plots.table import final_table, iqm_intervals
from sb3_pearl_zoo.plots.trajectories import PAPER_WEIGHTS, trajectories_figure

__all__ = [
    "PAPER_WEIGHTS",
    "Comparison",
    "Evaluations",
    "PlotError",
    "TaskColours",
    "ablation_figure",
    "ablation_scores",
    "ablation_table",
    "adapted_latents",
    "algo_name",
    "build_parser",
    "collapse_figure",
    "comparison_report",
    "compute_table",
    "curves_figure",
    "env_name",
    "env_slug",
    "final_table",
    "frozen_encoder_figure",
    "iqm_intervals",
    "latents_figure",
    "load_config",
    "load_env_runs",
    "load_evaluations",
    "load_run_model",
    "main",
    "probability_of_improvement",
    "rbf_figure",
    "read_progress",
    "run_compute",
    "sac_figure",
    "segment_total",
    "task_colours",
    "trajectories_figure",
]
