"""SB3 loggers for run folders: stdout, ``progress.csv`` that a resumed run continues, TensorBoard."""

from __future__ import annotations

import csv
import io
import pathlib
import sys
import warnings
from typing import Any

from stable_baselines3.common.logger import (
    Figure,
    FormatUnsupportedError,
    HParam,
    HumanOutputFormat,
    Image,
    KVWriter,
    Logger,
    TensorBoardOutputFormat,
    Video,
    filter_excluded_keys,
)

from sb3_pearl.common.atomic_files import write_text_atomically

PROGRESS_FILE = "progress.csv"
STEP_COLUMN = "time/total_timesteps"


class ContinuedCSVOutputFormat(KVWriter):
    """SB3's CSV format (same columns, quoting and values), written so that a kill never breaks the file.

    SB3's writer opens ``progress.csv`` with ``w+`` (a resumed run would erase its history) and, when new
    columns appear, rewrites the file in place (a kill there leaves a broken file). This one continues an
    existing file, writes each row with one ``write`` call followed by a flush (a kill leaves at most a
    partial last line, which :func:`truncate_progress` drops), and rewrites the file for new columns
    beside it, renamed into place.
    """

    separator = ","
    quotechar = '"'

    def __init__(self, filename: str | pathlib.Path):
        self.path = pathlib.Path(filename)
        self.keys: list[str] = []
        if self.path.is_file() and self.path.stat().st_size > 0:
            with self.path.open(newline="") as file:
                header = file.readline().rstrip("\n")
            self.keys = header.split(self.separator) if header else []
        self.file = self.path.open("a")

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        key_values = filter_excluded_keys(key_values, key_excluded, "csv")
        extra_keys = sorted(key_values.keys() - set(self.keys))
        if extra_keys:
            self._add_columns(extra_keys)
        self.file.write(self.separator.join(self._format(key_values.get(key)) for key in self.keys) + "\n")
        self.file.flush()

    def _format(self, value: Any) -> str:
        if isinstance(value, (Video, Figure, Image, HParam)):
            raise FormatUnsupportedError(["csv"], type(value).__name__.lower())
        if isinstance(value, str):
            return self.quotechar + value.replace(self.quotechar, self.quotechar * 2) + self.quotechar
        return "" if value is None else str(value)

    def _add_columns(self, extra_keys: list[str]) -> None:
        """Rewrite the file with the new columns (empty in the rows so far), beside it and renamed in."""
        self.file.close()
        lines = self.path.read_text().splitlines() if self.path.is_file() else []
        padding = self.separator * len(extra_keys)
        self.keys.extend(extra_keys)
        rows = [line + padding for line in lines[1:]]
        write_text_atomically(self.path, "\n".join([self.separator.join(self.keys), *rows]) + "\n")
        self.file = self.path.open("a")

    def close(self) -> None:
        self.file.close()


def truncate_progress(path: str | pathlib.Path, max_timesteps: int) -> int:
    """Drop the rows of a ``progress.csv`` logged after ``max_timesteps`` (they are redone on resume), and
    a partial last row that a kill during its write left (a line without its end or its fields).

    :return: the number of rows dropped.
    """
    path = pathlib.Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    text = path.read_text()
    lines = text.split("\n")
    complete = lines[:-1]  # the piece after the last newline is a partial row (empty if none)
    if not complete:
        path.unlink()
        return 0
    rows = list(csv.reader(complete))
    header, body = rows[0], rows[1:]
    whole = [row for row in body if len(row) == len(header)]
    if STEP_COLUMN in header:
        column = header.index(STEP_COLUMN)
        kept = [row for row in whole if row[column] == "" or float(row[column]) <= max_timesteps]
    else:
        kept = whole
    dropped = len(body) - len(kept) + (1 if lines[-1] else 0)
    if dropped:
        buffer = io.StringIO()
        # SB3 writes unquoted numbers and quoted strings; csv's minimal quoting writes the same values back.
        csv.writer(buffer, lineterminator="\n").writerows([header, *kept])
        write_text_atomically(path, buffer.getvalue())
    return dropped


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
