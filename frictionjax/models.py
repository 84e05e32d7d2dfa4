"""The one registry of names: friction laws, release profiles and systems as
the command line, TOML files and every package built on the simulator spell
them, and how to build them with the chapter's defaults."""

import dataclasses
import math
from collections.abc import Callable, Mapping

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import ArrayLike

from .forcing import AbstractForcing, ExponentialRelease, LinearRelease, SmoothRelease
from .friction import (
    GMS,
    AbstractFriction,
    AsymmetricCoulombViscous,
    AsymmetricSplineLuGre,
    CoulombSigmoid,
    CoulombViscous,
    Dahl,
    ElastoPlastic,
    GreyBoxLuGre,
    LuGre,
    SplineLuGre,
    Stribeck,
    Viscous,
)
from .parameters import is_shape_parameter
from .systems import AbstractSystem, DragSystem, Linkage

#: Friction laws by name; their parameters are the class's float fields, in
#: order (`friction_parameters`).
FRICTION_MODELS: dict[str, type[AbstractFriction]] = {
    "lugre": LuGre,
    "dahl": Dahl,
    "elastoplastic": ElastoPlastic,
    "gms": GMS,
    "spline_lugre": SplineLuGre,
    "spline_lugre_asymmetric": AsymmetricSplineLuGre,
    "greybox_lugre": GreyBoxLuGre,
    "coulomb": CoulombSigmoid,
    "coulomb_viscous": CoulombViscous,
    "coulomb_viscous_asymmetric": AsymmetricCoulombViscous,
    "stribeck": Stribeck,
    "viscous": Viscous,
}

#: Release profiles of the linkage by name, each built from a release time T
#: (s, a float or a JAX scalar).
RELEASE_PROFILES: dict[str, Callable[[ArrayLike], AbstractForcing]] = {
    "linear": lambda release_time: LinearRelease(release_time),
    "smooth": lambda release_time: SmoothRelease(release_time),
    # The exponential profile has no end; its time constant is a fifth of the
    # release time so that F has fallen below 1% of F0 by then.
    "exponential": lambda release_time: ExponentialRelease(release_time / 5.0),
}

#: Systems by name.
SYSTEMS: dict[str, type[AbstractSystem]] = {"linkage": Linkage, "drag": DragSystem}

#: Each system's fields that a user may set, by their short names (the
#: chapter's tables) and by their field names.
SYSTEM_FIELDS: dict[str, dict[str, str]] = {
    "linkage": {
        "m": "mass",
        "I": "inertia",
        "l1": "pedal_arm",
        "l2": "cable_arm",
        "k": "stiffness",
        "x0": "x0",
    },
    "drag": {"m": "mass", "k": "stiffness", "x0": "x0"},
}


def _field_default(cls: type[AbstractFriction], field: dataclasses.Field):
    """The class default of `field` (built where it has a default factory)."""
    default = (
        field.default
        if field.default is not dataclasses.MISSING
        else field.default_factory()
    )
    if isinstance(default, eqx.Module) or np.ndim(default) == 0:
        return default
    return jnp.asarray(default, dtype=float)


