"""Experiment families of an `EXPERIMENTS.toml` for `identification.design`:
the `[design]` table, the Jacobian of an experiment at a setting, and the
TOML of a chosen design.

A family is a template experiment of the file with one continuous setting
free within bounds: a linkage's `release_time` (s), a drag's `u` (m/s), or
any float of a system named by `setting` (a user's own mechanism's input
amplitude, say; `identification.fields`).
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

    [[design.family]]
    name = "amplitude"
    template = "slow_sine"
    setting = "amplitude"       # any float of the template's system, by name
    bounds = [0.2, 2.0]         # and its bounds, in its unit
"""

import math
from dataclasses import dataclass, replace
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from frictionjax import SolverConfig
from frictionjax.models import make_forcing

from ..errors import DataError
from ..experiment import Experiment
from ..fields import UnknownField, resolve, set_values
from ..formats.toml import ExperimentFile
from ..kinds import with_values
from ..observables import Observable
from ..problems.open_loop import solve_record
from ..synth import sample_grid
from .criteria import Family

#: The setting of each chapter system: TOML key, unit.
SETTINGS = {"linkage": ("release_time", "s"), "drag": ("u", "m/s")}

#: Default bounds of each chapter system's setting where `[design]` gives
#: none: release times 0.05-2 s (the chapter sweeps 0.1-2 s), drag speeds
#: 2 mm/s to 0.2 m/s (the joint example drags at 5 mm/s to 0.1 m/s).
DEFAULT_BOUNDS = {"linkage": (0.05, 2.0), "drag": (0.002, 0.2)}


@dataclass(frozen=True)
class FamilySpec:
    """A family as the TOML gives it.

    Attributes:
        name: the name `--families` selects.
        template: the experiment whose every key but the setting is copied.
        lower, upper: bounds of the setting (in its unit).
        duration_bounds: bounds of the record length, s (`None`: default).
        field: the setting's field name for a setting named by `setting`
            (`None`: the chapter system's own key).
    """

    name: str
    template: Experiment
    lower: float
    upper: float
    duration_bounds: tuple[float, float] | None = None
    field: str | None = None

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
        """The setting's name (`release_time`, `u`, or the field's)."""
        if self.field is not None:
            return self.field
        return SETTINGS[self.template.kind][0]

    @property
    def unit(self) -> str:
        """Unit of the setting."""
        if self.field is not None:
            leaf = resolve(self.template.system, self.field)[0]
            return leaf.unit or ""
        return SETTINGS[self.template.kind][1]

    @property
    def log_scale(self) -> bool:
        """Search the setting in log scale (drag speeds; a field with a
        positive lower bound)."""
        return self.template.kind == "drag" or (
            self.field is not None and self.lower > 0
        )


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


def _check_designable(experiment: Experiment, where: str) -> None:
    kind = experiment.options["kind"]
    if kind.family != "open loop":
        raise DataError(
            f"{where}: design chooses open-loop experiments to record; a "
            f"{kind.name} experiment's input is its recorded reference, which no "
            "setting of the file moves"
        )


def design_families(spec: ExperimentFile) -> list[FamilySpec]:
    """The families of `spec`: its `[[design.family]]` tables, or one per
    chapter system of the file (see the module docstring).

    Raises:
        DataError: a bad `[design]` table, naming the family and key; a
            file without families (a user's system needs its own).
    """
    raw = spec.raw.get("design")
    by_name = {e.name: e for e in spec.experiments}
    where = f"{spec.path}: [design]"
    if raw is None:
        families, seen = [], set()
        for experiment in spec.experiments:
            _check_designable(experiment, where)
            if experiment.kind in seen:
                continue
            seen.add(experiment.kind)
            if experiment.kind not in DEFAULT_BOUNDS:
                raise DataError(
                    f"{where}: experiment {experiment.name!r} ({experiment.kind}) "
                    "has no default design setting: give [[design.family]] "
                    "tables with setting = ... and bounds = [lower, upper]"
                )
            lower, upper = DEFAULT_BOUNDS[experiment.kind]
            families.append(FamilySpec(experiment.kind, experiment, lower, upper))
        return families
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
        _check_designable(experiment, here)
        field = table.get("setting")
        if field is not None:
            if not isinstance(field, str):
                raise DataError(f"{here}: setting must be a field name")
            try:
                found = resolve(experiment.system, field)
            except ValueError as error:
                raise DataError(f"{here}: setting: {error}") from None
            if len(found) != 1:
                raise DataError(f"{here}: setting: {field} names a whole array")
            key = "bounds"
        elif experiment.kind in SETTINGS:
            key = SETTINGS[experiment.kind][0]
        else:
            raise DataError(
                f"{here}: setting is missing (the field of {experiment.kind} "
                "that the design moves)"
            )
        allowed = {"name", "template", key, "duration"} | (
            {"setting"} if field is not None else set()
        )
        for other in table:
            if other not in allowed:
                raise DataError(
                    f"{here}: unknown key {other!r} (allowed: "
                    f"{', '.join(sorted(allowed))})"
                )
        if key in table:
            lower, upper = _bounds(table[key], here, key)
        elif field is None:
            lower, upper = DEFAULT_BOUNDS[experiment.kind]
        else:
            raise DataError(f"{here}: bounds = [lower, upper] of {field} is missing")
        durations = None
        if "duration" in table:
            durations = _bounds(table["duration"], here, "duration")
            shortest = shortest_record(experiment)
            if durations[0] < shortest * (1 - 1e-12):
                raise DataError(
                    f"{here}: duration lower bound must allow the 10 samples "
                    f"a record needs, at least {shortest!r} s, got {durations[0]!r}"
                )
        families.append(FamilySpec(name, experiment, lower, upper, durations, field))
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


