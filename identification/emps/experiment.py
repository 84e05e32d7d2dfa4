"""`system = "carriage"` experiments of an `EXPERIMENTS.toml`, and running them.

    [[experiment]]
    name = "emps"
    system = "carriage"
    model = "coulomb_viscous"      # or any carriage model (MODEL_PARAMETERS)
    data = "DATA_EMPS.csv"         # columns t,qm,qg,vir; relative to the TOML
    loss = "input"                 # optional: "input", "output" or "both"
    holdout = 0.3333               # optional: also fit without the last third
    [experiment.controller]        # the EMPS loop of the data README
    kp = 160.18
    kv = 243.45
    gtau = 35.15065188
    vmax = 10
    delay = 0                      # optional, whole samples (default 0)
    latency = 2.5e-4               # optional, s; fixed if given, else fitted
    pulses_unit = "V"              # optional: the pulses_N column's unit, "V" or "N"
    [experiment.known]             # optional: n (Coulomb sigmoid sharpness)
    [initial]                      # optional starting values (default IDIM-LS)
    [fit]
    params = ["M", "Fv", "Fc", "offset"]   # optional subset to fit

A missing data file falls back to `FRICTIONJAX_EMPS_DATA` (see
`identification.emps.data.find_emps_data`).
"""

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .closed_loop import EMPS_CONSTANTS, MODEL_PARAMETERS
from .data import (
    DATA_ENV,
    PULSE_UNITS,
    EMPSDataError,
    EMPSRecord,
    find_emps_data,
    load_emps,
)
from .fit import LOSSES, FitResult, fit_closed_loop, fittable, holdout_split

EXPERIMENT_KEYS = {
    "name",
    "system",
    "model",
    "data",
    "loss",
    "holdout",
    "controller",
    "known",
}
CONTROLLER_KEYS = {"kp", "kv", "gtau", "vmax", "delay", "latency", "pulses_unit"}
KNOWN_KEYS = {"n", "offset", "gtau", "kp", "kv", "vmax"}


@dataclass(frozen=True)
class CarriageExperiment:
    """One carriage experiment as the TOML describes it.

    Attributes:
        name: label.
        model: carriage model name.
        data: the record's path (resolved).
        loss: "input", "output" or "both".
        holdout: fraction of the record held out at its end (0 for none).
        known: constants and fixed parameters (gtau, kp, kv, vmax, n, ...).
        delay: controller delay, whole samples.
        params: names to fit.
        initial: starting values given by the file.
        path: the TOML file.
        pulses_unit: the unit of the record's `pulses_N` column, `"V"`
            (default) or `"N"` (`identification.emps.data.PULSE_UNITS`).
    """

    name: str
    model: str
    data: Path
    loss: str
    holdout: float
    known: dict
    delay: int
    params: tuple
    initial: dict = field(default_factory=dict)
    path: Path | None = None
    pulses_unit: str = "V"

    def load_record(self) -> EMPSRecord:
        """The experiment's record, its pulses read in `pulses_unit`."""
        return load_emps(self.data, self.pulses_unit)


def is_carriage_file(path: str | Path) -> bool:
    """True where the TOML's experiments are `system = "carriage"` ones."""
    try:
        with open(path, "rb") as handle:
            raw = tomllib.load(handle)
    except (OSError, tomllib.TOMLDecodeError):
        return False
    experiments = raw.get("experiment")
    return (
        isinstance(experiments, list)
        and bool(experiments)
        and all(
            isinstance(e, dict) and e.get("system") == "carriage" for e in experiments
        )
    )


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EMPSDataError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise EMPSDataError(f"{where}: must be finite, got {value!r}")
    return float(value)