def _entries(value) -> tuple[jnp.ndarray, Callable]:
    """The float entries of a field's value (an array of any shape, or a
    Module such as an `eqx.nn.MLP`, by its inexact arrays) as one flat array,
    and the function that puts a flat array back in its place."""
    arrays, structure = eqx.partition(value, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(arrays)
    return flat, lambda entries: eqx.combine(unravel(entries), structure)


def _parameter_fields(
    cls: type[AbstractFriction], shape: bool = True
) -> list[tuple[str, int | None]]:
    """`(field, length)` of each parameter field of `cls`: `length` is `None`
    for a scalar, the number of entries of the default otherwise (an array
    such as GMS's `k`, `alpha` or a spline's `increments`; a network such as
    the grey-box `correction`, by its weights and biases in
    `jax.flatten_util.ravel_pytree` order). Static fields (GMS's
    `n_elements`, a spline's `knots`) are structure, not parameters; shape
    parameters (`frictionjax.friction.is_shape_parameter`) only if `shape`."""
    out = []
    for field in dataclasses.fields(cls):
        if field.metadata.get("static", False):
            continue
        if not shape and is_shape_parameter(field):
            continue
        default = _field_default(cls, field)
        if isinstance(default, eqx.Module) or np.ndim(default) > 0:
            out.append((field.name, int(_entries(default)[0].size)))
        else:
            out.append((field.name, None))
    return out


def _element_name(field: str, index: int) -> str:
    return f"{field}_{index + 1}"


def _split_element(name: str) -> tuple[str, int] | None:
    """`(field, k)` where `name` is written `field_k` (`_element_name`),
    else `None`."""
    field, _, index = name.rpartition("_")
    return (field, int(index)) if field and index.isdigit() else None


def may_be_parameter(model: str, name: str) -> bool:
    """Whether `name` can be a parameter of the law called `model` (one of
    its fields, or an entry `field_k` of one), from its fields alone: no
    default is built (the grey-box law's is a network)."""
    fields = {field.name for field in dataclasses.fields(FRICTION_MODELS[model])}
    element = _split_element(name)
    return name in fields or (element is not None and element[0] in fields)


def friction_parameters(name: str, shape: bool = True) -> tuple[str, ...]:
    """The parameters of the friction law called `name`, in field order.

    A scalar field is one parameter under its own name; an array or network
    field is one parameter per entry of the class default, `k_1, k_2, ...`
    (numbered from 1, in row-major order), so every parameter is one float
    for the TOML files and the fits.
    With `shape=False`, the law's shape parameters (Stribeck exponent,
    breakaway and stick ratios, sigmoid sharpness: those a fit holds unless
    named) are left out.
    """
    check_friction_name(name)
    names = []
    for field, length in _parameter_fields(FRICTION_MODELS[name], shape):
        if length is None:
            names.append(field)
        else:
            names += [_element_name(field, i) for i in range(length)]
    return tuple(names)


def default_parameters(name: str) -> dict[str, float]:
    """The class defaults of the law called `name`'s parameters, by the
    names of `friction_parameters` (floats; no model is built)."""
    check_friction_name(name)
    cls = FRICTION_MODELS[name]
    values = {}
    for field in dataclasses.fields(cls):
        if field.metadata.get("static", False):
            continue
        default = _field_default(cls, field)
        if isinstance(default, eqx.Module) or np.ndim(default) > 0:
            flat = np.asarray(_entries(default)[0], dtype=float)
            for i, entry in enumerate(flat):
                values[_element_name(field.name, i)] = float(entry)
        else:
            values[field.name] = float(default)
    return values


def parameter_values(friction: AbstractFriction) -> dict[str, float]:
    """Every parameter of `friction` by the names of `friction_parameters`
    (floats): the inverse of `friction_from_values`, what a fit.json holds."""
    values = {}
    for field, length in _parameter_fields(type(friction)):
        value = getattr(friction, field)
        if length is None:
            values[field] = float(value)
            continue
        flat = np.asarray(_entries(value)[0], dtype=float)
        for i, entry in enumerate(flat):
            values[_element_name(field, i)] = float(entry)
    return values


def friction_from_values(
    name: str, values: Mapping[str, ArrayLike]
) -> AbstractFriction:
    """The law called `name` with the parameters `values` holds (by the names
    of `friction_parameters`; floats or JAX scalars) and the class defaults
    for the others. An array or network field is taken from `values` only if
    every one of its entries is there."""
    check_friction_name(name)
    cls = FRICTION_MODELS[name]
    fields = {}
    for field, length in _parameter_fields(cls):
        if length is None:
            if field in values:
                value = values[field]
                # A Python number goes to the field's converter as it is: a
                # Stribeck exponent of 2 stays static (`stribeck_exponent`).
                if not isinstance(value, int | float):
                    value = jnp.asarray(value, dtype=float)
                fields[field] = value
            continue
        entries = [_element_name(field, i) for i in range(length)]
        if all(entry in values for entry in entries):
            flat = jnp.stack(
                [jnp.asarray(values[entry], dtype=float) for entry in entries]
            )
            default = _field_default(cls, cls.__dataclass_fields__[field])
            fields[field] = _entries(default)[1](flat)
    return cls(**fields)


def replace_parameters(friction: AbstractFriction, names, values) -> AbstractFriction:
    """`friction` with the parameters `names` (as `friction_parameters` spells
    them) set to `values[i]` (floats or JAX scalars; traced values are fine)."""
    known = {field for field, _ in _parameter_fields(type(friction))}
    scalars: dict[str, ArrayLike] = {}
    flats: dict[str, jnp.ndarray] = {}
    for i, name in enumerate(names):
        value = getattr(friction, name, None) if name in known else None
        if value is not None and not isinstance(value, eqx.Module):
            if jnp.ndim(value) == 0:
                scalars[name] = jnp.asarray(values[i], dtype=float)
                continue
        element = _split_element(name)
        if element is None or element[0] not in known:
            raise ValueError(f"{name}: not a parameter of {type(friction).__name__}")
        field, index = element
        current = flats.get(field)
        if current is None:
            current = _entries(getattr(friction, field))[0]
        flats[field] = current.at[index - 1].set(values[i])
    updates = dict(scalars)
    for field, flat in flats.items():
        updates[field] = _entries(getattr(friction, field))[1](flat)
    fields = tuple(updates)
    return eqx.tree_at(
        lambda law: tuple(getattr(law, field) for field in fields),
        friction,
        replace=tuple(updates[field] for field in fields),
    )


def check_friction_name(name: str) -> None:
    """Raise `ValueError` naming the field `model` if `name` is unknown."""
    if name not in FRICTION_MODELS:
        known = ", ".join(sorted(FRICTION_MODELS))
        raise ValueError(f"model: unknown friction model {name!r} (known: {known})")


def make_friction(
    name: str, zeta: float = 0.5, mass: float = 1.0, **fields
) -> AbstractFriction:
    """Build the friction model called `name` with Table 26.1/26.2 defaults.

    Args:
        name: one of `FRICTION_MODELS`.
        zeta: bristle damping ratio of LuGre and the elasto-plastic law
            (`sigma1 = 2*zeta*sqrt(sigma0*mass)`), ignored where `sigma1` is
            given or the model has no `sigma0`.
        mass: the mass the bristles carry, kg.
        **fields: parameter overrides.

    Raises:
        ValueError: an unknown model or a field the model does not have.
    """
    check_friction_name(name)
    cls = FRICTION_MODELS[name]
    allowed = set(cls.__dataclass_fields__)
    unknown = set(fields) - allowed
    if unknown:
        raise ValueError(
            f"{sorted(unknown)[0]}: not a parameter of {name} "
            f"(it has {', '.join(sorted(allowed))})"
        )
    if cls is LuGre and "sigma1" not in fields:
        return LuGre.from_damping_ratio(zeta, mass=mass, **fields)
    if cls is ElastoPlastic and "sigma1" not in fields:
        sigma0 = fields.get("sigma0", 1e5)
        fields["sigma1"] = 2.0 * zeta * math.sqrt(float(sigma0) * mass)
    return cls(**fields)


def make_forcing(profile: str, release_time: ArrayLike) -> AbstractForcing:
    """The release profile called `profile` over `release_time` seconds (a
    float or a JAX scalar, so a traced release time builds the same profile).

    Raises:
        ValueError: an unknown profile (the message names the field `profile`).
    """
    if profile not in RELEASE_PROFILES:
        known = ", ".join(sorted(RELEASE_PROFILES))
        raise ValueError(f"profile: unknown release profile {profile!r} ({known})")
    return RELEASE_PROFILES[profile](release_time)
