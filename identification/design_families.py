"""Experiment families of an `EXPERIMENTS.toml` for `identification.design`:
the `[design]` table, the Jacobian of an experiment at a setting, and the
TOML of a chosen design.

A family is a template experiment of the file with one continuous setting
free within bounds: a linkage's `release_time` (s) or a drag's `u` (m/s).
Everything else (friction model, release profile, sample interval, noise,
known parameters) is the template's; so is the record length, unless a
rig-time budget makes it a design variable too (`frictionjax design
--budget`, `identification.design_budget`), within the family's `duration`
bounds (default: a tenth of the template's length to its whole length).
Without a `[design]` table, each system of the file is one family (named
after it), its template the file's first experiment of that system, with
`DEFAULT_BOUNDS`.

    [[design.family]]
    name = "release"            # the name --families selects
    template = "release_0.1s"   # an experiment of this file
    release_time = [0.05, 2.0]  # bounds of its setting (u = [...] for drag)
    duration = [0.5, 3.0]       # bounds of its record length, s (--budget)
"""

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from frictionjax import SolverConfig
from frictionjax.models import make_forcing

from .design import Family
from .experiments import MODEL_PARAMETERS, DataError, Experiment, ExperimentFile
from .model import build_system, solve_at, with_friction
from .synth import sample_grid

#: The setting of each system: TOML key, unit, default bounds.
SETTINGS = {"linkage": ("release_time", "s"), "drag": ("u", "m/s")}

#: Default bounds of each system's setting where `[design]` gives none:
#: release times 0.05-2 s (the chapter sweeps 0.1-2 s), drag speeds
#: 2 mm/s to 0.2 m/s (the joint example drags at 5 mm/s to 0.1 m/s).
DEFAULT_BOUNDS = {"linkage": (0.05, 2.0), "drag": (0.002, 0.2)}


@dataclass(frozen=True)
class FamilySpec:
    """A family as the TOML gives it.

    Attributes:
        name: the name `--families` selects.
        template: the experiment whose every key but the setting is copied.
        lower, upper: bounds of the setting (s or m/s).
        duration_bounds: bounds of the record length, s (`None`: default).
    """

    name: str
    template: Experiment
    lower: float
    upper: float
    duration_bounds: tuple[float, float] | None = None

    @property
    def durations(self) -> tuple[float, float]:
        """Bounds of the record length, s, where a budget makes it free:
        `duration_bounds`, else a tenth of the template's (at least
        `shortest_record`) to its whole."""
        if self.duration_bounds is not None:
            return self.duration_bounds
        whole = self.template.duration
        return (min(max(0.1 * whole, shortest_record(self.template)), whole), whole)

    @property
    def setting(self) -> str:
        """The TOML key of the setting (`release_time` or `u`)."""
        return SETTINGS[self.template.system][0]

    @property
    def unit(self) -> str:
        """Unit of the setting."""
        return SETTINGS[self.template.system][1]


def _bounds(value, where, key) -> tuple[float, float]:
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
    ):
        raise DataError(f"{where}: {key} must be [lower, upper], got {value!r}")
    lower, upper = float(value[0]), float(value[1])
    if not (math.isfinite(lower) and math.isfinite(upper)):
        raise DataError(f"{where}: {key} bounds must be finite, got {value!r}")
    if not lower > 0:
        raise DataError(f"{where}: {key} lower bound must be > 0, got {lower!r}")
    if not lower < upper:
        raise DataError(
            f"{where}: {key} bounds are the wrong way round or empty "
            f"(lower {lower!r} >= upper {upper!r})"
        )
    return lower, upper


def shortest_record(experiment: Experiment) -> float:
    """The shortest record `synth` writes for `experiment`, s: 10 samples."""
    return 9.0 * experiment.sample_interval


