"""The one registry of names: friction laws, release profiles and systems as
the command line, TOML files and every package built on the simulator spell
them, and how to build them with the chapter's defaults."""

from collections.abc import Callable

from jaxtyping import ArrayLike

from .forcing import AbstractForcing, ExponentialRelease, LinearRelease, SmoothRelease
from .friction import (
    AbstractFriction,
    AsymmetricCoulombViscous,
    CoulombSigmoid,
    CoulombViscous,
    Dahl,
    LuGre,
    Stribeck,
    Viscous,
)
from .systems import AbstractSystem, DragSystem, Linkage

#: Friction laws by name; their parameters are the class's fields, in order.
FRICTION_MODELS: dict[str, type[AbstractFriction]] = {
    "lugre": LuGre,
    "dahl": Dahl,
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


def friction_parameters(name: str) -> tuple[str, ...]:
    """The parameters of the friction law called `name`, in field order."""
    check_friction_name(name)
    return tuple(FRICTION_MODELS[name].__dataclass_fields__)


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
        zeta: LuGre bristle damping ratio (`sigma1 = 2*zeta*sqrt(sigma0*mass)`),
            ignored where `sigma1` is given or the model has no bristles.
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
