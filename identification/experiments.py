"""Experiments: reading `EXPERIMENTS.toml` and its CSV records, with validation.

The file format is described in docs/experiments.md. Every problem with the
input is a
`DataError` (a `ValueError`) whose one-line message names the file, the table
or row, and the field, so the command line can print it and exit with status 2.
"""

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from frictionjax.models import (
    FRICTION_MODELS,
    RELEASE_PROFILES,
    SYSTEM_FIELDS,
    default_parameters,
    friction_parameters,
)

from .optax_stage import OPTAX_OPTIMIZERS
from .optimistix_stage import OPTIMISTIX_SOLVERS
from .records import DataError, read_columns

#: What `[fit] optimizer` and `--optimizer` accept: the project's
#: Levenberg-Marquardt, an optimistix least-squares solver, or a named optax
#: transformation.
OPTIMIZER_NAMES = ("lm", *OPTIMISTIX_SOLVERS, *OPTAX_OPTIMIZERS)

#: What `[fit] strategy` and `--strategy` accept (`identification.fit.fit`):
#: the continuation in record length, multiple shooting, or the continuation
#: switching to multiple shooting where its residuals decorrelate.
STRATEGIES = ("auto", "continuation", "multiple-shooting")

#: Samples per multiple-shooting window unless `[fit] window_samples` says.
DEFAULT_WINDOW_SAMPLES = 200

#: Friction laws (registry names, `frictionjax.models`) that can be
#: identified: every law of the registry that a solver can step through
#: (`AbstractFriction.continuous`; not the static Stribeck map).
IDENTIFIABLE_MODELS = tuple(
    name for name, law in FRICTION_MODELS.items() if law.continuous
)

#: Array and network fields whose entries may take any real value (a
#: spline's raw increments, a network's weights): they are fitted as they are
#: by `identification.learned.fit_learned`, not in log space.
UNCONSTRAINED_FIELDS = ("increments", "increments_pos", "increments_neg", "correction")

#: Friction parameters of each identifiable law, in the order they are reported.
MODEL_PARAMETERS = {name: friction_parameters(name) for name in IDENTIFIABLE_MODELS}

#: Table 26.2 values (docs/systems.md): the default starting guess.
TABLE_26_2 = {
    "sigma0": 1e5,
    "sigma1": 2 * 0.5 * math.sqrt(1e5 * 1.0),
    "sigma2": 0.04,
    "Fc": 0.1 * 9.81,
    "Fs": 1.5 * 0.1 * 9.81,
    "Vs": 0.01,
    "delta": 2.0,
}

#: The default of every parameter an `[initial]` or `[truth]` table may set:
#: Table 26.2's, then the class defaults of the other identifiable laws'
#: parameters (`frictionjax.models.default_parameters`). One namespace for
#: all models: a name two laws share (`Fc`, `sigma0`, ...) has one value.
INITIAL_VALUES = {
    name: value
    for model in IDENTIFIABLE_MODELS
    for name, value in default_parameters(model).items()
} | TABLE_26_2

#: Parameters that must be > 0 (fitted in log space); the others are >= 0.
STRICTLY_POSITIVE = {
    "sigma0",
    "Fc",
    "Fs",
    "Vs",
    "delta",
    "z_ba_ratio",
    "stick_ratio",
    "n",
}
STRICTLY_POSITIVE |= {
    name
    for name in INITIAL_VALUES
    if name.rpartition("_")[0] in ("k", "alpha") and name.rpartition("_")[2].isdigit()
}

#: The entries of `UNCONSTRAINED_FIELDS` (`increments_3`, `correction_17`).
UNCONSTRAINED = {
    name
    for name in INITIAL_VALUES
    if name.rpartition("_")[0] in UNCONSTRAINED_FIELDS
    and name.rpartition("_")[2].isdigit()
}

#: Parameters that must also be < 1 (fractions): the elasto-plastic law's
#: breakaway ratio and the GMS stick ratio. A fit moves them in log space,
#: which keeps them > 0 only; leave them fixed or check the fitted value.
BELOW_ONE = {"z_ba_ratio", "stick_ratio"}

#: The fewest samples an experiment may have.
MIN_SAMPLES = 10


@dataclass(frozen=True)
class Record:
    """Samples of one experiment: times `t` (s) and positions `x` (m)."""

    t: np.ndarray
    x: np.ndarray


