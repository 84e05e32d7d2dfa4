"""Kinds of system an `EXPERIMENTS.toml` can name, and what each reads.

An experiment's `system` key is `"linkage"`, `"drag"`, `"drive_train"`,
`"two_link_arm"`, `"carriage"` (the EMPS closed loop, `identification.emps`)
or a class path `"package.module:Class"` of a user's own
`frictionjax.AbstractMechanism` (importable from the TOML's folder or an
installed package). A kind builds
the system from the experiment's table: its own keys (a linkage's
`release_time`, a drag's `u`), its fields by name (`[experiment.known]`),
and its friction law (`model`); it says which parameters a fit takes by
default and which residual problem its records make.
"""

import dataclasses
import importlib
import inspect
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import equinox as eqx

from frictionjax import (
    AbstractFriction,
    AbstractMechanism,
    AbstractSystem,
    SolverConfig,
)
from frictionjax.models import (
    FRICTION_MODELS,
    RELEASE_PROFILES,
    friction_from_values,
    make_forcing,
    parameter_values,
)
from frictionjax.systems import DragSystem, DriveTrain, Linkage, TwoLinkArm

from .errors import DataError
from .fields import UnknownField, leaves, resolve, set_values
from .problems.open_loop import open_loop_problem

#: The fit's parameters where neither `[fit] params` nor `--params` says.
DEFAULT_PARAMS = ("sigma0", "sigma1", "Fs", "Vs")


def number(value, where: str, name: str) -> float:
    """`value` as a finite float; `DataError` naming `name` otherwise."""
    import math

    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"{where}: {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise DataError(f"{where}: {name} must be finite, got {value!r}")
    return value


def checked(tree, where: str):
    """`tree` after every Module in it checked again (`__check_init__` of each
    class: declared bounds and the classes' own checks), as values set by
    `eqx.tree_at` are not; `DataError` with `where` on a bad value."""

    def walk(node):
        if isinstance(node, eqx.Module):
            for cls in type(node).__mro__:
                check = cls.__dict__.get("__check_init__")
                if check is not None:
                    check(node)
            for field in dataclasses.fields(node):
                walk(getattr(node, field.name, None))
        elif isinstance(node, list | tuple):
            for child in node:
                walk(child)

    try:
        walk(tree)
    except ValueError as error:
        raise DataError(f"{where}: {error}") from None
    return tree