def design_families(spec: ExperimentFile) -> list[FamilySpec]:
    """The families of `spec`: its `[[design.family]]` tables, or one per
    system of the file (see the module docstring).

    Raises:
        DataError: a bad `[design]` table, naming the family and key.
    """
    raw = tomllib.loads(Path(spec.path).read_text()).get("design")
    by_name = {e.name: e for e in spec.experiments}
    if raw is None:
        families, seen = [], set()
        for experiment in spec.experiments:
            if experiment.system in seen:
                continue
            seen.add(experiment.system)
            lower, upper = DEFAULT_BOUNDS[experiment.system]
            families.append(FamilySpec(experiment.system, experiment, lower, upper))
        return families
    where = f"{spec.path}: [design]"
    if not isinstance(raw, dict):
        raise DataError(f"{where} must be a table")
    for key in raw:
        if key != "family":
            raise DataError(f"{where}: unknown key {key!r} (allowed: family)")
    tables = raw.get("family")
    if not isinstance(tables, list) or not tables:
        raise DataError(f"{where}: give at least one [[design.family]]")
    families = []
    for index, table in enumerate(tables):
        here = f"{where} family {index + 1}"
        if not isinstance(table, dict):
            raise DataError(f"{here} must be a table")
        name = table.get("name")
        if not isinstance(name, str) or not name:
            raise DataError(f"{here}: name must be a non-empty string")
        here = f"{where} family {name!r}"
        template = table.get("template")
        if template not in by_name:
            raise DataError(
                f"{here}: template must name an experiment of the file "
                f"({', '.join(by_name)}), got {template!r}"
            )
        experiment = by_name[template]
        key = SETTINGS[experiment.system][0]
        allowed = {"name", "template", key, "duration"}
        for other in table:
            if other not in allowed:
                raise DataError(
                    f"{here}: unknown key {other!r} (allowed: "
                    f"{', '.join(sorted(allowed))})"
                )
        lower, upper = DEFAULT_BOUNDS[experiment.system]
        if key in table:
            lower, upper = _bounds(table[key], here, key)
        durations = None
        if "duration" in table:
            durations = _bounds(table["duration"], here, "duration")
            shortest = shortest_record(experiment)
            if durations[0] < shortest * (1 - 1e-12):
                raise DataError(
                    f"{here}: duration lower bound must allow the 10 samples "
                    f"a record needs, at least {shortest!r} s, got {durations[0]!r}"
                )
        families.append(FamilySpec(name, experiment, lower, upper, durations))
    names = [f.name for f in families]
    for name in names:
        if names.count(name) > 1:
            raise DataError(f"{where}: family name {name!r} is used twice")
    return families


def select_families(families: list[FamilySpec], names) -> list[FamilySpec]:
    """The families called `names` (all where `names` is None), in that
    order; `DataError` naming `--families` for an unknown one."""
    if names is None:
        return list(families)
    known = {f.name: f for f in families}
    chosen = []
    for name in names:
        if name not in known:
            raise DataError(
                f"--families: unknown family {name!r} (known: {', '.join(known)})"
            )
        chosen.append(known[name])
    if not chosen:
        raise DataError("--families: give at least one family")
    return chosen


def setting_of(experiment: Experiment) -> float:
    """The experiment's own setting (release time, s, or drag speed, m/s)."""
    return (
        experiment.release_time if experiment.system == "linkage" else experiment.speed
    )


def _with_setting(system, experiment: Experiment, setting):
    if experiment.system == "linkage":
        forcing = make_forcing(experiment.profile, setting)
        return eqx.tree_at(lambda s: s.forcing, system, forcing)
    return eqx.tree_at(lambda s: s.speed, system, setting)


def experiment_jacobian(
    experiment: Experiment, names: tuple, point: dict, solver: SolverConfig
):
    """`setting -> J`: the Jacobian (samples, parameters) of `experiment`'s
    weighted residuals with respect to `log(params)` of `names` at `point`
    (every friction parameter, SI), with its setting replaced; forward mode
    through the solver on the `synth` sample grid (`duration`,
    `sample_interval`)."""
    ts = jnp.asarray(sample_grid(experiment))
    system = build_system(experiment, point)
    theta = jnp.log(jnp.asarray([point[n] for n in names], dtype=float))
    weight = 1.0 / experiment.noise_sd

    def positions(theta, setting):
        replaced = with_friction(
            _with_setting(system, experiment, setting), names, jnp.exp(theta)
        )
        x, _ = solve_at(replaced, ts, solver, diffrax.ForwardMode())
        return x

    def jacobian(setting):
        return jax.jacfwd(positions)(theta, setting) * weight

    return jacobian


def family_of(
    spec: FamilySpec,
    names: tuple,
    point: dict,
    solver: SolverConfig,
    derivative: str = "central",
) -> Family:
    """The `identification.design.Family` of a `FamilySpec`; drag speeds are
    searched in log scale, release times linearly. `derivative`: how its
    information is differentiated in the setting (`Family`; the default
    central difference, since every identifiable law but the sigmoid
    Coulomb has a `|v|` kink)."""
    return Family(
        name=spec.name,
        setting=spec.setting,
        unit=spec.unit,
        lower=spec.lower,
        upper=spec.upper,
        jacobian=experiment_jacobian(spec.template, names, point, solver),
        log_scale=spec.template.system == "drag",
        derivative=derivative,
    )


def _shape_key(experiment: Experiment) -> tuple:
    return (
        experiment.system,
        experiment.model,
        experiment.profile,
        tuple(sorted(experiment.known.items())),
        experiment.duration,
        experiment.sample_interval,
        experiment.noise_sd,
    )


