"""Reading `EXPERIMENTS.toml`: experiments of any system, with validation.

The format is described in docs/experiments.md. Every problem with the input
is a `DataError` (a `ValueError`) whose one-line message names the file, the
table or experiment, and the field, so the command line can print it and
exit with status 2, having written nothing.
"""

import difflib
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from frictionjax.models import FRICTION_MODELS, default_parameters, may_be_parameter

from ..errors import DataError
from ..experiment import Experiment
from ..fitters import OPTIMIZER_NAMES
from ..kinds import flattened, kind_of, law_of, number, with_values
from ..observables import check_observable

#: What `[fit] strategy` and `--strategy` accept (`identification.fit`).
STRATEGIES = ("auto", "continuation", "multiple-shooting")

#: Samples per multiple-shooting window unless `[fit] window_samples` says.
DEFAULT_WINDOW_SAMPLES = 200

#: Friction laws (registry names, `frictionjax.models`) that can be
#: identified: every law of the registry that a solver can step through
#: (`AbstractFriction.continuous`; not the static Stribeck map).
IDENTIFIABLE_MODELS = tuple(
    name for name, law in FRICTION_MODELS.items() if law.continuous
)


class DefaultsTable(Mapping):
    """Read-only: `overrides`, then the class defaults of the laws `models`
    (`frictionjax.models.default_parameters`; where two laws share a name,
    the later law's), each law's defaults made only when a name it may have
    is looked up. Some laws' defaults are built by JAX (the grey-box law's
    network: half a second), so a command that reads a LuGre experiment
    should not build them; iterating over the table builds them all."""

    def __init__(self, models: tuple[str, ...], overrides: dict[str, float]):
        self._models = tuple(models)
        self._overrides = dict(overrides)
        self._defaults: dict[str, dict[str, float]] = {}
        self._all: dict[str, float] | None = None

    def _of(self, model: str) -> dict[str, float]:
        if model not in self._defaults:
            self._defaults[model] = default_parameters(model)
        return self._defaults[model]

    def __getitem__(self, name: str) -> float:
        if name in self._overrides:
            return self._overrides[name]
        for model in reversed(self._models):
            if may_be_parameter(model, name) and name in self._of(model):
                return self._of(model)[name]
        raise KeyError(name)

    def __contains__(self, name) -> bool:
        try:
            self[name]
        except KeyError:
            return False
        return True

    def _items(self) -> dict[str, float]:
        if self._all is None:
            merged = {}
            for model in self._models:
                merged.update(self._of(model))
            self._all = merged | self._overrides
        return self._all

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())

    def __repr__(self) -> str:
        return repr(self._items())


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

#: The default of every friction parameter an `[initial]` or `[truth]`
#: table may set: Table 26.2's, then the class defaults of the other
#: identifiable laws' parameters (`frictionjax.models.default_parameters`).
#: One namespace for all laws: a name two laws share (`Fc`, `sigma0`, ...)
#: has one value. Each law's defaults are made where a name of that law is
#: first looked up (`DefaultsTable`).
INITIAL_VALUES: Mapping[str, float] = DefaultsTable(IDENTIFIABLE_MODELS, TABLE_26_2)

#: The keys every experiment table may have; each kind adds its own.
COMMON_KEYS = {
    "name",
    "system",
    "model",
    "data",
    "noise_sd",
    "measured",
    "known",
    "truth",
    "duration",
    "sample_interval",
}


@dataclass(frozen=True)
class ExperimentFile:
    """The contents of an `EXPERIMENTS.toml`.

    Attributes:
        path: the TOML file.
        experiments: the `Experiment`s in file order; their systems hold the
            known values and the `[initial]` start of every parameter.
        initial: the `[initial]` table as given, by name.
        truth: the `[truth]` table as given (`None` if absent).
        seed: the `[synth]` seed (0 if absent).
        fit_params: `[fit] params` (default the kind's: sigma0, sigma1, Fs,
            Vs for open-loop records).
        per_experiment: `[fit] per_experiment`, names fitted once per
            experiment.
        solver: `[solver]` options (rtol, atol, max_steps) as given.
        optimizer: `[fit] optimizer` (default "lm").
        strategy: `[fit] strategy` (default: the kind's, "auto" for open-loop
            records).
        window_samples: `[fit] window_samples` (default 200).
        fit_params_given: whether the file gave `[fit] params`.
        raw: the whole TOML (for `[design]`).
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
    per_experiment: tuple = ()
    fit_params_given: bool = False
    raw: dict = field(default_factory=dict)

    @property
    def kind(self):
        """The kind of system of the file's experiments (`identification.kinds`)."""
        return self.experiments[0].options["kind"]

    def with_experiments(self, experiments) -> "ExperimentFile":
        """The same file with other experiments (a comparison's law, a part
        of every record)."""
        return replace(self, experiments=list(experiments))