def flattened(table: Mapping, prefix: str = "") -> dict:
    """A TOML table of values with its sub-tables as dotted names:
    `{"motor_friction": {"Fs": 0.05}}` is `{"motor_friction.Fs": 0.05}`."""
    flat = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flattened(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def with_values(
    system, values: Mapping, where: str, skip_unknown=(), table: str | None = None
):
    """`system` with the floats named in `values` set (names as
    `identification.fields` resolves them), each checked as it is set
    (`checked`).

    Args:
        system: any system Module.
        values: `{name: float}`.
        where: the start of an error message.
        skip_unknown: names that may be absent from `system` (the friction
            parameters of other laws in a table shared by every experiment).
        table: the TOML table's name, where messages name each field
            `table.name` (`known.k`).

    Raises:
        DataError: a name `system` has not (and not in `skip_unknown`), or a
            value its declaration refuses.
    """
    values = flattened(values)
    for name, value in values.items():
        here = where if table is None else f"{where}: {table}.{name}"
        try:
            found = resolve(system, name)
        except ValueError as error:
            if isinstance(error, UnknownField) and name in skip_unknown:
                continue
            text = str(error)
            if table is not None:  # `here` names the entry already
                text = text.removeprefix(f"{name}: ")
            raise DataError(f"{here}: {text}") from None
        if len(found) != 1:
            raise DataError(f"{here}: {name} names a whole array; give its entries")
        number(value, where, name if table is None else f"{table}.{name}")
        system = checked(set_values(system, [found[0].path], [float(value)]), here)
    return system


class SystemKind:
    """How an experiment of one kind of system is read and fitted.

    Attributes:
        name: the `system` key that names it.
        keys: experiment keys of its own (besides the common ones).
        default_model: the friction law where `model` is not given (`None`:
            the class's own default law).
    """

    name: str = ""
    keys: frozenset = frozenset()
    default_model: str | None = "lugre"

    #: Kinds of one family share a file: `"open loop"` records, or the
    #: carriage's `"closed loop"`.
    family: str = "open loop"

    #: The signal whose hold-out error ranks laws where the noise is not
    #: known (`identification.compare`).
    main_signal: str = "x"

    #: The error this kind's file problems raise (a `DataError`).
    error: type = DataError

    #: How messages name the file's `[fit] params`.
    params_label: str = "[fit] params"

    def check_params(self, experiments: Sequence, names: Sequence[str], where: str):
        """Raise `error` naming the first of `names` that no experiment's
        system has, or that names fields ambiguously (checked when the file
        is read; `problems.resolve_parameters` says why)."""
        from .problems import resolve_parameters

        for name in names:
            try:
                resolve_parameters(experiments, (name,))
            except ValueError as reason:
                raise self.error(f"{where}: {reason}") from None

    def models(self) -> tuple[str, ...]:
        """The friction laws (registry names) `model` may name."""
        return tuple(name for name, law in FRICTION_MODELS.items() if law.continuous)

    def apply_known(self, system, known: Mapping, where: str):
        """`system` with the values of `[experiment.known]` set (any float
        of the system by name, `identification.fields`)."""
        return with_values(system, known, where, table="known")

    def with_model(self, experiment, model: str, initial: Mapping):
        """`experiment` with its friction law replaced by `model`'s, at the
        file's starting values (Table 26.2's where `initial` says nothing)."""
        from dataclasses import replace

        from .formats.toml import INITIAL_VALUES

        law = law_of(model, {**INITIAL_VALUES, **initial})
        system = checked(
            replace_friction(experiment.system, law), f"experiment {experiment.name!r}"
        )
        return replace(experiment, system=system, model=model)

    def compared_params(self, model: str, experiments: Sequence) -> tuple[str, ...]:
        """The parameters `compare` fits for the law `model` unless told."""
        from .compare import compared_parameters

        return compared_parameters(model)

    def head(self, record, count: int):
        """The first `count` samples of `record`."""
        return record.head(count)

    def prepared(self, experiment, raw: dict, where: str):
        """The experiment once built (a kind may read more from its record)."""
        return experiment

    def build(self, raw: dict, where: str, friction, folder: Path):
        """`(system, options)` of an experiment's table `raw`: the system
        with its friction law `friction` (`None`: its class's) and its kind's
        keys applied, before `[experiment.known]`."""
        raise NotImplementedError

    def default_params(self, experiments: Sequence) -> tuple[str, ...]:
        """The parameters a fit of these experiments takes by default."""
        return DEFAULT_PARAMS

    def problem(
        self,
        experiments: Sequence,
        params: Sequence[str],
        per_experiment: Sequence[str],
        solver: SolverConfig,
        fitting: bool = True,
    ):
        """The residual problem of `experiments` (open-loop records); where
        not `fitting` (a score, a simulation at given values), the systems
        are taken as they are."""
        return open_loop_problem(experiments, params, per_experiment, solver)

    def fit_options(self) -> dict:
        """What `identification.fit` takes for these experiments unless the
        TOML or the command line says: `{}` for the open-loop defaults."""
        return {}

    def curves(self, problem, result) -> dict:
        """`{name: (t, data, model)}` of the fit's figure."""
        return problem.curves(result.residuals)

    def fit_json(self, report) -> dict:
        """What this kind adds to a fit.json (`identification.formats.fit_json`)."""
        return {}

    def follow_up(self, report, refit) -> dict:
        """What this kind runs after a file's fit (`refit(records)` fits the
        same file on other records): nothing, for open-loop records."""
        return {}

    def scored_system(self, experiment, fit):
        """`(experiment as scored with the fit.json `fit`, the names of
        `fit.params` it took)` (`identification.score`)."""
        from .score import default_scored_system

        return default_scored_system(experiment, fit)

    def score_extras(self, experiment) -> tuple[dict, list, dict]:
        """What a score adds for this kind: table columns, notes under the
        table, and keys of `score.json`'s entry."""
        return {}, [], {}

    def read_record(self, experiment):
        """The experiment's record from its `data` file."""
        from .formats.csv import read_record

        return read_record(experiment.data, experiment.measured)


class LinkageKind(SystemKind):
    """The chapter's linkage: `release_time` (s) and `profile`."""

    name = "linkage"
    keys = frozenset({"release_time", "profile"})

    def build(self, raw, where, friction, folder):
        if "u" in raw:
            raise DataError(f"{where}: u is for drag experiments, not linkage")
        if "release_time" not in raw:
            raise DataError(f"{where}: release_time is missing (linkage)")
        release_time = number(raw["release_time"], where, "release_time")
        if not release_time > 0:
            raise DataError(f"{where}: release_time must be > 0, got {release_time!r}")
        profile = raw.get("profile", "linear")
        if profile not in RELEASE_PROFILES:
            raise DataError(
                f"{where}: profile must be one of {tuple(RELEASE_PROFILES)}, "
                f"got {profile!r}"
            )
        system = Linkage(friction=friction, forcing=make_forcing(profile, release_time))
        return system, {"release_time": release_time, "profile": profile}

    def apply_known(self, system, known, where):
        l2 = known.get("l2", known.get("cable_arm", float(system.cable_arm)))
        x0 = known.get("x0", float(system.x0))
        if all(isinstance(v, int | float) for v in (l2, x0)) and not abs(x0) < l2:
            raise DataError(
                f"{where}: known.x0 must satisfy |x0| < l2 = {l2} m, got {x0}"
            )
        return super().apply_known(system, known, where)


class DragKind(SystemKind):
    """The chapter's drag system: `u` (m/s)."""

    name = "drag"
    keys = frozenset({"u"})

    def build(self, raw, where, friction, folder):
        if "release_time" in raw or "profile" in raw:
            raise DataError(f"{where}: release_time/profile are for linkage, not drag")
        if "u" not in raw:
            raise DataError(f"{where}: u (drag speed, m/s) is missing")
        speed = number(raw["u"], where, "u")
        return DragSystem(friction=friction, speed=speed), {"u": speed}


class ClassKind(SystemKind):
    """A system class: a user's own `frictionjax.AbstractMechanism` by class
    path, or a built-in mechanism by its word (`drive_train`, `two_link_arm`)."""

    default_model = None

    def __init__(self, path: str, cls: type):
        self.name = path
        self.cls = cls

    def build(self, raw, where, friction, folder):
        if friction is not None and not issubclass(self.cls, AbstractSystem):
            try:
                fields = contact_fields(self.cls())
            except (TypeError, ValueError):  # no defaults: the next error says
                fields = []
            raise DataError(
                f"{where}: model: {self.name} has a law per contact "
                f"({', '.join(fields) or 'its contacts'}); set each one's values "
                "by path (motor_friction.Fs) in [initial] or [experiment.known], "
                "or build the system with other laws in a module of your own"
            )
        try:
            system = self.cls() if friction is None else self.cls(friction=friction)
        except (TypeError, ValueError) as error:
            raise DataError(
                f"{where}: system {self.name!r} cannot be built from its defaults: "
                f"{error}"
            ) from None
        return system, {}

    def with_model(self, experiment, model: str, initial: Mapping):
        """`experiment` with its friction law replaced by `model`'s; for a
        mechanism with a law per contact, every contact's, each from the
        values its present law shares with `model`'s, then the file's
        `[initial.<contact>]`, then the law's defaults."""
        if issubclass(self.cls, AbstractSystem):
            return super().with_model(experiment, model, initial)
        from dataclasses import replace

        system = experiment.system
        for name in contact_fields(system):
            values = parameter_values(getattr(system, name))
            prefix = f"{name}."
            values |= {
                k.removeprefix(prefix): v
                for k, v in initial.items()
                if k.startswith(prefix)
            }
            law = law_of(model, values)
            system = eqx.tree_at(lambda s, n=name: getattr(s, n), system, law)
        system = checked(system, f"experiment {experiment.name!r}")
        return replace(experiment, system=system, model=model)

    def compared_params(self, model: str, experiments: Sequence) -> tuple[str, ...]:
        names = super().compared_params(model, experiments)
        if issubclass(self.cls, AbstractSystem):
            return names
        contacts = contact_fields(experiments[0].system)
        return tuple(f"{c}.{n}" for c in contacts for n in names)


def contact_fields(system) -> list[str]:
    """The fields of `system` that hold a friction law (one per contact of a
    mechanism with several; `AbstractMechanism.contact_names`), none for a
    system that is no mechanism (the carriage's closed loop)."""
    return list(getattr(system, "contact_names", ()))


def import_class(path: str, folder: Path, where: str) -> type:
    """The class `"package.module:Class"` names, importable from `folder` (the
    TOML's) or an installed package; it must be a `frictionjax.AbstractMechanism`
    (an `AbstractSystem` for one degree of freedom).

    Raises:
        DataError: a malformed path, a module that does not import, a missing
            class or one that is not a system; one line naming `system`.
    """
    module_name, colon, class_name = path.partition(":")
    if not colon or not module_name or not class_name:
        raise DataError(
            f"{where}: system must be one of {sorted([*KINDS, 'carriage'])} or "
            f"'package.module:Class', got {path!r}"
        )
    added = str(folder.resolve())
    sys.path.insert(0, added)
    try:
        module = importlib.import_module(module_name)
    except Exception as error:  # an import of user code can raise anything
        raise DataError(
            f"{where}: system {path!r}: module {module_name!r} does not import "
            f"({type(error).__name__}: {error})"
        ) from None
    finally:
        if added in sys.path:
            sys.path.remove(added)
    cls = getattr(module, class_name, None)
    if not (inspect.isclass(cls) and issubclass(cls, AbstractMechanism)):
        raise DataError(
            f"{where}: system {path!r}: {module_name} has no frictionjax."
            f"AbstractMechanism subclass {class_name!r}"
        )
    return cls


#: The kinds named by a word.
KINDS: dict[str, SystemKind] = {
    "linkage": LinkageKind(),
    "drag": DragKind(),
    "drive_train": ClassKind("drive_train", DriveTrain),
    "two_link_arm": ClassKind("two_link_arm", TwoLinkArm),
}


def kind_of(name, folder: Path, where: str) -> SystemKind:
    """The kind the `system` key `name` names (`KINDS`, `"carriage"`, or a
    class path)."""
    if name == "carriage":
        from .emps.kind import CARRIAGE

        return CARRIAGE
    if name in KINDS:
        return KINDS[name]
    if not isinstance(name, str) or ":" not in name:
        raise DataError(
            f"{where}: system must be one of {sorted([*KINDS, 'carriage'])} or "
            f"'package.module:Class', got {name!r}"
        )
    return ClassKind(name, import_class(name, folder, where))


def law_of(model: str, initial: Mapping) -> AbstractFriction:
    """The friction law `model` with the values of `initial` that are its
    parameters (the rest its class defaults)."""
    return friction_from_values(model, initial)


def friction_field(system) -> str | None:
    """The dotted path of the (first) friction law in `system`."""
    for field in dataclasses.fields(system):
        value = getattr(system, field.name, None)
        if isinstance(value, AbstractFriction):
            return field.name
        if isinstance(value, eqx.Module):
            inner = friction_field(value)
            if inner is not None:
                return f"{field.name}.{inner}"
    return None


def replace_friction(system, law: AbstractFriction):
    """`system` with its friction law (`friction_field`) replaced by `law`."""
    path = friction_field(system)
    if path is None:
        raise ValueError(f"{type(system).__name__} has no friction law")
    keys = path.split(".")

    def where(tree):
        node = tree
        for key in keys:
            node = getattr(node, key)
        return node

    return eqx.tree_at(where, system, law)


def parameter_names(system) -> list[str]:
    """The short names of every float of `system` (for messages)."""
    return [leaf.name for leaf in leaves(system)]


__all__ = [
    "FRICTION_MODELS",
    "KINDS",
    "SystemKind",
    "kind_of",
]