@dataclass(frozen=True)
class Experiment:
    """One experiment as the TOML describes it.

    Attributes:
        name: unique label.
        system: "linkage" or "drag".
        model: friction model name, one of `IDENTIFIABLE_MODELS`.
        data: path of the CSV record (absolute).
        release_time: linkage pedal release time, s (linkage only).
        profile: linkage release profile ("linear", "smooth", "exponential").
        speed: drag speed u, m/s (drag only).
        noise_sd: standard deviation of the position noise, m (the weight).
        known: system field overrides, by field name (e.g. `stiffness`), SI.
        duration: record length for `synth`, s.
        sample_interval: sample spacing for `synth`, s.
        noise_sd_given: whether the TOML gave `noise_sd` (else 1 um assumed
            and the standard errors are scaled by the residuals).
    """

    name: str
    system: str
    model: str
    data: Path
    release_time: float | None
    profile: str
    speed: float | None
    noise_sd: float
    known: dict = field(default_factory=dict)
    duration: float | None = None
    sample_interval: float | None = None
    noise_sd_given: bool = True


@dataclass(frozen=True)
class ExperimentFile:
    """The contents of an `EXPERIMENTS.toml`.

    Attributes:
        path: the TOML file.
        experiments: the experiments in file order.
        initial: starting values of every friction parameter (`INITIAL_VALUES`,
            Table 26.2's first, where the `[initial]` table does not say).
        truth: the `[truth]` table for `synth` (`None` if absent), completed
            from `initial`.
        seed: the `[synth]` seed (0 if absent).
        fit_params: `[fit] params` (default sigma0, sigma1, Fs, Vs).
        optimizer: `[fit] optimizer`, one of `OPTIMIZER_NAMES` (default "lm").
        strategy: `[fit] strategy`, one of `STRATEGIES` (default "auto").
        window_samples: `[fit] window_samples`, samples per multiple-shooting
            window (default 200).
        solver: `[solver]` options (rtol, atol, max_steps) as given.
    """

    path: Path
    experiments: list
    initial: dict
    truth: dict | None
    seed: int
    fit_params: tuple
    solver: dict
    optimizer: str = "lm"
    strategy: str = "auto"
    window_samples: int = DEFAULT_WINDOW_SAMPLES


def _where(path, table):
    return f"{path}: {table}"


