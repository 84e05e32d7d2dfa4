"""The one CSV reader of measured records (experiments' `t,x` and their
other signals, the EMPS carriage's `t,qm,qg,vir`), with one set of messages,
and the CSV writer of `synth`'s records.

Written by hand rather than with `numpy.loadtxt` or `csv.DictReader` alone
because every bad cell must be reported as one line naming the file, the line
and the column, which neither does.
"""

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..experiment import Record

#: The fewest samples an experiment's record may have.
MIN_SAMPLES = 10


def read_json_object(
    path: str | os.PathLike, error: type[DataError] = DataError, what: str = "file"
) -> dict:
    """The JSON object in the file `path` (`what` it is, for the messages).

    Raises:
        error: a missing or unreadable file, invalid JSON, or JSON that is not
            an object; one line naming the file.
    """
    path = Path(path)
    try:
        content = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as reason:
        raise error(f"{path}: cannot read: {reason}") from None
    except json.JSONDecodeError as reason:
        raise error(f"{path}: not valid JSON: {reason}") from None
    if not isinstance(content, dict):
        raise error(f"{path}: expected a JSON object")
    return content


def has_column(path: str | os.PathLike, column: str) -> bool:
    """Whether the header line of the CSV file `path` names `column` (False
    for a file that cannot be read: `read_columns` reports it)."""
    try:
        with open(path, newline="") as handle:
            header = next(csv.reader(handle), [])
    except (OSError, UnicodeDecodeError):
        return False
    return column in [name.strip() for name in header]


def read_columns(
    path: str | os.PathLike,
    columns: tuple[str, ...],
    min_rows: int,
    min_time: float | None = None,
) -> dict[str, np.ndarray]:
    """Read the named columns of a CSV file with a header line.

    The first of `columns` is time (s): it must increase strictly. Other
    columns may be present and are ignored; blank lines are skipped.

    Args:
        path: the CSV file.
        columns: the columns to read, time first.
        min_rows: the fewest data rows accepted.
        min_time: if given, the earliest time accepted (s).

    Returns:
        Each column as a float64 array, by name.

    Raises:
        DataError: a missing file or column, a missing, non-numeric or
            non-finite cell, a time that does not increase or is before
            `min_time`, fewer than
            `min_rows` rows; the message names the file, line and column.
    """
    path = Path(path)
    try:
        with open(path, newline="") as handle:
            rows = list(csv.reader(handle))
    except FileNotFoundError:
        raise DataError(f"{path}: data file not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise DataError(f"{path}: cannot read: {error}") from None
    if not rows:
        raise DataError(f"{path}: empty file (expected a header {','.join(columns)})")
    header = [name.strip() for name in rows[0]]
    for column in columns:
        if column not in header:
            raise DataError(
                f"{path}: line 1: missing column {column!r} (header {header})"
            )
    index = [header.index(column) for column in columns]
    time = columns[0]
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        numbers = []
        for column, i in zip(columns, index):
            if i >= len(row):
                raise DataError(f"{path}: line {line}: column {column!r} is missing")
            cell = row[i].strip()
            try:
                number = float(cell)
            except ValueError:
                raise DataError(
                    f"{path}: line {line}: column {column!r} is not a number: {cell!r}"
                ) from None
            if not math.isfinite(number):
                raise DataError(f"{path}: line {line}: column {column!r} is {cell}")
            numbers.append(number)
        if not values and min_time is not None and numbers[0] < min_time:
            raise DataError(
                f"{path}: line {line}: {time} must be >= {min_time:g}, got {numbers[0]}"
            )
        if values and numbers[0] <= values[-1][0]:
            previous = values[-1][0]
            if numbers[0] == previous:
                raise DataError(f"{path}: line {line}: {time} {numbers[0]} is repeated")
            raise DataError(
                f"{path}: line {line}: {time} {numbers[0]} is before the previous "
                f"{previous} ({time} must increase)"
            )
        values.append(numbers)
    if len(values) < min_rows:
        raise DataError(
            f"{path}: {len(values)} samples; at least {min_rows} are needed"
        )
    table = np.asarray(values, dtype=float)
    return {column: table[:, i] for i, column in enumerate(columns)}


def read_record(path: str | os.PathLike, columns: tuple[str, ...] = ("x",)) -> Record:
    """Read one CSV record with header `t` and `columns` (default `x`; other
    columns are allowed, and `v` is kept where the header has it, for
    `frictionjax score`).

    Raises:
        DataError: missing file or column, a non-numeric or non-finite value,
            times not strictly increasing or negative, fewer than
            `MIN_SAMPLES` rows; the message names the file, line and column.
    """
    wanted = tuple(dict.fromkeys(columns))
    extra = tuple(c for c in ("x", "v") if c not in wanted and has_column(path, c))
    table = read_columns(path, ("t", *wanted, *extra), MIN_SAMPLES, min_time=0.0)
    signals = {c: table[c] for c in (*wanted, *extra)}
    return Record(t=table["t"], x=signals.pop("x", None), columns=signals)


def record_csv(t, signals) -> str:
    """The CSV text of a record: `t` and each signal of `signals` (a dict by
    column, or the position array alone, written as `x`), full float64
    precision."""
    if not isinstance(signals, dict):
        signals = {"x": signals}
    names = list(signals)
    lines = [",".join(["t", *names])]
    columns = [np.asarray(signals[n], dtype=float) for n in names]
    for i, ti in enumerate(map(float, t)):
        lines.append(",".join([repr(ti)] + [repr(float(c[i])) for c in columns]))
    return "\n".join(lines) + "\n"