def _where(path, table):
    return f"{path}: {table}"


def _positive(value, where, name) -> float:
    value = number(value, where, name)
    if not value > 0:
        raise DataError(f"{where}: {name} must be > 0, got {value!r}")
    return value


def _check_keys(table, allowed, where):
    for key in table:
        if key not in allowed:
            raise DataError(
                f"{where}: unknown key {key!r} (allowed: {', '.join(sorted(allowed))})"
            )


def _values_table(table, where) -> dict:
    """A table of values by name (`[initial]`, `[truth]`), numbers checked
    (their bounds are checked where they are set on a system)."""
    if not isinstance(table, dict):
        raise DataError(f"{where} must be a table of parameter values")
    return {
        name: number(value, where, name) for name, value in flattened(table).items()
    }


def _measured(raw, where) -> tuple:
    measured = raw.get("measured", "x")
    if isinstance(measured, str):
        measured = [m.strip() for m in measured.split(",") if m.strip()]
    if (
        not isinstance(measured, list)
        or not measured
        or not all(isinstance(m, str) and m for m in measured)
    ):
        raise DataError(f"{where}: measured must be a column name or a list of them")
    if len(set(measured)) != len(measured):
        raise DataError(f"{where}: measured lists a column twice")
    return tuple(measured)


def _noise(raw, where, measured) -> tuple[tuple, bool]:
    if "noise_sd" not in raw:
        return (1e-6,) * len(measured), False
    value = raw["noise_sd"]
    if isinstance(value, dict):
        _check_keys(value, set(measured), f"{where}: noise_sd")
        missing = [m for m in measured if m not in value]
        if missing:
            raise DataError(f"{where}: noise_sd.{missing[0]} is missing")
        return tuple(
            _positive(value[m], where, f"noise_sd.{m}") for m in measured
        ), True
    return (_positive(value, where, "noise_sd"),) * len(measured), True


def _experiment(raw, index, base: Path, path: Path, initial: dict) -> Experiment:
    where = _where(path, f"experiment {index + 1}")
    if not isinstance(raw, dict):
        raise DataError(f"{where} must be a table ([[experiment]])")
    name = raw.get("name", f"experiment{index + 1}")
    if not isinstance(name, str) or not name:
        raise DataError(f"{where}: name must be a non-empty string")
    where = _where(path, f"experiment {name!r}")
    kind = kind_of(raw.get("system"), base, where)
    _check_keys(raw, COMMON_KEYS | kind.keys, where)
    model = raw.get("model", kind.default_model)
    if model is not None and model not in kind.models():
        raise kind.error(
            f"{where}: model must be one of {sorted(kind.models())}, got {model!r}"
        )
    if "data" in raw or kind.name != "carriage":
        data = raw.get("data")
        if not isinstance(data, str) or not data:
            raise DataError(f"{where}: data (the CSV path) is missing")
    friction = None
    if model is not None:
        try:
            friction = law_of(model, INITIAL_VALUES)
        except ValueError as error:
            raise DataError(f"{where}: model {model!r}: {error}") from None
    system, options = kind.build(raw, where, friction, base)
    measured = _measured(raw, where) if kind.name != "carriage" else ("vir",)
    noise_sd, noise_given = (
        _noise(raw, where, measured) if kind.name != "carriage" else ((1.0,), False)
    )
    known = raw.get("known", {})
    if not isinstance(known, dict):
        raise DataError(f"{where}: known must be a table ([experiment.known])")
    known = flattened(known)
    system = kind.apply_known(system, known, where)
    for column in measured if kind.name != "carriage" else ():
        try:
            check_observable(system, column)
        except ValueError as error:
            raise DataError(f"{where}: {error}") from None
    # [initial] starts every parameter this experiment's known table leaves
    starts = {k: v for k, v in initial.items() if k not in known}
    system = with_values(
        system,
        starts,
        f"{_where(path, '[initial]')} (experiment {name!r})",
        skip_unknown=set(starts),
    )
    truth = raw.get("truth", {})
    if not isinstance(truth, dict):
        raise DataError(f"{where}: truth must be a table ([experiment.truth])")
    truth = _values_table(truth, f"{where}: truth")
    duration = raw.get("duration")
    if duration is not None:
        duration = _positive(duration, where, "duration")
    sample_interval = raw.get("sample_interval")
    if sample_interval is not None:
        sample_interval = _positive(sample_interval, where, "sample_interval")
    experiment = Experiment(
        name=name,
        system=system,
        measured=measured,
        noise_sd=noise_sd,
        noise_sd_given=noise_given,
        kind=kind.name,
        model=model,
        data=None if raw.get("data") is None else (base / raw["data"]).resolve(),
        duration=duration,
        sample_interval=sample_interval,
        options={
            "kind": kind,
            "known": dict(known),
            "given": tuple(set(known) | set(initial)),
            **options,
        },
        truth=truth,
    )
    return kind.prepared(experiment, raw, where)


