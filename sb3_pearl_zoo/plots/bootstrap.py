"""rliable's stratified bootstrap intervals, made reproducible from one seed.

rliable 1.2 draws its resamples from NumPy's global generator (``np.random.choice``), not from the
``random_state`` it is given. :func:`interval_estimates` seeds the global generator for each key, so a
key's interval depends only on its own scores and the seed (not on which other keys were estimated, nor
in what order), and restores the caller's global state afterwards.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from sb3_pearl_zoo.plots.runs import PlotError


def interval_estimates(
    scores: Mapping[str, Any], statistic: Callable[..., np.ndarray], reps: int, seed: int = 0
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The point estimate and 95 % percentile interval of ``statistic`` for each key of ``scores``.

    :param scores: ``{key: matrix}`` with a ``[runs, tasks]`` matrix (runs resampled within each task), or
        ``{key: [matrix_x, matrix_y]}`` (each matrix's runs resampled independently): rliable's
        ``score_dict``.
    :param statistic: maps the (resampled) matrix, or the two matrices, to a 1-D array.
    :return: ``{key: (points, lows, highs)}``, each a 1-D array as long as the statistic's.
    """
    try:
        from rliable import library
    except ImportError as error:  # rliable 1.2 needs arch < 8, which fails to import with pandas >= 3
        raise PlotError(
            f"Bootstrap intervals need rliable, which failed to import ({error}). Install it with "
            "`pip install rliable`; with rliable 1.2 (arch 7) also `pip install 'pandas<3'`."
        ) from error
    global_state = np.random.get_state()
    estimates = {}
    try:
        for key, matrix in scores.items():
            np.random.seed(seed)
            with warnings.catch_warnings():
                # rliable passes a RandomState to arch through an argument that arch deprecates.
                warnings.simplefilter("ignore", FutureWarning)
                points, intervals = library.get_interval_estimates(
                    {key: matrix}, statistic, reps=reps, random_state=np.random.RandomState(seed)
                )
            estimates[key] = (np.asarray(points[key]), np.asarray(intervals[key][0]), np.asarray(intervals[key][1]))
    finally:
        np.random.set_state(global_state)
    return estimates