def load_carriage_experiment(path: str | Path) -> CarriageExperiment:
    """Read the single carriage experiment of an `EXPERIMENTS.toml`.

    Raises:
        EMPSDataError: unreadable TOML, unknown key, model or loss, a bad
            number, a missing data file; the message names file and field.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            raw = tomllib.load(handle)
    except FileNotFoundError:
        raise EMPSDataError(f"{path}: file not found")
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise EMPSDataError(f"{path}: cannot read TOML: {error}")
    experiments = raw.get("experiment")
    if not isinstance(experiments, list) or len(experiments) != 1:
        raise EMPSDataError(
            f"{path}: experiment: a carriage file holds exactly one [[experiment]]"
        )
    entry = experiments[0]
    where = f"{path}: experiment"
    unknown = set(entry) - EXPERIMENT_KEYS
    if unknown:
        raise EMPSDataError(
            f"{where}: unknown key {sorted(unknown)[0]!r} (allowed: "
            f"{sorted(EXPERIMENT_KEYS)})"
        )
    if entry.get("system") != "carriage":
        raise EMPSDataError(f"{where}.system: expected 'carriage'")
    model = entry.get("model", "coulomb_viscous")
    if model not in MODEL_PARAMETERS:
        raise EMPSDataError(
            f"{where}.model: the carriage knows {sorted(MODEL_PARAMETERS)}, "
            f"got {model!r}"
        )
    loss = entry.get("loss", "input")
    if loss not in LOSSES:
        raise EMPSDataError(f"{where}.loss: expected one of {LOSSES}, got {loss!r}")
    holdout = _number(entry.get("holdout", 0.0), f"{where}.holdout")
    if not 0 <= holdout < 1:
        raise EMPSDataError(f"{where}.holdout: must be in [0, 1), got {holdout}")
    if "data" not in entry or not isinstance(entry["data"], str):
        raise EMPSDataError(f"{where}.data: a CSV path (columns t,qm,qg,vir) is needed")
    data = (path.parent / entry["data"]).resolve()
    if not data.is_file():
        fallback = find_emps_data(name=data.name)
        if fallback is None:
            raise EMPSDataError(
                f"{where}.data: {data} not found (set {DATA_ENV} to the EMPS "
                "data file, see identification/examples/emps/README.md)"
            )
        data = fallback
    known = dict(EMPS_CONSTANTS)
    delay = 0
    latency = None
    pulses_unit = "V"
    controller = entry.get("controller", {})
    if not isinstance(controller, dict):
        raise EMPSDataError(f"{where}.controller: expected a table")
    for key, value in controller.items():
        if key not in CONTROLLER_KEYS:
            raise EMPSDataError(
                f"{where}.controller: unknown key {key!r} (allowed: "
                f"{sorted(CONTROLLER_KEYS)})"
            )
        if key == "delay":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise EMPSDataError(
                    f"{where}.controller.delay: an integer >= 0, got {value!r}"
                )
            delay = value
        elif key == "latency":
            latency = _number(value, f"{where}.controller.latency")
        elif key == "pulses_unit":
            if value not in PULSE_UNITS:
                raise EMPSDataError(
                    f"{where}.controller.pulses_unit: expected one of "
                    f"{list(PULSE_UNITS)}, got {value!r}"
                )
            pulses_unit = value
        else:
            known[key] = _number(value, f"{where}.controller.{key}")
            if known[key] <= 0:
                raise EMPSDataError(f"{where}.controller.{key}: must be > 0")
    for key, value in entry.get("known", {}).items():
        if key not in KNOWN_KEYS:
            raise EMPSDataError(
                f"{where}.known: unknown key {key!r} (allowed: {sorted(KNOWN_KEYS)})"
            )
        known[key] = _number(value, f"{where}.known.{key}")
    allowed = fittable(model)
    fit_table = raw.get("fit", {})
    if "params" in fit_table:
        params = fit_table["params"]
        if isinstance(params, str):
            params = [p.strip() for p in params.split(",") if p.strip()]
        params = tuple(params)
    else:
        params = MODEL_PARAMETERS[model]
        params += ("n",) if "n" in allowed else ()
        params += ("latency",) if latency is None else ()
    for name in params:
        if name not in allowed:
            raise EMPSDataError(
                f"{path}: fit.params: {name!r} cannot be fitted for model {model!r} "
                f"(choose from {list(allowed)})"
            )
    if latency is not None:
        known["latency"] = latency
        if not 0 <= latency <= 0.1:
            raise EMPSDataError(f"{where}.controller.latency: must be in [0, dt]")
    initial = {}
    for key, value in raw.get("initial", {}).items():
        if key not in allowed:
            raise EMPSDataError(
                f"{path}: initial: {key!r} is not a parameter of model {model!r}"
            )
        initial[key] = _number(value, f"{path}: initial.{key}")
    return CarriageExperiment(
        name=str(entry.get("name", "emps")),
        model=model,
        data=data,
        loss=loss,
        holdout=holdout,
        known=known,
        delay=delay,
        params=params,
        initial=initial,
        path=path,
        pulses_unit=pulses_unit,
    )


@dataclass
class CarriageRun:
    """A finished carriage experiment: the full fit and the hold-out one."""

    experiment: CarriageExperiment
    fit: FitResult
    holdout: FitResult | None
    holdout_errors: dict | None
    holdout_row: int | None

    def to_json(self) -> dict:
        """`fit.json`: the keys every fit writes (docs/file-formats.md), then the
        errors and the hold-out."""
        content = self.fit.to_json()
        content["experiment"] = self.experiment.name
        content["data"] = str(self.experiment.data)
        content["delay_samples"] = self.experiment.delay
        content["loss_kind"] = self.experiment.loss
        if self.holdout is not None:
            content["holdout"] = {
                "first_row": self.holdout_row,
                "fraction": self.experiment.holdout,
                "params": {n: self.holdout.params[n] for n in self.holdout.fitted},
                "errors_percent_fit_part": self.holdout.errors,
                "errors_percent_held_out": self.holdout_errors,
                "wall_s": self.holdout.wall_s,
            }
        return content


def run_carriage_experiment(
    experiment: CarriageExperiment, max_iterations: int = 40, params=None
) -> CarriageRun:
    """Fit the experiment on its whole record and, if asked, without its end."""
    from .closed_loop import simulate_record, simulation_errors

    record = experiment.load_record()
    names = experiment.params if params is None else tuple(params)
    options = dict(
        model=experiment.model,
        initial=experiment.initial,
        known=experiment.known,
        names=names,
        loss=experiment.loss,
        delay=experiment.delay,
        max_iterations=max_iterations,
    )
    result = fit_closed_loop(record, **options)
    holdout = holdout_errors = row = None
    if experiment.holdout > 0:
        row = holdout_split(record, 1.0 - experiment.holdout)
        holdout = fit_closed_loop(record.window(0, row), **options)
        simulated = simulate_record(
            experiment.model, holdout.params, record, experiment.delay
        )
        held = record.window(row, len(record))
        holdout_errors = simulation_errors(
            held,
            simulated.position[row:],
            simulated.voltage[row:],
            holdout.params["gtau"],
        )
    return CarriageRun(experiment, result, holdout, holdout_errors, row)