def _number(value, where, name, positive=False, nonnegative=False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"{where}: {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise DataError(f"{where}: {name} must be finite, got {value!r}")
    if positive and not value > 0:
        raise DataError(f"{where}: {name} must be > 0, got {value!r}")
    if nonnegative and not value >= 0:
        raise DataError(f"{where}: {name} must be >= 0, got {value!r}")
    return value


def _parameter_table(table, where) -> dict:
    if not isinstance(table, dict):
        raise DataError(f"{where} must be a table of parameter values")
    out = {}
    for name, value in table.items():
        if name not in INITIAL_VALUES:
            known = ", ".join(INITIAL_VALUES)
            raise DataError(f"{where}: unknown parameter {name!r} (known: {known})")
        out[name] = _number(
            value,
            where,
            name,
            positive=name in STRICTLY_POSITIVE,
            nonnegative=name not in UNCONSTRAINED,
        )
        if name in BELOW_ONE and not out[name] < 1.0:
            raise DataError(f"{where}: {name} must be < 1, got {value!r}")
    return out


def _check_keys(table, allowed, where):
    for key in table:
        if key not in allowed:
            raise DataError(
                f"{where}: unknown key {key!r} (allowed: {', '.join(sorted(allowed))})"
            )


_EXPERIMENT_KEYS = {
    "name",
    "system",
    "model",
    "data",
    "release_time",
    "profile",
    "u",
    "noise_sd",
    "known",
    "duration",
    "sample_interval",
}


def _experiment(raw, index, base: Path, path: Path) -> Experiment:
    where = _where(path, f"experiment {index + 1}")
    if not isinstance(raw, dict):
        raise DataError(f"{where} must be a table ([[experiment]])")
    _check_keys(raw, _EXPERIMENT_KEYS, where)
    name = raw.get("name", f"experiment{index + 1}")
    if not isinstance(name, str) or not name:
        raise DataError(f"{where}: name must be a non-empty string")
    where = _where(path, f"experiment {name!r}")
    system = raw.get("system")
    if system not in SYSTEM_FIELDS:
        raise DataError(
            f"{where}: system must be one of {sorted(SYSTEM_FIELDS)}, got {system!r}"
        )
    model = raw.get("model", "lugre")
    if model not in IDENTIFIABLE_MODELS:
        raise DataError(
            f"{where}: model must be one of {sorted(IDENTIFIABLE_MODELS)}, "
            f"got {model!r}"
        )
    data = raw.get("data")
    if not isinstance(data, str) or not data:
        raise DataError(f"{where}: data (the CSV path) is missing")
    release_time = speed = None
    profile = raw.get("profile", "linear")
    if system == "linkage":
        if "u" in raw:
            raise DataError(f"{where}: u is for drag experiments, not linkage")
        if "release_time" not in raw:
            raise DataError(f"{where}: release_time is missing (linkage)")
        release_time = _number(
            raw["release_time"], where, "release_time", positive=True
        )
        if profile not in RELEASE_PROFILES:
            raise DataError(
                f"{where}: profile must be one of {tuple(RELEASE_PROFILES)}, "
                f"got {profile!r}"
            )
    else:
        if "release_time" in raw or "profile" in raw:
            raise DataError(f"{where}: release_time/profile are for linkage, not drag")
        if "u" not in raw:
            raise DataError(f"{where}: u (drag speed, m/s) is missing")
        speed = _number(raw["u"], where, "u")
    noise_given = "noise_sd" in raw
    noise_sd = _number(raw.get("noise_sd", 1e-6), where, "noise_sd", positive=True)
    known_raw = raw.get("known", {})
    if not isinstance(known_raw, dict):
        raise DataError(f"{where}: known must be a table ([experiment.known])")
    aliases = SYSTEM_FIELDS[system]
    fields = set(aliases.values())
    known = {}
    for key, value in known_raw.items():
        field_name = aliases.get(key, key)
        if field_name not in fields:
            allowed = ", ".join(sorted(set(aliases) | fields))
            raise DataError(
                f"{where}: known.{key} is not a {system} parameter (allowed: {allowed})"
            )
        positive = field_name != "x0"
        known[field_name] = _number(value, where, f"known.{key}", positive=positive)
    if system == "linkage":
        l2 = known.get("cable_arm", 0.06)
        x0 = known.get("x0", -0.04)
        if not abs(x0) < l2:
            raise DataError(
                f"{where}: known.x0 must satisfy |x0| < l2 = {l2} m, got {x0}"
            )
    duration = raw.get("duration")
    if duration is not None:
        duration = _number(duration, where, "duration", positive=True)
    sample_interval = raw.get("sample_interval")
    if sample_interval is not None:
        sample_interval = _number(
            sample_interval, where, "sample_interval", positive=True
        )
    return Experiment(
        name=name,
        system=system,
        model=model,
        data=(base / data).resolve(),
        release_time=release_time,
        profile=profile,
        speed=speed,
        noise_sd=noise_sd,
        known=known,
        duration=duration,
        sample_interval=sample_interval,
        noise_sd_given=noise_given,
    )


def load_experiments(path: str | Path) -> ExperimentFile:
    """Read and validate an `EXPERIMENTS.toml` (CSV records are read separately).

    Args:
        path: the TOML file; `data` paths in it are relative to its folder.

    Raises:
        DataError: one line naming the file, table and field at fault.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise DataError(f"{path}: experiments file not found")
    except OSError as error:
        raise DataError(f"{path}: cannot read: {error.strerror}")
    except tomllib.TOMLDecodeError as error:
        raise DataError(f"{path}: not valid TOML: {error}")
    _check_keys(
        raw,
        {"initial", "truth", "synth", "fit", "solver", "experiment", "design"},
        str(path),
    )
    initial = dict(INITIAL_VALUES)
    initial.update(_parameter_table(raw.get("initial", {}), _where(path, "[initial]")))
    truth = None
    if "truth" in raw:
        truth = dict(initial)
        truth.update(_parameter_table(raw["truth"], _where(path, "[truth]")))
    synth = raw.get("synth", {})
    if not isinstance(synth, dict):
        raise DataError(f"{path}: [synth] must be a table")
    _check_keys(synth, {"seed"}, _where(path, "[synth]"))
    seed = synth.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise DataError(f"{path}: [synth]: seed must be an integer >= 0, got {seed!r}")
    fit = raw.get("fit", {})
    if not isinstance(fit, dict):
        raise DataError(f"{path}: [fit] must be a table")
    _check_keys(
        fit,
        {"params", "optimizer", "strategy", "window_samples"},
        _where(path, "[fit]"),
    )
    strategy = fit.get("strategy", "auto")
    if strategy not in STRATEGIES:
        raise DataError(
            f"{path}: [fit]: strategy must be one of {list(STRATEGIES)}, "
            f"got {strategy!r}"
        )
    window_samples = fit.get("window_samples", DEFAULT_WINDOW_SAMPLES)
    if (
        isinstance(window_samples, bool)
        or not isinstance(window_samples, int)
        or window_samples < 2
    ):
        raise DataError(
            f"{path}: [fit]: window_samples must be an integer >= 2, "
            f"got {window_samples!r}"
        )
    optimizer = fit.get("optimizer", "lm")
    if optimizer not in OPTIMIZER_NAMES:
        raise DataError(
            f"{path}: [fit]: optimizer must be one of {list(OPTIMIZER_NAMES)}, "
            f"got {optimizer!r}"
        )
    fit_params = fit.get("params", ["sigma0", "sigma1", "Fs", "Vs"])
    if isinstance(fit_params, str):
        fit_params = [p.strip() for p in fit_params.split(",") if p.strip()]
    fit_params = tuple(fit_params)
    solver = raw.get("solver", {})
    if not isinstance(solver, dict):
        raise DataError(f"{path}: [solver] must be a table")
    _check_keys(solver, {"rtol", "atol", "max_steps"}, _where(path, "[solver]"))
    for key in ("rtol", "atol"):
        if key in solver:
            _number(solver[key], _where(path, "[solver]"), key, positive=True)
    if "max_steps" in solver and not (
        isinstance(solver["max_steps"], int) and solver["max_steps"] >= 1
    ):
        raise DataError(f"{path}: [solver]: max_steps must be an integer >= 1")
    raw_experiments = raw.get("experiment")
    if not isinstance(raw_experiments, list) or not raw_experiments:
        raise DataError(f"{path}: no [[experiment]] tables")
    base = path.parent
    experiments = [_experiment(e, i, base, path) for i, e in enumerate(raw_experiments)]
    names = [e.name for e in experiments]
    for name in names:
        if names.count(name) > 1:
            raise DataError(f"{path}: experiment name {name!r} is used twice")
    return ExperimentFile(
        path=path,
        experiments=experiments,
        initial=initial,
        truth=truth,
        seed=seed,
        fit_params=fit_params,
        solver=dict(solver),
        optimizer=optimizer,
        strategy=strategy,
        window_samples=window_samples,
    )


def check_fit_params(names, experiments, source: str = "--params") -> tuple:
    """Validate the names of the parameters to fit against every experiment's
    friction model; returns them as a tuple. `source` starts the message."""
    names = tuple(names)
    if not names:
        raise DataError(f"{source}: give at least one parameter to fit")
    for name in names:
        if names.count(name) > 1:
            raise DataError(f"{source}: {name!r} is listed twice")
        if name in UNCONSTRAINED:
            raise DataError(
                f"{source}: {name!r} may be any real number and is not fitted in "
                "log space; fit the flexible laws with "
                "identification.fit_learned (docs/learned-friction.md)"
            )
        for experiment in experiments:
            if name not in MODEL_PARAMETERS[experiment.model]:
                raise DataError(
                    f"{source}: {name!r} is not a parameter of model "
                    f"{experiment.model!r} (experiment {experiment.name!r})"
                )
    return names


def read_record(path: str | Path) -> Record:
    """Read one CSV record with header `t,x` (extra columns `v`, `F` allowed).

    Raises:
        DataError: missing file or column, a non-numeric or non-finite value,
            times not strictly increasing or negative, fewer than
            `MIN_SAMPLES` rows; the message names the file, line and column
            (`identification.records.read_columns`).
    """
    columns = read_columns(path, ("t", "x"), MIN_SAMPLES, min_time=0.0)
    return Record(t=columns["t"], x=columns["x"])


def record_csv(t, x) -> str:
    """The CSV text of a record `t,x` (full float64 precision)."""
    lines = ["t,x"]
    lines += [f"{ti!r},{xi!r}" for ti, xi in zip(map(float, t), map(float, x))]
    return "\n".join(lines) + "\n"
