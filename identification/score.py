"""Scoring a fit on records: simulate the experiments of a TOML with the
parameters of a fit.json and report the relative error of every recorded
signal, without fitting, for any kind of system.

The relative error of a signal `y` is `100*||y - y_sim||/||y||` (percent,
Euclidean norms over the record's samples), the measure of the EMPS
benchmark (Janot et al. 2019) and of `frictionjax compare`'s hold-out error.
An open-loop record scores each measured signal (its position `x`, and the
velocity `v` where the CSV has it); a carriage record scores position,
velocity and force of its closed loop.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from frictionjax import SolverConfig

from .errors import DataError
from .experiment import Experiment
from .fields import UnknownField, resolve, set_values
from .formats.fit_json import FitFile
from .formats.toml import INITIAL_VALUES, ExperimentFile
from .kinds import checked, law_of, replace_friction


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
        errors: relative error of each scored signal, percent, by column.
        ok: the simulation succeeded.
        signals: the recorded and simulated signals (`Signals`).
        columns: what the kind adds to the table's row (a carriage record's
            pulses), by heading.
        notes: lines the kind adds under the table.
        extra: what the kind adds to `score.json`'s entry.
        data: the record's file.
    """

    name: str
    model: str | None
    errors: dict
    ok: bool
    signals: object
    columns: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    data: str = ""

    @property
    def curves(self) -> dict:
        """`{"t", column, column + "_sim", ...}` arrays for the figure."""
        out = {"t": self.signals.t}
        for column, values in self.signals.measured.items():
            out[column] = values
            out[f"{column}_sim"] = self.signals.simulated[column]
        return out


def law_from_fit(fit: FitFile, model: str):
    """The friction law a fit.json's `model` names, shaped as its
    `structure` (or `knots`) says: a flexible law's knots and network, the
    registry's defaults otherwise."""
    from .learned import LEARNED_MODELS, template_law

    if model in LEARNED_MODELS:
        shape = dict(fit.content.get("structure") or {})
        if fit.content.get("knots") and "knots" not in shape:
            shape["knots"] = fit.content["knots"]
        return template_law(model, shape)
    return law_of(model, INITIAL_VALUES)


def apply_fit(experiment: Experiment, values: dict, where: str):
    """`experiment`'s system with the fit's `values` (by name; a
    `name[experiment]` only for its experiment) that it has set; and the
    names it took."""
    system, used = experiment.system, set()
    paths, numbers = [], []
    for name, value in values.items():
        base, _, own = name.partition("[")
        if own and own.rstrip("]") != experiment.name:
            continue
        try:
            found = resolve(system, base)
        except UnknownField:
            continue
        except ValueError as error:
            raise DataError(f"{where}: params.{name}: {error}") from None
        if len(found) != 1:
            continue
        paths.append(found[0].path)
        numbers.append(float(value))
        used.add(name)
    if paths:
        system = checked(set_values(system, paths, numbers), where)
    return system, used


def scored_experiments(spec: ExperimentFile, fit: FitFile) -> list[Experiment]:
    """The file's experiments (with their records) as the fit.json says:
    its `model` (where it names another law than an experiment's), then its
    parameters, each kind as it reads a fit (`SystemKind.scored_system`).

    Raises:
        DataError: a parameter no experiment's system has, or a value its
            declaration refuses; the message names the file and the field.
    """
    out, used = [], set()
    for experiment in spec.experiments:
        kind = experiment.options["kind"]
        scored, took = kind.scored_system(experiment, fit)
        out.append(scored)
        used |= took
    for name in fit.params:
        if name in used:
            continue
        if name.partition("[")[0] not in INITIAL_VALUES:
            raise DataError(
                f"{fit.path}: params.{name}: not a friction parameter nor a field "
                "of the experiments' systems"
            )
        models = sorted({e.model or e.kind for e in spec.experiments})
        raise DataError(
            f"{fit.path}: params.{name}: not a parameter of the experiments' "
            f"models ({', '.join(models)})"
        )
    return out


def default_scored_system(experiment: Experiment, fit: FitFile):
    """An open-loop experiment scored with `fit`: its law replaced where the
    fit names another `model`, the fit's values set, and every recorded
    signal it can produce scored (`x`, and `v` where the record has it)."""
    system = experiment.system
    model = fit.content.get("model")
    if isinstance(model, str) and model != experiment.model:
        try:
            system = replace_friction(system, law_from_fit(fit, model))
        except (TypeError, ValueError) as error:
            raise DataError(f"{fit.path}: model: {error}") from None
    scored = experiment.with_system(system)
    system, used = apply_fit(scored, fit.params, f"{fit.path}")
    measured = tuple(experiment.measured)
    if "v" not in measured and experiment.record.has("v"):
        measured += ("v",)
    from dataclasses import replace

    noise = experiment.noise_sd + (1.0,) * (len(measured) - len(experiment.noise_sd))
    return (
        replace(
            experiment,
            system=system,
            measured=measured,
            noise_sd=noise,
            model=model if isinstance(model, str) else experiment.model,
        ),
        used,
    )


def score_experiments(
    spec: ExperimentFile, fit: FitFile, solver: SolverConfig
) -> list[ExperimentScore]:
    """Simulate every experiment of `spec` (records read) with the fit.json
    `fit` over its whole record and score each recorded signal.

    Raises:
        DataError: a bad record or fit.json (as `scored_experiments`).
    """
    from .pipeline import with_records

    spec = with_records(spec)
    experiments = scored_experiments(spec, fit)
    kind = experiments[0].options["kind"]
    problem = kind.problem(experiments, (), (), solver, fitting=False)
    by_name = {e.name: e for e in experiments}
    scores = []
    for signals in problem.signals(np.zeros((0,))):
        experiment = by_name[signals.name]
        errors = {
            column: relative_error(signals.measured[column], signals.simulated[column])
            for column in signals.measured
        }
        columns, notes, extra = kind.score_extras(experiment)
        scores.append(
            ExperimentScore(
                name=signals.name,
                model=experiment.model,
                errors=errors,
                ok=signals.ok,
                signals=signals,
                columns=columns,
                notes=notes,
                extra=extra,
                data=str(experiment.data),
            )
        )
    order = [e.name for e in spec.experiments]
    return sorted(scores, key=lambda s: order.index(s.name))


def score_table(scores: list[ExperimentScore]) -> str:
    """A Markdown table: experiment, model, what the kind adds, relative error
    per signal (%); the kind's notes below it."""
    signals = list(dict.fromkeys(s for score in scores for s in score.errors))
    extras = list(dict.fromkeys(c for score in scores for c in score.columns))
    heads = ["experiment", "model", *extras, *(f"{s} error (%)" for s in signals)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for score in scores:
        cells = [f"{score.errors[s]:.4g}" if s in score.errors else "" for s in signals]
        if not score.ok:
            cells = ["failed"] * len(signals)
        extra = [str(score.columns.get(c, "")) for c in extras]
        lines.append(
            "| " + " | ".join([score.name, str(score.model), *extra, *cells]) + " |"
        )
    notes = [n for score in scores for n in score.notes]
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(dict.fromkeys(notes)) + "\n"
    return text


def score_json(scores: list[ExperimentScore], fit_path) -> dict:
    """What `score.json` holds."""
    return {
        "params_from": str(fit_path),
        "experiments": {
            s.name: {
                "model": s.model,
                "data": s.data,
                **s.extra,
                "ok": bool(s.ok and all(math.isfinite(v) for v in s.errors.values())),
                "relative_error_percent": {
                    k: (v if math.isfinite(v) else None) for k, v in s.errors.items()
                },
            }
            for s in scores
        },
    }
