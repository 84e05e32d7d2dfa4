"""A carriage fit.json read back into a closed loop, for `frictionjax score`
on `system = "carriage"` files (the scoring itself is the general one,
`identification.score`).

The loop takes the fit's model (any carriage model of
`identification.emps.fit`, or a flexible law of the learned fits, shaped by
its `structure`), its parameters and held values, its delay and integrator;
the rig constants (`gtau`, `kp`, `kv`, `vmax`) are the scored record's, from
its TOML. A record with a `pulses_N` column (a known input added to the
controller's output after its saturation, already in its `vir`) has the
pulses added to the simulated output, so to the motor force and the
simulated voltage alike; the column is read in volts unless the
experiment's `[experiment.controller] pulses_unit = "N"` says newtons
(docs/experiments.md).
"""

from dataclasses import replace

from frictionjax.models import parameter_values, replace_parameters

from ..formats.fit_json import FitFile
from ..learned import LEARNED_MODELS, template_law
from .closed_loop import (
    EMPS_CONSTANTS,
    MODEL_PARAMETERS,
    build_friction,
    carriage_loop,
    default_integrator,
    default_substeps,
)
from .data import EMPSDataError, EMPSRecord
from .fit import fittable

#: Rig constants: the scored record's (its TOML's), not the fit's.
RIG = ("gtau", "kp", "kv", "vmax")

#: Carriage values every model takes besides its law's.
CARRIAGE = ("M", "offset", "latency", "n")

#: A flexible law's knot speeds where its fit.json gives none, m/s: the EMPS
#: fits' (`identification.emps.learned.CARRIAGE_KNOTS`).
DEFAULT_KNOTS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.045, 0.065, 0.09, 0.13, 0.2)


def scored_loop(experiment, fit: FitFile):
    """The carriage `experiment` (its record and rig) with the loop of the
    fit.json `fit`.

    Raises:
        EMPSDataError: an unknown model, a parameter the model has not, no
            mass, a bad delay, substeps or integrator; one line naming the
            file and the field.
    """
    path, content = fit.path, fit.content
    model = content.get("model", experiment.model)
    if model not in MODEL_PARAMETERS and model not in LEARNED_MODELS:
        raise EMPSDataError(
            f"{path}: model: the carriage knows "
            f"{sorted(MODEL_PARAMETERS) + list(LEARNED_MODELS)}, got {model!r}"
        )
    shape = content.get("structure") or {}
    if not isinstance(shape, dict):
        raise EMPSDataError(f"{path}: structure: expected a table")
    template = None
    if model in LEARNED_MODELS:
        shape = {"knots": DEFAULT_KNOTS, **shape}
        try:
            template = template_law(model, shape)
        except (TypeError, ValueError) as error:
            raise EMPSDataError(f"{path}: structure: {error}") from None
        allowed = set(parameter_values(template)) | set(CARRIAGE)
    else:
        allowed = set(fittable(model)) | set(CARRIAGE)
    for name in fit.params:
        if name not in allowed:
            raise EMPSDataError(
                f"{path}: params.{name}: not a parameter of model {model!r}"
            )
    if "M" not in fit.params:
        raise EMPSDataError(f"{path}: params.M: the carriage mass is missing")
    known = content.get("known") or {}
    if not isinstance(known, dict):
        raise EMPSDataError(f"{path}: known: expected a table")
    held = {}
    for name, value in known.items():
        if name in RIG:
            continue
        if name not in allowed:
            raise EMPSDataError(f"{path}: known.{name}: not a parameter of {model!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise EMPSDataError(f"{path}: known.{name}: must be a finite number")
        held[name] = float(value)
    delay = content.get("delay_samples", experiment.options.get("delay", 0))
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise EMPSDataError(f"{path}: delay_samples: an integer >= 0, got {delay!r}")
    loop = experiment.system
    rig = {
        "gtau": float(loop.carriage.gain),
        "kp": float(loop.controller.kp),
        "kv": float(loop.controller.kv),
        "vmax": float(loop.controller.vmax),
    }
    values = {**EMPS_CONSTANTS, **held, **fit.params, **rig}
    if template is None:
        law = build_friction(model, values)
        substeps = default_substeps(model)
        integrator = default_integrator(model)
    else:
        names = [n for n in parameter_values(template) if n in values]
        law = replace_parameters(template, names, [values[n] for n in names])
        substeps = content.get("substeps", 8)
        integrator = content.get("integrator", "rk4")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise EMPSDataError(f"{path}: substeps: an integer >= 1, got {substeps!r}")
    if integrator not in ("rk4", "rodas5p"):
        raise EMPSDataError(
            f"{path}: integrator: 'rk4' or 'rodas5p', got {integrator!r}"
        )
    scored = carriage_loop(
        law, values, delay, experiment.record.dt, substeps, integrator
    )
    return replace(experiment, system=scored, model=model)


def fit_json_loop(path, record: EMPSRecord, rig: dict | None = None):
    """The closed loop the carriage fit.json at `path` describes (its model,
    parameters, delay and integrator) with the rig constants `rig` (`gtau`,
    `kp`, `kv`, `vmax`; `EMPS_CONSTANTS` by default), sampled as `record`.

    Raises:
        EMPSDataError: a bad fit.json (as `scored_loop`).
    """
    from ..formats.fit_json import read_fit_json
    from .fit import carriage_experiment

    # a placeholder carriage holding the record and the rig: scored_loop
    # replaces its model and every parameter by the file's
    placeholder = {"M": 1.0, "Fv": 0.0, "Fc": 1.0, "offset": 0.0}
    values = {**EMPS_CONSTANTS, **placeholder, **(rig or {})}
    template = carriage_experiment(record, "coulomb_viscous", values, 0)
    fit = read_fit_json(path, EMPSDataError)
    return scored_loop(template, fit).system


def pulse_reading(record: EMPSRecord) -> str:
    """`"no"`, or `"yes (V)"` / `"yes (N)"`: whether `record` has pulses and
    the unit they were read in."""
    return "no" if record.pulses is None else f"yes ({record.pulses_unit})"


def pulse_note(record: EMPSRecord) -> str | None:
    """The line a score says under its table about the record's pulses."""
    if record.pulses is None:
        return None
    how = (
        "(added to the controller's saturated output as it is; the motor force "
        "gains gtau times it)."
        if record.pulses_unit == "V"
        else "(a motor force: pulses/gtau added to the controller's saturated output)."
    )
    return f"The record's `pulses_N` column was read in {record.pulses_unit} {how}"