def setting_of(experiment: Experiment, field: str | None = None) -> float:
    """The experiment's own setting (release time, s, drag speed, m/s, or
    the value of `field`)."""
    if field is not None:
        return resolve(experiment.system, field)[0].path.value(experiment.system)
    if experiment.kind == "linkage":
        return experiment.options["release_time"]
    return experiment.options["u"]


def _with_setting(system, experiment: Experiment, setting, field=None):
    """`system` with its setting `setting` (traceable)."""
    if field is not None:
        path = resolve(system, field)[0].path
        return set_values(system, [path], [setting])
    if experiment.kind == "linkage":
        forcing = make_forcing(experiment.options["profile"], setting)
        return eqx.tree_at(lambda s: s.forcing, system, forcing)
    if experiment.kind == "drag":
        return eqx.tree_at(lambda s: s.speed, system, setting)
    return system  # a user's system without a setting: as it is


def _at_point(experiment: Experiment, point: dict):
    """The experiment's system with the values of `point` it has set."""
    return with_values(
        experiment.system, point, f"experiment {experiment.name!r}", set(point)
    )


def experiment_jacobian(
    experiment: Experiment,
    names: tuple,
    point: dict,
    solver: SolverConfig,
    field: str | None = None,
):
    """`setting -> J`: the Jacobian (samples, parameters) of `experiment`'s
    weighted residuals with respect to the coordinates of `names`
    (`identification.transforms`: log of a positive parameter) at `point`
    (values by name; the system's own elsewhere), with its setting replaced;
    forward mode through the solver on the `synth` sample grid (`duration`,
    `sample_interval`), the first measured signal."""
    ts = jnp.asarray(sample_grid(experiment))
    system = _at_point(experiment, point)
    leaves = []
    for name in names:
        try:
            leaves.append(resolve(system, name)[0])
        except UnknownField as error:
            raise DataError(f"experiment {experiment.name!r}: {error}") from None
    paths = [leaf.path for leaf in leaves]
    theta = jnp.asarray(
        [leaf.transform.to_theta(leaf.path.value(system)) for leaf in leaves]
    )
    weight = 1.0 / experiment.noise_sd[0]
    observables = (Observable(experiment.measured[0]),)

    def signal(theta, setting):
        values = [leaf.transform.to_value(theta[i]) for i, leaf in enumerate(leaves)]
        replaced = set_values(
            _with_setting(system, experiment, setting, field), paths, values
        )
        out, _ = solve_record(replaced, ts, observables, solver, diffrax.ForwardMode())
        return out[:, 0]

    def jacobian(setting):
        return jax.jacfwd(signal)(theta, setting) * weight

    return jacobian


def family_of(
    spec: FamilySpec,
    names: tuple,
    point: dict,
    solver: SolverConfig,
    derivative: str = "central",
) -> Family:
    """The `identification.design.Family` of a `FamilySpec`; drag speeds (and
    fields with a positive lower bound) are searched in log scale, release
    times linearly. `derivative`: how its information is differentiated in
    the setting (`Family`; the default central difference, since every
    identifiable law but the sigmoid Coulomb has a `|v|` kink)."""
    return Family(
        name=spec.name,
        setting=spec.setting,
        unit=spec.unit,
        lower=spec.lower,
        upper=spec.upper,
        jacobian=experiment_jacobian(spec.template, names, point, solver, spec.field),
        log_scale=spec.log_scale,
        derivative=derivative,
    )


def _shape_key(experiment: Experiment) -> tuple:
    skip = ("kind", "release_time", "u")
    options = {k: v for k, v in experiment.options.items() if k not in skip}
    return (
        experiment.kind,
        experiment.model,
        tuple(sorted((k, repr(v)) for k, v in options.items())),
        experiment.duration,
        experiment.sample_interval,
        experiment.noise_sd,
    )


def experiments_information(
    experiments: list, names: tuple, point: dict, solver: SolverConfig
) -> np.ndarray:
    """Fisher information (the fit's coordinates) of the given experiments
    at their own settings; chapter experiments that differ only in their
    setting share one vmapped, compiled Jacobian."""
    groups: dict = {}
    for experiment in experiments:
        if experiment.kind in SETTINGS:
            key = _shape_key(experiment)
        else:
            key = ("own", experiment.name)
        groups.setdefault(key, []).append(experiment)
    total = 0.0
    for members in groups.values():
        jacobian = experiment_jacobian(members[0], names, point, solver)
        if members[0].kind not in SETTINGS:
            # a user's system at its own values: no setting to vary
            j = np.asarray(eqx.filter_jit(jacobian)(jnp.asarray(0.0)))
            total = total + j.T @ j
            continue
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
        jacobian = experiment_jacobian(longest, names, point, solver, family.field)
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
        experiment = with_setting(family, float(value), name)
        if durations is not None:
            experiment = replace(experiment, duration=float(durations[index]))
        experiments.append(replace(experiment, data=Path(data_folder) / f"{name}.csv"))
    return experiments


def with_setting(family: FamilySpec, value: float, name: str) -> Experiment:
    """The family's template as an experiment of its own at the setting
    `value`, called `name`."""
    template = family.template
    system = _with_setting(template.system, template, value, family.field)
    options = dict(template.options)
    if family.field is not None:
        options["known"] = {**options.get("known", {}), family.field: value}
    else:
        options[family.setting] = value
    return replace(template, name=name, system=system, options=options)
