"""The sweep's files: `sweep.csv` (one row per run) and the partial store that
lets an interrupted sweep resume.

`sweep.csv` has the columns `frictionjax.sweep.ROW_FIELDS` in that order: the
model, release time (s), zeta (empty for models without bristles), the metrics
(s, m), the solver's step counts, its result code and `success`
(`true`/`false`). Floats are written with 10 significant digits.

While a sweep runs, each finished chunk's rows are appended to
`sweep.partial.csv` and flushed to disk; `sweep.partial.json` holds the
options they were computed with. A resumed sweep keeps those rows (after
checking the options are the same) and runs only the rest.
"""

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

from .atomic import write_text_atomic
from .sweep import ROW_FIELDS, STAT_NAMES, row_key

PARTIAL_CSV = "sweep.partial.csv"
PARTIAL_JSON = "sweep.partial.json"


class SweepFileError(ValueError):
    """A sweep file that cannot be read or resumed; the message names the file."""


def sweep_csv(rows: Sequence[dict], header: bool = True) -> str:
    """`sweep.csv` text: one row per run, columns `ROW_FIELDS` (and their
    names first, unless `header` is False)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(ROW_FIELDS)
    for row in rows:
        cells = []
        for name in ROW_FIELDS:
            value = row[name]
            if name == "zeta" and row["model"] != "lugre":
                cells.append("")
            elif isinstance(value, bool):
                cells.append("true" if value else "false")
            elif isinstance(value, float):
                cells.append(f"{value:.10g}")
            else:
                cells.append(str(value))
        writer.writerow(cells)
    return buffer.getvalue()


def read_sweep_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a `sweep.csv` written by `sweep_csv`, with their types (an
    empty cell reads as NaN). A last line without its newline (a write cut
    short) is left out.

    Raises:
        SweepFileError: a header other than `ROW_FIELDS`, or a cell that does
            not parse (the message names the line).
    """
    path = Path(path)
    text = path.read_text()
    reader = csv.DictReader(io.StringIO(text[: text.rfind("\n") + 1]))
    if tuple(reader.fieldnames or ()) != ROW_FIELDS:
        raise SweepFileError(f"{path}: not a sweep.csv of this version (header)")
    rows = []
    for line, cells in enumerate(reader, start=2):
        try:
            row = {}
            for name in ROW_FIELDS:
                cell = cells[name]
                if name == "model":
                    row[name] = cell
                elif name == "success":
                    row[name] = cell == "true"
                elif name in STAT_NAMES:
                    row[name] = int(cell)
                else:
                    row[name] = float(cell) if cell else math.nan
        except (TypeError, ValueError) as error:
            raise SweepFileError(f"{path}, line {line}: {error}") from None
        rows.append(row)
    return rows


def key_of(row: dict) -> tuple[str, str, str]:
    """The `row_key` of a sweep row (model, release time, zeta)."""
    return row_key(row["model"], row["release_time"], row["zeta"])


class PartialStore:
    """The finished runs of one sweep in a folder, written as chunks finish.

    Args:
        folder: where `sweep.partial.csv` and `sweep.partial.json` live.
        settings: the options that define the sweep's runs (JSON-serialisable);
            a resume with other settings is refused.
    """

    def __init__(self, folder: str | os.PathLike, settings: dict):
        self.folder = Path(folder)
        self.settings = settings
        self.csv_path = self.folder / PARTIAL_CSV
        self.json_path = self.folder / PARTIAL_JSON

    def load(self) -> list[dict]:
        """The runs an interrupted sweep saved here; [] if there are none.

        Raises:
            SweepFileError: the saved runs were made with other settings, or
                the files cannot be read.
        """
        if not self.csv_path.exists() or not self.json_path.exists():
            return []
        try:
            saved = json.loads(self.json_path.read_text())
        except (OSError, ValueError) as error:
            raise SweepFileError(
                f"--resume: cannot read {self.json_path}: {error}"
            ) from None
        if saved != self.settings:
            differ = sorted(
                k for k in self.settings if saved.get(k) != self.settings.get(k)
            )
            raise SweepFileError(
                f"--resume: {self.csv_path} was started with other options "
                f"({', '.join(differ) or 'format'} differ); rerun with the same "
                "options, or without --resume to start again"
            )
        return read_sweep_csv(self.csv_path)

    def start(self, kept: Sequence[dict] = ()) -> None:
        """Write the store afresh: the header, the `kept` rows and the settings.

        A fresh sweep must not inherit another sweep's runs, and a resumed one
        must not append after a line cut short.
        """
        write_text_atomic(self.csv_path, sweep_csv(kept))
        write_text_atomic(self.json_path, json.dumps(self.settings, indent=2) + "\n")

    def append(self, rows: Sequence[dict]) -> None:
        """Append a finished chunk's rows and flush them to disk (one write
        per chunk, not a rewrite of all rows so far)."""
        with open(self.csv_path, "a") as handle:
            handle.write(sweep_csv(rows, header=False))
            handle.flush()
            os.fsync(handle.fileno())

    def remove(self) -> None:
        """Delete the store (the sweep's outputs are written)."""
        for path in (self.csv_path, self.json_path):
            path.unlink(missing_ok=True)
