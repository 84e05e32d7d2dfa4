"""`fit.json`: the one writer of every fit's file and the one reader of it.

The keys every fit writes first (`params`, `stderr`, `initial`, `loss`,
`iterations`, `wall_s`, `converged`) and the rest are described in
docs/file-formats.md. `frictionjax score`, `frictionjax design --prior` and
the carriage's scoring read a fit.json through `read_fit_json`, which checks
what each of them needs.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..kinds import contact_fields
from ..observables import signal_unit
from ..profile import PROFILED_RELATIVE_STDERR
from .csv import read_json_object


def fit_json(report) -> dict:
    """The content of a fit's `fit.json` (`identification.pipeline.FitReport`).

    The solution's keys (`identification.FitSolution.to_json`), then the held
    parameters (`known`), the solver, each experiment's RMS residual, and what
    the experiments' kind adds (the carriage's closed-loop errors, model and
    hold-out)."""
    solution = report.result
    content = solution.to_json()
    contacts = contact_fields(report.spec.experiments[0].system)
    if len(contacts) > 1 and "identifiability" in content:
        content["identifiability"]["contacts"] = per_contact(content, contacts)
    content["known"] = report.known
    content["solver"] = {
        "solver": type(report.solver.solver).__name__,
        "rtol": report.solver.rtol,
        "atol": report.solver.atol,
    }
    per_experiment = {}
    by_name = {e.name: e for e in report.spec.experiments}
    for key, (_, data, model) in report.curves.items():
        rms = float(np.sqrt(np.mean(np.square(model - data))))
        name, _, column = key.partition(": ")
        experiment = by_name[name]
        column = column or experiment.measured[0]
        signal = {
            "rms_residual": rms,
            "noise_sd": experiment.noise_sd[experiment.measured.index(column)],
        }
        if column == experiment.measured[0]:
            per_experiment[name] = {
                "signal": column,
                "unit": signal_unit(experiment),
                **signal,
                "samples": int(np.size(data)),
            }
        if len(experiment.measured) > 1:
            per_experiment[name].setdefault("signals", {})[column] = signal
    content["experiments"] = per_experiment
    kind = report.spec.experiments[0].options["kind"]
    content |= kind.fit_json(report)
    return content


def per_contact(content: dict, contacts: list[str]) -> dict:
    """For a mechanism with several contacts, what the fit determined of
    each: `{contact: {parameter: {"relative_stderr", "determined"}}}`, a
    parameter determined where its relative standard error is finite, at
    most `PROFILED_RELATIVE_STDERR`, and its profile did not find it
    unidentifiable."""
    relative = content.get("relative_stderr", {})
    unidentifiable = set(content["identifiability"].get("unidentifiable", []))
    out = {}
    for contact in contacts:
        entries = {}
        for name in content["params"]:
            if not name.startswith(f"{contact}."):
                continue
            rel = relative.get(name)
            determined = (
                rel is not None
                and np.isfinite(rel)
                and rel <= PROFILED_RELATIVE_STDERR
                and name not in unidentifiable
            )
            entries[name] = {"relative_stderr": rel, "determined": bool(determined)}
        if entries:
            out[contact] = entries
    return out


@dataclass(frozen=True)
class FitFile:
    """What a fit.json holds, read and checked.

    Attributes:
        path: the file.
        params: the fitted values by name (finite numbers).
        content: the whole JSON object, for the keys a reader of its own
            needs (a flexible law's `structure`, a carriage's `model`).
        names: the names with standard errors (`relative_stderr`), in order.
        covariance: the covariance of the fit's log(params) of `names`, from
            their relative standard errors and correlations (`None` where the
            file has none).
    """

    path: Path
    params: dict
    content: dict = field(default_factory=dict)
    names: tuple = ()
    covariance: np.ndarray | None = None


def _finite(value, where: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
    ):
        raise DataError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def read_fit_json(
    path: str | Path,
    error: type[DataError] = DataError,
    covariance: bool = False,
    positive: bool = False,
) -> FitFile:
    """Read a fit.json.

    Args:
        path: the file.
        error: the `DataError` class of the messages (the carriage's own).
        covariance: also read `relative_stderr` and `correlation` (what
            `frictionjax design --prior` needs).
        positive: every value of `params` must be > 0 (a prior in log space).

    Raises:
        error: a missing or unreadable file, no `params` table, a value that
            is not a finite number, incomplete standard errors; one line
            naming the file and the key.
    """
    path = Path(path)
    content = read_json_object(path, error, "fit file")
    params = content.get("params")
    if not isinstance(params, dict) or not params:
        raise error(f"{path}: params: expected a table of parameter values")
    values = {}
    for name, value in params.items():
        try:
            values[name] = _finite(value, f"{path}: params.{name}")
        except DataError as reason:
            raise error(str(reason)) from None
        if positive and not values[name] > 0:
            raise error(f"{path}: params.{name} must be a positive number")
    if not covariance:
        return FitFile(path=path, params=values, content=content)
    for key in ("relative_stderr", "correlation"):
        if not isinstance(content.get(key), dict):
            raise error(f"{path}: {key} is missing (not a fit.json?)")
    names = tuple(content["relative_stderr"])
    try:
        rse = np.asarray([float(content["relative_stderr"][n]) for n in names])
        corr = np.asarray(
            [[float(content["correlation"][a][b]) for b in names] for a in names]
        )
    except (KeyError, TypeError, ValueError):
        raise error(f"{path}: relative_stderr/correlation are incomplete") from None
    if not np.all(np.isfinite(rse)) or not np.all(rse > 0):
        raise error(f"{path}: relative_stderr must be finite and > 0")
    return FitFile(
        path=path,
        params=values,
        content=content,
        names=names,
        covariance=corr * np.outer(rse, rse),
    )
