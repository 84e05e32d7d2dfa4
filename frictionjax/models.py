"""The one registry of names: friction laws, release profiles and systems as
the command line, TOML files and every package built on the simulator spell
them, and how to build them with the chapter's defaults."""

import dataclasses
import math
from collections.abc import Callable, Mapping

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from .forcing import AbstractForcing, ExponentialRelease, LinearRelease, SmoothRelease
from .friction import (
    GMS,
    AbstractFriction,
    AsymmetricCoulombViscous,
    CoulombSigmoid,
    CoulombViscous,
    Dahl,
    ElastoPlastic,
    LuGre,
    Stribeck,
    Viscous,
)
from .friction._base import is_shape_parameter
from .systems import AbstractSystem, DragSystem, Linkage

#: Friction laws by name; their parameters are the class's float fields, in
#: order (`friction_parameters`).
FRICTION_MODELS: dict[str, type[AbstractFriction]] = {
    "lugre": LuGre,
    "dahl": Dahl,
    "elastoplastic": ElastoPlastic,
    "gms": GMS,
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


def _parameter_fields(
    cls: type[AbstractFriction], shape: bool = True
) -> list[tuple[str, int | None]]:
    """`(field, length)` of each parameter field of `cls`: `length` is `None`
    for a scalar, the default's length for an array (GMS's `k`, `alpha`).
    Static fields (GMS's `n_elements`) are structure, not parameters; shape
    parameters (`frictionjax.friction.is_shape_parameter`) only if `shape`."""
    out = []
    for field in dataclasses.fields(cls):
        if field.metadata.get("static", False):
            continue
        if not shape and is_shape_parameter(field):
            continue
        dims = np.shape(field.default)
        out.append((field.name, dims[0] if len(dims) == 1 else None))
    return out


def _element_name(field: str, index: int) -> str:
    return f"{field}_{index + 1}"


def friction_parameters(name: str, shape: bool = True) -> tuple[str, ...]:
    """The parameters of the friction law called `name`, in field order.

    A scalar field is one parameter under its own name; an array field is one
    parameter per entry of the class default, `k_1, k_2, ...` (numbered from
    1), so every parameter is one float for the TOML files and the fits.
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
    values = {}
    for field in dataclasses.fields(FRICTION_MODELS[name]):
        if field.metadata.get("static", False):
            continue
        default = np.asarray(field.default, dtype=float)
        if default.ndim == 1:
            for i, entry in enumerate(default):
                values[_element_name(field.name, i)] = float(entry)
        else:
            values[field.name] = float(default)
    return values


def friction_from_values(
    name: str, values: Mapping[str, ArrayLike]
) -> AbstractFriction:
    """The law called `name` with the parameters `values` holds (by the names
    of `friction_parameters`; floats or JAX scalars) and the class defaults
    for the others. An array field is taken from `values` only if every one
    of its entries is there."""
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
            fields[field] = jnp.stack(
                [jnp.asarray(values[entry], dtype=float) for entry in entries]
            )
    return cls(**fields)


def replace_parameters(friction: AbstractFriction, names, values) -> AbstractFriction:
    """`friction` with the parameters `names` (as `friction_parameters` spells
    them) set to `values[i]` (floats or JAX scalars; traced values are fine)."""
    known = {field for field, _ in _parameter_fields(type(friction))}
    updates: dict[str, ArrayLike] = {}
    for i, name in enumerate(names):
        if name in known and jnp.ndim(getattr(friction, name)) == 0:
            updates[name] = jnp.asarray(values[i], dtype=float)
            continue
        field, _, index = name.rpartition("_")
        if field not in known or not index.isdigit():
            raise ValueError(f"{name}: not a parameter of {type(friction).__name__}")
        current = updates.get(field, getattr(friction, field))
        updates[field] = (
            jnp.asarray(current, dtype=float).at[int(index) - 1].set(values[i])
        )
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