def load_experiments(path: str | Path) -> ExperimentFile:
    """Read and validate an `EXPERIMENTS.toml` (the records are read by the
    commands that need them: `read_records`).

    Args:
        path: the TOML file; `data` paths in it are relative to its folder,
            and a `system = "module:Class"` imports from it.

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
    initial = _values_table(raw.get("initial", {}), _where(path, "[initial]"))
    truth = None
    if "truth" in raw:
        truth = _values_table(raw["truth"], _where(path, "[truth]"))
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
        {"params", "per_experiment", "optimizer", "strategy", "window_samples"},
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
    solver = raw.get("solver", {})
    if not isinstance(solver, dict):
        raise DataError(f"{path}: [solver] must be a table")
    _check_keys(solver, {"rtol", "atol", "max_steps"}, _where(path, "[solver]"))
    for key in ("rtol", "atol"):
        if key in solver:
            _positive(solver[key], _where(path, "[solver]"), key)
    if "max_steps" in solver and not (
        isinstance(solver["max_steps"], int) and solver["max_steps"] >= 1
    ):
        raise DataError(f"{path}: [solver]: max_steps must be an integer >= 1")
    raw_experiments = raw.get("experiment")
    if not isinstance(raw_experiments, list) or not raw_experiments:
        raise DataError(f"{path}: no [[experiment]] tables")
    base = path.parent
    experiments = [
        _experiment(e, i, base, path, initial) for i, e in enumerate(raw_experiments)
    ]
    names = [e.name for e in experiments]
    for name in names:
        if names.count(name) > 1:
            raise DataError(f"{path}: experiment name {name!r} is used twice")
    kinds = {e.options["kind"].family for e in experiments}
    if len(kinds) > 1:
        raise DataError(
            f"{path}: experiment: a file holds open-loop records or carriage "
            "records, not both"
        )
    for name in initial:
        found = any(_resolves(e.system, name) for e in experiments)
        if not found and name not in INITIAL_VALUES:
            raise DataError(
                f"{path}: [initial]: unknown parameter {name!r} (no experiment's "
                f"system has it{_did_you_mean(name, experiments)})"
            )
    kind = experiments[0].options["kind"]
    given = "params" in fit
    fit_params = _names(fit.get("params"), f"{path}: [fit]: params")
    if fit_params is None:
        fit_params = kind.default_params(experiments)
    per_experiment = _names(fit.get("per_experiment"), f"{path}: [fit]: per_experiment")
    # names the file gives are checked now; the kind's defaults where the
    # file gives none when a fit takes them (a command may name others)
    if given:
        kind.check_params(experiments, fit_params, f"{path}: {kind.params_label}")
    kind.check_params(
        experiments, per_experiment or (), f"{path}: [fit] per_experiment"
    )
    return ExperimentFile(
        path=path,
        experiments=experiments,
        initial=initial,
        truth=truth,
        seed=seed,
        fit_params=tuple(fit_params),
        solver=dict(solver),
        optimizer=optimizer,
        strategy=strategy,
        window_samples=window_samples,
        per_experiment=tuple(per_experiment or ()),
        fit_params_given=given,
        raw=raw,
    )


def _did_you_mean(name: str, experiments) -> str:
    """`; did you mean 'sigma0'?` from the names of the experiments' fields
    and of every law's parameters, or nothing where none is close."""
    from ..fields import leaves

    known = set(INITIAL_VALUES)
    for experiment in experiments:
        for leaf in leaves(experiment.system):
            known |= set(leaf.aliases)
    close = difflib.get_close_matches(name, sorted(known), n=3)
    return f"; did you mean {' or '.join(map(repr, close))}?" if close else ""


def _names(value, where) -> tuple | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = [p.strip() for p in value.split(",") if p.strip()]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(f"{where} must be a list of names or a comma string")
    return tuple(value)


def _resolves(system, name) -> bool:
    from ..fields import resolve

    try:
        resolve(system, name)
    except ValueError:
        return False
    return True


