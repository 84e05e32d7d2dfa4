"""The EMPS record: reading `DATA_EMPS.csv` with validation, and finding it.

The file stays outside the repository. It is looked up from an explicit path,
then the environment variable `FRICTIONJAX_EMPS_DATA`, then
`../shared/data/emps/DATA_EMPS.csv` beside the repository.
"""

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..formats.csv import has_column, read_columns

#: Columns the record must have, in any order.
COLUMNS = ("t", "qm", "qg", "vir")

#: An optional column: a known input added to the controller's output after
#: its saturation and already included in `vir` (the benchmark's validation
#: record with pulses). The benchmark names it in newtons, but its values are
#: in the units of `vir` (`PULSE_UNITS`, docs/experiments.md).
PULSES = "pulses_N"

#: How the `pulses_N` column may be read: `"V"` (the default, the benchmark
#: record's convention: added to the saturated output as it is, so the motor
#: force gains `gtau*pulses`) or `"N"` (a force at the motor: `pulses/gtau` is
#: added to the output).
PULSE_UNITS = ("V", "N")

#: Environment variable naming the data file (or its folder).
DATA_ENV = "FRICTIONJAX_EMPS_DATA"

#: The data file's name in the benchmark.
DATA_NAME = "DATA_EMPS.csv"

#: The benchmark's validation record with pulses, converted to CSV the same
#: way (columns `t,qm,qg,vir,pulses_N`).
PULSES_DATA_NAME = "DATA_EMPS_PULSES.csv"

#: The fewest rows a record may have (the filters need some length).
MIN_ROWS = 200

#: How far the sample spacing may wander from its median, relative.
SPACING_TOLERANCE = 1e-3


class EMPSDataError(DataError):
    """A bad EMPS record; the message names the file, line and column."""


@dataclass(frozen=True)
class EMPSRecord:
    """One EMPS record sampled at the controller's rate.

    Attributes:
        t: sample times, s.
        qm: measured carriage position, m.
        qg: reference position, m.
        vir: controller output (motor voltage), V.
        dt: the sample period, s (the median spacing of `t`).
        path: the file it was read from.
        pulses: the `pulses_N` column as recorded, or `None` where the
            record has none: an input added after the controller's
            saturation, in `pulses_unit`.
        pulses_unit: `"V"` (`vir = sat(controller) + pulses`) or `"N"`
            (`vir = sat(controller) + pulses/gtau`); `PULSE_UNITS`.
    """

    t: np.ndarray
    qm: np.ndarray
    qg: np.ndarray
    vir: np.ndarray
    dt: float
    path: Path | None = None
    pulses: np.ndarray | None = None
    pulses_unit: str = "V"

    def __post_init__(self):
        check_pulses_unit(self.pulses_unit)

    def __len__(self) -> int:
        return self.t.size

    def window(self, start: int, stop: int) -> "EMPSRecord":
        """Rows `start:stop` of the record (times kept, not shifted)."""
        return EMPSRecord(
            t=self.t[start:stop],
            qm=self.qm[start:stop],
            qg=self.qg[start:stop],
            vir=self.vir[start:stop],
            dt=self.dt,
            path=self.path,
            pulses=None if self.pulses is None else self.pulses[start:stop],
            pulses_unit=self.pulses_unit,
        )

    def pulse_output(self, gain: float) -> np.ndarray | None:
        """The pulses as the input added to the controller's output, V
        (`None` without pulses); `gain` is gtau, N/V, used for `"N"`."""
        if self.pulses is None:
            return None
        return self.pulses if self.pulses_unit == "V" else self.pulses / gain


def check_pulses_unit(unit) -> str:
    """`unit` if it is one of `PULSE_UNITS`; else `EMPSDataError` naming
    the field `pulses_unit`."""
    if unit not in PULSE_UNITS:
        raise EMPSDataError(
            f"pulses_unit: expected one of {list(PULSE_UNITS)}, got {unit!r}"
        )
    return unit


def load_emps(path: str | Path, pulses_unit: str = "V") -> EMPSRecord:
    """Read an EMPS CSV with header `t,qm,qg,vir` and, if the header has it,
    the `pulses_N` column (other columns ignored), read in `pulses_unit`
    (`PULSE_UNITS`; `"V"`, the benchmark record's convention, by default).

    Raises:
        EMPSDataError: what `identification.records.read_columns` rejects
            (a missing file or column, a bad cell, times that do not
            increase, fewer than `MIN_ROWS` rows), and times not evenly
            spaced (to `SPACING_TOLERANCE` of the median spacing). The
            message names the field `data`, the file, line and column.
    """
    path = Path(path)
    check_pulses_unit(pulses_unit)
    try:
        names = COLUMNS + ((PULSES,) if has_column(path, PULSES) else ())
        columns = read_columns(path, names, MIN_ROWS)
    except DataError as error:
        raise EMPSDataError(f"data: {error}") from None
    t = columns["t"]
    spacing = np.diff(t)
    dt = float(np.median(spacing))
    uneven = np.flatnonzero(np.abs(spacing - dt) > SPACING_TOLERANCE * dt)
    if uneven.size:
        line = int(uneven[0]) + 3
        raise EMPSDataError(
            f"data: {path}: line {line}: column 't' is not evenly spaced "
            f"(step {spacing[uneven[0]]!r} s, median {dt!r} s); the controller "
            "model needs one sample per period"
        )
    return EMPSRecord(
        t=t,
        qm=columns["qm"],
        qg=columns["qg"],
        vir=columns["vir"],
        dt=dt,
        path=path,
        pulses=columns.get(PULSES),
        pulses_unit=pulses_unit,
    )


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def find_emps_data(
    path: str | Path | None = None, name: str = DATA_NAME
) -> Path | None:
    """The EMPS data file to use, or `None` if there is none.

    Looks at `path` (a file, or a folder holding `name`) if it is given, else
    the environment variable `FRICTIONJAX_EMPS_DATA` (same) if it is set,
    else `../shared/data/emps/` relative to the repository root. A path or
    variable that names no file means no data (it is not passed over for the
    next place), so a mistyped `--data` is reported rather than replaced, and
    setting the variable to an empty folder runs everything as on a machine
    without the record.

    Args:
        path: a file or folder, or `None`.
        name: the record's file name: `DATA_NAME` (the estimation record,
            the default) or another, such as `PULSES_DATA_NAME`. For another
            name, a file given by `path` or the variable stands for its
            folder unless it has that name, so the validation record is
            found beside the estimation record.
    """
    if path is not None:
        candidate = Path(path)
    elif os.environ.get(DATA_ENV):
        candidate = Path(os.environ[DATA_ENV])
    else:
        candidate = _repo_root().parent / "shared" / "data" / "emps"
    if name != DATA_NAME and candidate.is_file() and candidate.name != name:
        candidate = candidate.parent
    if candidate.is_dir():
        candidate = candidate / name
    return candidate if candidate.is_file() else None


def record_and_output(data: str | Path | None, out: str | Path):
    """What an EMPS script starts from: the record (`data`, else as
    `find_emps_data` finds it), its path, and the output directory, made.

    Returns:
        `(record, path, out_dir)`.

    Raises:
        ValueError: no data file, a bad record, or an unusable output
            directory; the message names which.
    """
    path = find_emps_data(data)
    if path is None and data is not None:
        raise EMPSDataError(f"--data: no {DATA_NAME} at {data}")
    if path is None:
        raise EMPSDataError(
            f"data: no EMPS data file found (give --data or {DATA_ENV})"
        )
    record = load_emps(path)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise EMPSDataError(f"--out: cannot create directory {out}: {error.strerror}")
    return record, path, out
