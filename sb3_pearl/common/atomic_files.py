"""Writing a run folder's files so that a kill at any moment leaves either the old file or the new one.

Each file is written beside its destination, under a hidden name that keeps the suffix (SB3's ``save``
and NumPy's ``savez`` would otherwise append one), flushed to disk and renamed into place: on POSIX
``os.replace`` is atomic, so a reader (a resumed run, ``sweep --continue``, the plots) never sees a
half-written model, evaluation log or configuration.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
from collections.abc import Iterator

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_pearl.common.guards import check_finite_model


def partial_path(path: str | pathlib.Path) -> pathlib.Path:
    """The hidden name a file is written under before it replaces ``path``: ``.<stem>.partial<suffix>``."""
    path = pathlib.Path(path)
    return path.with_name(f".{path.stem}.partial{path.suffix}")


@contextlib.contextmanager
def replaced_on_success(path: str | pathlib.Path) -> Iterator[pathlib.Path]:
    """Yield a path to write ``path``'s new content to; once the block succeeds, the file is synced and
    renamed onto ``path``. If the block raises, ``path`` is left as it was and the partial file removed."""
    path = pathlib.Path(path)
    partial = partial_path(path)
    try:
        yield partial
        with partial.open("rb+") as file:
            os.fsync(file.fileno())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def write_text_atomically(path: str | pathlib.Path, text: str) -> None:
    """Replace ``path`` with ``text`` (all of it, or nothing if killed)."""
    with replaced_on_success(path) as partial:
        partial.write_text(text)


def savez_atomically(path: str | pathlib.Path, **arrays: object) -> None:
    """``np.savez(path, **arrays)``, all or nothing."""
    with replaced_on_success(path) as partial:
        np.savez(partial, **arrays)


def save_model(model: BaseAlgorithm, path: str | pathlib.Path) -> None:
    """``model.save(path)``, all or nothing, refused (:class:`~sb3_pearl.common.guards.NonFiniteError`) if a
    parameter is non-finite, so that a diverged model never replaces a good file."""
    check_finite_model(model, str(path))
    with replaced_on_success(path) as partial:
        model.save(partial)
