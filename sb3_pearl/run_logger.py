"""SB3 loggers for run folders: stdout, ``progress.csv`` that a resumed run continues, TensorBoard."""

from __future__ import annotations

import csv
import os
import pathlib
import sys
import warnings

from stable_baselines3.common.logger import (
    CSVOutputFormat,
    HumanOutputFormat,
    KVWriter,
    Logger,
    TensorBoardOutputFormat,
)

PROGRESS_FILE = "progress.csv"
STEP_COLUMN = "time/total_timesteps"


class ContinuedCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV writer, but an existing file is continued instead of truncated.

    SB3 opens ``progress.csv`` with mode ``w+``, so a resumed run would erase its history. This writer
    opens an existing file with ``r+``, takes its header as the known columns and appends; SB3's own
    code still rewrites the header when new columns appear.
    """

    def __init__(self, filename: str | pathlib.Path):
        path = pathlib.Path(filename)
        if not path.is_file() or path.stat().st_size == 0:
            super().__init__(str(path))
            return
        self.file = path.open("r+")
        header = self.file.readline().rstrip("\n")
        self.keys = header.split(",") if header else []
        self.separator = ","
        self.quotechar = '"'
        self.file.seek(0, os.SEEK_END)


def truncate_progress(path: str | pathlib.Path, max_timesteps: int) -> int:
    """Drop the rows of a ``progress.csv`` logged after ``max_timesteps`` (they are redone on resume).

    :return: the number of rows dropped.
    """
    path = pathlib.Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    with path.open(newline="") as file:
        rows = list(csv.reader(file))
    header, body = rows[0], rows[1:]
    if STEP_COLUMN not in header:
        return 0
    column = header.index(STEP_COLUMN)
    kept = [row for row in body if row[column] == "" or float(row[column]) <= max_timesteps]
    with path.open("w", newline="") as file:
        # SB3 writes unquoted numbers and quoted strings; csv's minimal quoting writes the same values back.
        csv.writer(file, lineterminator="\n").writerows([header, *kept])
    return len(body) - len(kept)


def make_run_logger(run_dir: str | pathlib.Path, verbose: int = 1, tensorboard: bool = True) -> Logger:
    """A logger writing stdout (``verbose >= 1``), ``progress.csv`` (continued if present) and TensorBoard."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    formats: list[KVWriter] = [ContinuedCSVOutputFormat(run_dir / PROGRESS_FILE)]
    if verbose >= 1:
        formats.insert(0, HumanOutputFormat(sys.stdout))
    if tensorboard:
        try:
            formats.append(TensorBoardOutputFormat(str(run_dir)))
        except AssertionError:
            warnings.warn(
                "TensorBoard is not installed, so this run writes no TensorBoard events "
                "(pip install tensorboard, or the package's 'extra' extra).",
                stacklevel=2,
            )
    return Logger(folder=str(run_dir), output_formats=formats)
