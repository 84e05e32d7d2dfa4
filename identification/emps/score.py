"""Scoring a carriage fit on a record: `frictionjax score` for `system =
"carriage"` files.

The record's closed loop is simulated with the parameters of a fit.json (any
carriage model of `identification.emps.fit`, or a flexible law of
`identification.emps.learned`), without fitting, and scored by the relative
errors `100*||y - y_sim||/||y||` of position, velocity and force
(`simulation_errors`). A record with a `pulses_N` column (a known input added
to the controller's output after its saturation, already in its `vir`) has
the pulses added to the simulated output, so to the motor force and the
simulated voltage alike; the column is read in volts unless the experiment's
`[experiment.controller] pulses_unit = "N"` says newtons (docs/experiments.md).
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from frictionjax import SampledRecord
from frictionjax.models import parameter_values, replace_parameters

from ..records import read_json_object
from .closed_loop import (
    EMPS_CONSTANTS,
    MODEL_PARAMETERS,
    LoopStart,
    simulate_law,
    simulate_record,
    simulation_errors,
)
from .data import EMPSDataError, EMPSRecord
from .experiment import CarriageExperiment
from .fit import fittable
from .learned import LEARNED_MODELS, template_law

#: Rig constants: the scored record's (its TOML's), not the fit's.
RIG = ("gtau", "kp", "kv", "vmax")

#: Carriage values every model takes besides its law's.
CARRIAGE = ("M", "offset", "latency", "n")


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EMPSDataError(f"{where}: must be a finite number, got {value!r}")
    if not math.isfinite(value):
        raise EMPSDataError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class CarriageFit:
    """What a fit.json says about a carriage model.

    Attributes:
        model: the friction law's registry name.
        params: the fitted values by name, SI.
        known: the fit's other values (the rig constants left out).
        structure: a flexible law's shape (`identification.emps.learned.structure`).
        delay: controller delay, samples.
        substeps: integrator steps per period of a flexible law.
        integrator: its integrator.
    """

    model: str
    params: dict
    known: dict
    structure: dict
    delay: int
    substeps: int = 8
    integrator: str = "rk4"


def read_carriage_fit(path: str | Path, experiment: CarriageExperiment) -> CarriageFit:
    """Read a carriage fit.json; its `model` (the experiment's if absent).

    Raises:
        EMPSDataError: a missing or unreadable file, no `params` table, an
            unknown model or parameter, a value that is not a finite number;
            the message names the file and the field.
    """
    path = Path(path)
    content = read_json_object(path, EMPSDataError, "fit file")
    model = content.get("model", experiment.model)
    if model not in MODEL_PARAMETERS and model not in LEARNED_MODELS:
        raise EMPSDataError(
            f"{path}: model: the carriage knows "
            f"{sorted(MODEL_PARAMETERS) + list(LEARNED_MODELS)}, got {model!r}"
        )
    shape = content.get("structure") or {}
    if not isinstance(shape, dict):
        raise EMPSDataError(f"{path}: structure: expected a table")
    if model in LEARNED_MODELS:
        try:
            allowed = set(parameter_values(template_law(model, shape))) | set(CARRIAGE)
        except (TypeError, ValueError) as error:
            raise EMPSDataError(f"{path}: structure: {error}") from None
    else:
        allowed = set(fittable(model)) | set(CARRIAGE)
    params = content.get("params")
    if not isinstance(params, dict) or not params:
        raise EMPSDataError(f"{path}: params: expected a table of parameter values")
    values = {}
    for name, value in params.items():
        if name not in allowed:
            raise EMPSDataError(
                f"{path}: params.{name}: not a parameter of model {model!r}"
            )
        values[name] = _number(value, f"{path}: params.{name}")
    if "M" not in values:
        raise EMPSDataError(f"{path}: params.M: the carriage mass is missing")
    known = {}
    raw_known = content.get("known") or {}
    if not isinstance(raw_known, dict):
        raise EMPSDataError(f"{path}: known: expected a table")
    for name, value in raw_known.items():
        if name in RIG:
            continue
        if name not in allowed:
            raise EMPSDataError(f"{path}: known.{name}: not a parameter of {model!r}")
        known[name] = _number(value, f"{path}: known.{name}")
    delay = content.get("delay_samples", experiment.delay)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise EMPSDataError(f"{path}: delay_samples: an integer >= 0, got {delay!r}")
    substeps = content.get("substeps", 8)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise EMPSDataError(f"{path}: substeps: an integer >= 1, got {substeps!r}")
    integrator = content.get("integrator", "rk4")
    if integrator not in ("rk4", "rodas5p"):
        raise EMPSDataError(
            f"{path}: integrator: 'rk4' or 'rodas5p', got {integrator!r}"
        )
    return CarriageFit(model, values, known, shape, delay, substeps, integrator)


def simulate_fit(fit: CarriageFit, record: EMPSRecord, rig: dict) -> SampledRecord:
    """The closed loop over `record` with `fit`'s parameters and the rig
    constants `rig` (gtau, kp, kv, vmax; `EMPS_CONSTANTS` for missing ones);
    the record's pulses included."""
    values = {**EMPS_CONSTANTS, **fit.known, **fit.params}
    values |= {k: rig[k] for k in RIG if k in rig}
    if fit.model not in LEARNED_MODELS:
        return simulate_record(fit.model, values, record, fit.delay)
    template = template_law(fit.model, fit.structure)
    names = [n for n in parameter_values(template) if n in values]
    law = replace_parameters(template, names, [values[n] for n in names])
    return simulate_law(
        law,
        values,
        LoopStart.from_record(record, values, fit.delay),
        fit.delay,
        fit.substeps,
        fit.integrator,
    )


@dataclass
class CarriageScore:
    """One scored carriage record: the relative errors (percent) of
    position, velocity and force, the simulation and what was simulated."""

    name: str
    model: str
    errors: dict
    record: EMPSRecord
    simulated: SampledRecord
    gain: float


def score_carriage(
    experiment: CarriageExperiment, fit_path: str | Path
) -> CarriageScore:
    """Simulate `experiment`'s record with the fit.json at `fit_path`.

    Raises:
        EMPSDataError: a bad record or fit file (the message names the field).
    """
    fit = read_carriage_fit(fit_path, experiment)
    record = experiment.load_record()
    rig = {k: experiment.known[k] for k in RIG if k in experiment.known}
    simulated = simulate_fit(fit, record, rig)
    gain = float(rig.get("gtau", EMPS_CONSTANTS["gtau"]))
    errors = simulation_errors(record, simulated.position, simulated.voltage, gain)
    return CarriageScore(experiment.name, fit.model, errors, record, simulated, gain)


def carriage_score_table(score: CarriageScore) -> str:
    """Markdown: experiment, model, position, velocity, force error (%)."""
    e = score.errors
    table = (
        "| experiment | model | pulses | position error (%) | velocity error (%) "
        "| force error (%) |\n|---|---|---|---|---|---|\n"
        f"| {score.name} | {score.model} | {pulse_reading(score.record)} | "
        f"{e['position']:.4g} | {e['velocity']:.4g} | {e['force']:.4g} |\n"
    )
    if score.record.pulses is not None:
        table += (
            f"\nThe record's `pulses_N` column was read in "
            f"{score.record.pulses_unit} "
            + (
                "(added to the controller's saturated output as it is; the "
                "motor force gains gtau times it)."
                if score.record.pulses_unit == "V"
                else "(a motor force: pulses/gtau added to the controller's "
                "saturated output)."
            )
            + "\n"
        )
    return table


def pulse_reading(record: EMPSRecord) -> str:
    """`"no"`, or `"yes (V)"` / `"yes (N)"`: whether `record` has pulses and
    the unit they were read in."""
    return "no" if record.pulses is None else f"yes ({record.pulses_unit})"


def carriage_score_json(score: CarriageScore, fit_path: Path) -> dict:
    """What `score.json` holds for a carriage record."""
    return {
        "params_from": str(fit_path),
        "experiments": {
            score.name: {
                "model": score.model,
                "data": str(score.record.path),
                "pulses": score.record.pulses is not None,
                "pulses_unit": (
                    None if score.record.pulses is None else score.record.pulses_unit
                ),
                "ok": bool(all(np.isfinite(v) for v in score.errors.values())),
                "relative_error_percent": {
                    k: (v if np.isfinite(v) else None) for k, v in score.errors.items()
                },
            }
        },
    }