def experiments_information(
    experiments: list, names: tuple, point: dict, solver: SolverConfig
) -> np.ndarray:
    """Fisher information (log params) of the given experiments at their own
    settings; experiments that differ only in their setting share one
    vmapped, compiled Jacobian."""
    groups: dict = {}
    for experiment in experiments:
        groups.setdefault(_shape_key(experiment), []).append(experiment)
    total = 0.0
    for members in groups.values():
        jacobian = experiment_jacobian(members[0], names, point, solver)
        settings = jnp.asarray([setting_of(e) for e in members], dtype=float)
        grams = eqx.filter_jit(jax.vmap(lambda s: (lambda j: j.T @ j)(jacobian(s))))(
            settings
        )
        total = total + np.asarray(grams).sum(0)
    return np.asarray(total)


def record_jacobians(
    chosen: list[tuple[FamilySpec, float]],
    names: tuple,
    point: dict,
    solver: SolverConfig,
) -> list[np.ndarray]:
    """The Jacobian (samples, parameters) of each chosen experiment at its
    setting, recorded for the longest length its family allows
    (`FamilySpec.durations`): what `identification.design_budget` cuts to
    length. Experiments of one family share one vmapped, compiled Jacobian."""
    out: list = [None] * len(chosen)
    by_family: dict = {}
    for index, (family, value) in enumerate(chosen):
        by_family.setdefault(family.name, (family, []))[1].append((index, value))
    for family, members in by_family.values():
        longest = replace(family.template, duration=family.durations[1])
        jacobian = experiment_jacobian(longest, names, point, solver)
        settings = jnp.asarray([value for _, value in members], dtype=float)
        jacobians = np.asarray(eqx.filter_jit(jax.vmap(jacobian))(settings))
        for (index, _), j in zip(members, jacobians):
            out[index] = j
    return out


def designed_experiments(
    chosen: list[tuple[FamilySpec, float]],
    data_folder: str = "data",
    durations: tuple | None = None,
) -> list[Experiment]:
    """`Experiment`s of a design: each family's template with its setting and
    a new name and data path (`data_folder/<name>.csv`, relative), and its
    record length from `durations` (s) where given."""
    experiments = []
    for index, (family, value) in enumerate(chosen):
        name = f"{family.name}_{index + 1}"
        template = family.template
        if template.system == "linkage":
            experiment = replace(template, name=name, release_time=float(value))
        else:
            experiment = replace(template, name=name, speed=float(value))
        if durations is not None:
            experiment = replace(experiment, duration=float(durations[index]))
        experiments.append(replace(experiment, data=Path(data_folder) / f"{name}.csv"))
    return experiments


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


def design_toml(spec: ExperimentFile, experiments: list[Experiment], title: str) -> str:
    """An `EXPERIMENTS.toml` of `experiments` that `synth` and `fit` read:
    `[initial]`, `[truth]`, `[synth]`, `[fit]` and `[solver]` of `spec`, with
    the parameters of the experiments' friction models."""
    models = sorted({e.model for e in experiments})
    parameters = [n for m in models for n in MODEL_PARAMETERS[m]]
    parameters = list(dict.fromkeys(parameters))
    lines = [f"# {line}" for line in title.splitlines()] + [""]
    lines.append("[initial]")
    lines += [f"{n} = {_toml_value(float(spec.initial[n]))}" for n in parameters]
    if spec.truth is not None:
        lines += ["", "[truth]"]
        lines += [f"{n} = {_toml_value(float(spec.truth[n]))}" for n in parameters]
    lines += ["", "[synth]", f"seed = {spec.seed}", "", "[fit]"]
    lines.append(f"params = {_toml_value(list(spec.fit_params))}")
    lines.append(f"optimizer = {_toml_value(spec.optimizer)}")
    lines.append(f"strategy = {_toml_value(spec.strategy)}")
    lines.append(f"window_samples = {spec.window_samples}")
    if spec.solver:
        lines += ["", "[solver]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in spec.solver.items()]
    for e in experiments:
        lines += ["", "[[experiment]]", f"name = {_toml_value(e.name)}"]
        lines.append(f"system = {_toml_value(e.system)}")
        lines.append(f"model = {_toml_value(e.model)}")
        lines.append(f"data = {_toml_value(Path(e.data).as_posix())}")
        if e.system == "linkage":
            lines.append(f"release_time = {_toml_value(float(e.release_time))}")
            lines.append(f"profile = {_toml_value(e.profile)}")
        else:
            lines.append(f"u = {_toml_value(float(e.speed))}")
        if e.noise_sd_given:
            lines.append(f"noise_sd = {_toml_value(float(e.noise_sd))}")
        lines.append(f"duration = {_toml_value(float(e.duration))}")
        lines.append(f"sample_interval = {_toml_value(float(e.sample_interval))}")
        if e.known:
            lines.append("[experiment.known]")
            lines += [f"{k} = {_toml_value(float(v))}" for k, v in e.known.items()]
    return "\n".join(lines) + "\n"
