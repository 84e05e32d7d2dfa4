"""`system = "carriage"` experiments: the EMPS carriage under its loop, one
kind of system of the general engine (`identification.kinds`).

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
    [experiment.known]             # optional: n (Coulomb sigmoid sharpness), ...
    [initial]                      # optional starting values (default IDIM-LS)
    [fit]
    params = ["M", "Fv", "Fc", "offset"]   # optional subset to fit

A missing data file falls back to `FRICTIONJAX_EMPS_DATA` (see
`identification.emps.data.find_emps_data`). The start is the inverse-model
estimate (`initial_guess`, IDIM-LS) of the record, which plays the part for
the closed loop that the continuation and multiple shooting play for
open-loop stick-slip records.
"""

from pathlib import Path

import numpy as np

from frictionjax import Carriage

from ..kinds import SystemKind, number, with_values
from ..problems.closed_loop import LOSSES, closed_loop_problem
from .closed_loop import EMPS_CONSTANTS, MODEL_PARAMETERS
from .data import (
    DATA_ENV,
    PULSE_UNITS,
    EMPSDataError,
    find_emps_data,
    load_emps,
)
from .fit import (
    carriage_experiment,
    carriage_fitter,
    closed_loop_errors,
    fittable,
    holdout_split,
    initial_guess,
)

#: The rig constants of the loop, by the carriage's names.
RIG_NAMES = ("gtau", "kp", "kv", "vmax")

#: Keys of the `[experiment.controller]` table.
CONTROLLER_KEYS = {"kp", "kv", "gtau", "vmax", "delay", "latency", "pulses_unit"}