def truth_systems(spec: ExperimentFile) -> list[Experiment]:
    """The file's experiments with `[truth]` and each `[experiment.truth]`
    applied to their systems: what `synth` simulates.

    Raises:
        DataError: no `[truth]` table, a name no system has, a bad value.
    """
    if spec.truth is None:
        raise DataError(f"{spec.path}: [truth] is needed by synth")
    out = []
    for experiment in spec.experiments:
        where = f"{spec.path}: [truth] (experiment {experiment.name!r})"
        system = with_values(
            experiment.system, spec.truth, where, skip_unknown=set(spec.truth)
        )
        system = with_values(
            system,
            experiment.truth,
            f"{spec.path}: experiment {experiment.name!r}: truth",
        )
        out.append(experiment.with_system(system))
    for name in spec.truth:
        if not any(_resolves(e.system, name) for e in spec.experiments):
            if name not in INITIAL_VALUES:
                raise DataError(
                    f"{spec.path}: [truth]: unknown parameter {name!r} (no "
                    "experiment's system has it)"
                )
    return out


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def _law_values(experiment) -> dict:
    from frictionjax.models import parameter_values

    from ..kinds import contact_fields, friction_field

    contacts = contact_fields(experiment.system)
    if len(contacts) > 1:  # a law per contact: its values by path
        return {
            f"{contact}.{name}": value
            for contact in contacts
            for name, value in parameter_values(
                getattr(experiment.system, contact)
            ).items()
        }
    path = friction_field(experiment.system)
    law = experiment.system
    for key in path.split("."):
        law = getattr(law, key)
    return parameter_values(law)


def experiments_toml(spec: ExperimentFile, experiments: list, title: str) -> str:
    """An `EXPERIMENTS.toml` of (open-loop) `experiments` that `synth` and
    `fit` read: `[initial]` (each law's starting values), `[truth]`,
    `[synth]`, `[fit]` and `[solver]` of `spec`; each experiment's kind
    keys, noise, synth grid and `[experiment.known]` (a designed setting of
    a user's system among them)."""
    by_name = {e.name: e for e in spec.experiments}
    lines = [f"# {line}" for line in title.splitlines()] + [""]
    initial: dict = {}
    for experiment in experiments:
        initial |= _law_values(experiment)
    lines.append("[initial]")
    lines += [f"{n} = {_toml_value(float(v))}" for n, v in initial.items()]
    lines += [
        f"{n} = {_toml_value(float(v))}"
        for n, v in spec.initial.items()
        if n not in initial
    ]
    if spec.truth is not None:
        truth = {}
        for experiment in truth_systems(spec):
            truth |= _law_values(experiment)
        truth |= {n: v for n, v in spec.truth.items() if n not in truth}
        lines += ["", "[truth]"]
        lines += [f"{n} = {_toml_value(float(v))}" for n, v in truth.items()]
    lines += ["", "[synth]", f"seed = {spec.seed}", "", "[fit]"]
    lines.append(f"params = {_toml_value(list(spec.fit_params))}")
    if spec.per_experiment:
        lines.append(f"per_experiment = {_toml_value(list(spec.per_experiment))}")
    lines.append(f"optimizer = {_toml_value(spec.optimizer)}")
    lines.append(f"strategy = {_toml_value(spec.strategy)}")
    lines.append(f"window_samples = {spec.window_samples}")
    if spec.solver:
        lines += ["", "[solver]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in spec.solver.items()]
    for e in experiments:
        lines += ["", "[[experiment]]", f"name = {_toml_value(e.name)}"]
        lines.append(f"system = {_toml_value(e.kind)}")
        if e.model is not None:
            lines.append(f"model = {_toml_value(e.model)}")
        lines.append(f"data = {_toml_value(Path(e.data).as_posix())}")
        if e.kind == "linkage":
            lines.append(
                f"release_time = {_toml_value(float(e.options['release_time']))}"
            )
            lines.append(f"profile = {_toml_value(e.options['profile'])}")
        elif e.kind == "drag":
            lines.append(f"u = {_toml_value(float(e.options['u']))}")
        if tuple(e.measured) != ("x",):
            lines.append(f"measured = {_toml_value(list(e.measured))}")
        if e.noise_sd_given:
            if len(e.measured) == 1:
                lines.append(f"noise_sd = {_toml_value(float(e.noise_sd[0]))}")
            else:
                table = ", ".join(
                    f"{c} = {_toml_value(float(v))}"
                    for c, v in zip(e.measured, e.noise_sd)
                )
                lines.append(f"noise_sd = {{ {table} }}")
        lines.append(f"duration = {_toml_value(float(e.duration))}")
        lines.append(f"sample_interval = {_toml_value(float(e.sample_interval))}")
        known = e.options.get("known", {})
        if known:
            lines.append("[experiment.known]")
            lines += [f"{k} = {_toml_value(float(v))}" for k, v in known.items()]
        template = by_name.get(e.name)
        truth = e.truth if template is None else template.truth
        if truth:
            lines.append("[experiment.truth]")
            lines += [f"{k} = {_toml_value(float(v))}" for k, v in truth.items()]
    return "\n".join(lines) + "\n"
