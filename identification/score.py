"""Scoring a fit on records: simulate the experiments of a TOML with the
parameters of a fit.json and report the relative error of every recorded
signal, without fitting.

The relative error of a signal `y` (the recorded position `x`, and the
velocity `v` where the CSV has a `v` column) is `100*||y - y_sim||/||y||`
(percent, Euclidean norms over the record's samples), the measure of the EMPS
benchmark (Janot et al. 2019) and of `frictionjax compare`'s hold-out error.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import diffrax
import equinox as eqx
import numpy as np

from frictionjax import SolverConfig

from .experiments import INITIAL_VALUES, ExperimentFile, read_record
from .model import ExperimentBatch, batch_axis, make_batches, solve_states
from .records import DataError, has_column, read_columns, read_json_object


def read_fit_params(path: str | Path) -> dict[str, float]:
    """The `"params"` table of a fit.json (`frictionjax fit`, `compare` or
    `identification.learned`), by parameter name.

    Raises:
        DataError: a missing or unreadable file, no `params` table, an unknown
            parameter name or a value that is not a finite number; the
            message names the file and the field.
    """
    path = Path(path)
    params = read_json_object(path, what="fit file").get("params")
    if not isinstance(params, dict) or not params:
        raise DataError(f"{path}: params: expected a table of parameter values")
    out = {}
    for name, value in params.items():
        if name not in INITIAL_VALUES:
            raise DataError(f"{path}: params.{name}: not a friction parameter")
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise DataError(
                f"{path}: params.{name}: must be a finite number, got {value!r}"
            )
        out[name] = float(value)
    return out


@eqx.filter_jit
def simulated_states(batch: ExperimentBatch, solver: SolverConfig):
    """Positions (m) and velocities (m/s) of every experiment of `batch` at
    its sample times, and whether each solve succeeded."""

    def one(system, ts):
        ys, ok = solve_states(
            system,
            system.initial_state(),
            0.0,
            ts[-1],
            ts,
            solver,
            diffrax.RecursiveCheckpointAdjoint(),
        )
        return ys[:, 0], ys[:, 1], ok

    return eqx.filter_vmap(one, in_axes=(batch_axis, 0))(batch.systems, batch.ts)


def relative_error(measured, simulated) -> float:
    """`100*||y - y_sim||/||y||`, percent (NaN where the simulation is)."""
    measured, simulated = np.asarray(measured), np.asarray(simulated)
    return float(
        100.0 * np.linalg.norm(measured - simulated) / np.linalg.norm(measured)
    )


@dataclass
class ExperimentScore:
    """One experiment's score.

    Attributes:
        name: the experiment.
        model: its friction law.
        errors: relative error of each scored signal, percent, by column
            (`x`, and `v` where the record has it).
        ok: the simulation succeeded.
        curves: `{"t", "x", "x_sim", ...}` arrays for the figure.
    """

    name: str
    model: str
    errors: dict
    ok: bool
    curves: dict


def score_experiments(
    spec: ExperimentFile, params: dict, solver: SolverConfig
) -> list[ExperimentScore]:
    """Simulate every experiment of `spec` with the friction parameters
    `params` (by name; the file's `[initial]` values for the others) over its
    whole record and score each recorded signal.

    Raises:
        DataError: a bad record (as `read_record`).
    """
    values = dict(spec.initial)
    values.update(params)
    records = [read_record(e.data) for e in spec.experiments]
    velocities = {}
    for experiment in spec.experiments:
        if has_column(experiment.data, "v"):
            columns = read_columns(experiment.data, ("t", "v"), 1)
            velocities[experiment.name] = columns["v"]
    by_name = {e.name: (e, r) for e, r in zip(spec.experiments, records)}
    scores = {}
    for batch in make_batches(spec.experiments, records, values):
        x, v, ok = simulated_states(batch, solver)
        for i, name in enumerate(batch.names):
            experiment, record = by_name[name]
            good = bool(ok[i])
            x_sim = np.asarray(x[i]) if good else np.full_like(record.x, np.nan)
            curves = {"t": record.t, "x": record.x, "x_sim": x_sim}
            errors = {"x": relative_error(record.x, x_sim)}
            if name in velocities:
                v_sim = np.asarray(v[i]) if good else np.full_like(record.x, np.nan)
                curves |= {"v": velocities[name], "v_sim": v_sim}
                errors["v"] = relative_error(velocities[name], v_sim)
            scores[name] = ExperimentScore(name, experiment.model, errors, good, curves)
    return [scores[e.name] for e in spec.experiments]


def score_table(scores: list[ExperimentScore]) -> str:
    """A Markdown table: experiment, model, relative error per signal (%)."""
    signals = sorted({s for score in scores for s in score.errors})
    lines = [
        "| experiment | model | "
        + " | ".join(f"{s} error (%)" for s in signals)
        + " |",
        "|---|---|" + "---|" * len(signals),
    ]
    for score in scores:
        cells = [f"{score.errors[s]:.4g}" if s in score.errors else "" for s in signals]
        if not score.ok:
            cells = ["failed"] * len(signals)
        lines.append(f"| {score.name} | {score.model} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def score_json(scores: list[ExperimentScore], fit_path: Path) -> dict:
    """What `score.json` holds."""
    return {
        "params_from": str(fit_path),
        "experiments": {
            s.name: {
                "model": s.model,
                "ok": s.ok,
                "relative_error_percent": {
                    k: (v if np.isfinite(v) else None) for k, v in s.errors.items()
                },
            }
            for s in scores
        },
    }


def score_figure(scores: list[ExperimentScore], title: str | None = None):
    """Measured and simulated position of every experiment (top row) and
    their difference (bottom row), one column per experiment."""
    import matplotlib.pyplot as plt

    columns = len(scores)
    figure, axes = plt.subplots(
        2, columns, figsize=(4.2 * columns, 5.5), squeeze=False, sharex="col"
    )
    for j, score in enumerate(scores):
        c = score.curves
        top, bottom = axes[0, j], axes[1, j]
        top.plot(c["t"], 1e3 * c["x"], ".", ms=2, label="recorded")
        top.plot(c["t"], 1e3 * c["x_sim"], "-", lw=1.2, label="simulated")
        top.set_title(f"{score.name} ({score.model}): {score.errors['x']:.3g} %")
        top.set_ylabel("x (mm)")
        bottom.plot(c["t"], 1e6 * (c["x"] - c["x_sim"]), lw=0.8)
        bottom.set_ylabel("x - x_sim (um)")
        bottom.set_xlabel("t (s)")
        top.legend(fontsize=8)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return figure


def check_scorable(spec: ExperimentFile, params: dict, fit_path: Path) -> None:
    """Raise `DataError` where `params` names a parameter that no experiment's
    friction law has (a fit.json of another model)."""
    from .experiments import MODEL_PARAMETERS

    used = {n for e in spec.experiments for n in MODEL_PARAMETERS[e.model]}
    for name in params:
        if name not in used:
            models = sorted({e.model for e in spec.experiments})
            raise DataError(
                f"{fit_path}: params.{name}: not a parameter of the experiments' "
                f"models ({', '.join(models)})"
            )