class CarriageKind(SystemKind):
    """The EMPS carriage in closed loop (module docstring)."""

    name = "carriage"
    keys = frozenset({"loss", "holdout", "controller"})
    default_model = "coulomb_viscous"
    family = "closed loop"
    main_signal = "force"
    error = EMPSDataError
    params_label = "fit.params"

    def check_params(self, experiments, names, where):
        # a latency the file does not fix is the loop's to fit
        super().check_params(experiments, [n for n in names if n != "latency"], where)

    def models(self) -> tuple[str, ...]:
        return tuple(MODEL_PARAMETERS)

    def build(self, raw, where, friction, folder: Path):
        del friction  # built from the record's inverse-model start below
        model = raw.get("model", self.default_model)
        for key in ("noise_sd", "measured", "duration", "sample_interval"):
            if key in raw:
                raise EMPSDataError(
                    f"{where}: {key} is not for carriage experiments (the fit is "
                    "input error on the recorded controller output)"
                )
        loss = raw.get("loss", "input")
        if loss not in LOSSES:
            raise EMPSDataError(f"{where}.loss: expected one of {LOSSES}, got {loss!r}")
        holdout = number(raw.get("holdout", 0.0), f"{where}", "holdout")
        if not 0 <= holdout < 1:
            raise EMPSDataError(f"{where}.holdout: must be in [0, 1), got {holdout}")
        if "data" not in raw or not isinstance(raw["data"], str):
            raise EMPSDataError(
                f"{where}.data: a CSV path (columns t,qm,qg,vir) is needed"
            )
        data = (folder / raw["data"]).resolve()
        if not data.is_file():
            fallback = find_emps_data(name=data.name)
            if fallback is None:
                raise EMPSDataError(
                    f"{where}.data: {data} not found (set {DATA_ENV} to the EMPS "
                    "data file, see identification/examples/emps/README.md)"
                )
            data = fallback
        values = dict(EMPS_CONSTANTS)
        delay, latency, pulses_unit = 0, None, "V"
        controller = raw.get("controller", {})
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
                latency = number(value, f"{where}.controller", "latency")
            elif key == "pulses_unit":
                if value not in PULSE_UNITS:
                    raise EMPSDataError(
                        f"{where}.controller.pulses_unit: expected one of "
                        f"{list(PULSE_UNITS)}, got {value!r}"
                    )
                pulses_unit = value
            else:
                values[key] = number(value, f"{where}.controller", key)
                if values[key] <= 0:
                    raise EMPSDataError(f"{where}.controller.{key}: must be > 0")
        record = load_emps(data, pulses_unit)
        if latency is not None:
            if not 0 <= latency <= record.dt:
                raise EMPSDataError(f"{where}.controller.latency: must be in [0, dt]")
            values["latency"] = latency
        # the carriage's class default mass until the inverse-model start
        # (`started`) replaces it
        values.setdefault("M", float(Carriage().mass))
        experiment = carriage_experiment(record, model, values, delay)
        options = {
            "loss": loss,
            "holdout": holdout,
            "delay": delay,
            "pulses_unit": pulses_unit,
            "record": record,
            "latency_fixed": latency is not None,
        }
        return experiment.system, options

    def prepared(self, experiment, raw, where):
        from dataclasses import replace

        return replace(
            experiment,
            record=experiment.options["record"],
            data=experiment.options["record"].path,
            measured=("vir",),
            noise_sd=(1.0,),
            noise_sd_given=False,
        )

    def read_record(self, experiment):
        return experiment.options["record"]

    def started(self, experiment):
        """The loop at the record's inverse-model estimate (`initial_guess`)
        where neither `[initial]` nor `[experiment.known]` gives a value:
        the fit's start, computed when a fit needs it."""
        loop = experiment.system
        given = set(experiment.options.get("given", ()))
        try:
            guess = initial_guess(
                experiment.record, experiment.model, float(loop.carriage.gain)
            )
        except (np.linalg.LinAlgError, ValueError) as error:
            raise EMPSDataError(
                f"experiment {experiment.name!r}: data: the inverse-model start "
                f"(IDIM-LS) cannot be computed from this record ({error})"
            ) from None
        start = {k: v for k, v in guess.items() if k not in given}
        return with_values(loop, start, f"experiment {experiment.name!r}")

    def with_model(self, experiment, model, initial):
        """The carriage with the law `model` (its start the record's
        inverse-model estimate for it, `started`, and `initial`); the rig
        constants, delay and any fixed latency stay."""
        from dataclasses import replace

        loop = experiment.system
        held = carriage_values(loop)
        values = {**EMPS_CONSTANTS, **{k: held[k] for k in RIG_NAMES}}
        if "latency" in held:
            values["latency"] = held["latency"]
        values |= dict(initial)
        rebuilt = carriage_experiment(
            experiment.record, model, values, loop.controller.delay
        )
        return replace(experiment, system=rebuilt.system, model=model)

    def compared_params(self, model, experiments):
        return self.default_params(experiments)

    def head(self, record, count):
        return record.window(0, count)

    def default_params(self, experiments):
        experiment = experiments[0]
        params = MODEL_PARAMETERS[experiment.model]
        params += ("n",) if "n" in fittable(experiment.model) else ()
        if not experiment.options["latency_fixed"]:
            params += ("latency",)
        return params

    def problem(self, experiments, params, per_experiment, solver, fitting=True):
        del solver  # fixed steps between the controller's samples
        ready = []
        for experiment in experiments:
            # a fit starts from the record's inverse-model estimate; a score
            # simulates the loop as it is
            loop = self.started(experiment) if fitting else experiment.system
            names = set(params) | set(per_experiment)
            if "latency" in names and loop.controller.latency is None:
                # a latency to fit starts at half a period
                loop = _with_latency(loop, 0.5 * experiment.record.dt)
            ready.append(experiment.with_system(loop))
        return closed_loop_problem(
            ready, params, per_experiment, loss=experiments[0].options["loss"]
        )

    def fit_options(self) -> dict:
        return {
            "stages": (1.0,),
            # 40 steps after the first linearisation
            "max_iterations": 41,
            "fitters": {"lm": carriage_fitter()},
        }

    def curves(self, problem, result) -> dict:
        return problem.curves(result.residuals)

    def fit_json(self, report) -> dict:
        """The carriage's keys of a fit.json: its model, closed-loop errors
        on the fitted record, the loop's settings and, where the experiment
        asks, the hold-out fit."""
        experiment = report.spec.experiments[0]
        loop = report.result.systems[experiment.name]
        record = experiment.record
        content = {
            "model": experiment.model,
            "errors_percent": closed_loop_errors(record, loop),
            "experiment": experiment.name,
            "data": str(experiment.data),
            "delay_samples": experiment.options["delay"],
            "loss_kind": experiment.options["loss"],
            "substeps": loop.substeps,
            "integrator": loop.integrator,
            "known": {
                name: value
                for name, value in carriage_values(loop).items()
                if name not in report.result.params
            },
        }
        holdout = report.follow_up.get("holdout")
        if holdout is not None:
            content["holdout"] = holdout
        return content

    def follow_up(self, report, refit) -> dict:
        """The hold-out fit where the experiment asks (`holdout`): the same
        fit on the first `1 - holdout` of the record, scored on the rest of
        the whole record simulated from its start."""
        experiment = report.spec.experiments[0]
        fraction = experiment.options["holdout"]
        if not fraction > 0:
            return {}
        record = experiment.record
        row = holdout_split(record, 1.0 - fraction)
        early = refit([record.window(0, row)])
        loop = early.result.systems[experiment.name]
        return {
            "holdout": {
                "first_row": row,
                "fraction": fraction,
                "params": early.result.params,
                "errors_percent_fit_part": closed_loop_errors(
                    record.window(0, row), loop
                ),
                "errors_percent_held_out": closed_loop_errors(
                    record, loop, slice(row, None)
                ),
                "wall_s": early.result.wall_s,
            }
        }

    def scored_system(self, experiment, fit):
        """The carriage as a fit.json says: its `model` (a carriage model or
        a flexible law, shaped by its `structure`), its parameters and
        `known` values, its `delay_samples`, `substeps` and `integrator`;
        the rig constants (`gtau`, `kp`, `kv`, `vmax`) are the scored
        experiment's."""
        from .score import scored_loop

        return scored_loop(experiment, fit), set(fit.params)

    def score_extras(self, experiment):
        from .score import pulse_note, pulse_reading

        record = experiment.record
        note = pulse_note(record)
        return (
            {"pulses": pulse_reading(record)},
            [] if note is None else [note],
            {
                "pulses": record.pulses is not None,
                "pulses_unit": None if record.pulses is None else record.pulses_unit,
            },
        )


def _with_latency(loop, latency: float):
    import equinox as eqx
    import jax.numpy as jnp

    controller = eqx.tree_at(
        lambda c: c.latency,
        loop.controller,
        jnp.asarray(latency, dtype=float),
        is_leaf=lambda x: x is None,
    )
    return eqx.tree_at(lambda tree: tree.controller, loop, controller)


def carriage_values(loop) -> dict:
    """Every value of a closed loop by the carriage's names (`M`, `gtau`,
    `offset`, `kp`, `kv`, `vmax`, `latency` and the law's parameters)."""
    from frictionjax.models import parameter_values

    values = {
        "M": float(loop.carriage.mass),
        "gtau": float(loop.carriage.gain),
        "offset": float(loop.carriage.offset),
        "kp": float(loop.controller.kp),
        "kv": float(loop.controller.kv),
        "vmax": float(loop.controller.vmax),
    }
    if loop.controller.latency is not None:
        values["latency"] = float(loop.controller.latency)
    return values | parameter_values(loop.carriage.friction)


#: The carriage kind (`identification.kinds.kind_of("carriage", ...)`).
CARRIAGE = CarriageKind()
