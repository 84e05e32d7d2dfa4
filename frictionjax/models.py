"""Names of friction models and systems, as the command line and TOML files
spell them, and how to build them with the chapter's defaults."""

from collections.abc import Callable

from .forcing import AbstractForcing, ExponentialRelease, LinearRelease, SmoothRelease
from .friction import (
    AbstractFriction,
    CoulombSigmoid,
    CoulombViscous,
    Dahl,
    LuGre,
    Viscous,
)

FRICTION_MODELS: dict[str, Callable[..., AbstractFriction]] = {
    "lugre": LuGre,
    "dahl": Dahl,
    "coulomb": CoulombSigmoid,
    "coulomb_viscous": CoulombViscous,
    "viscous": Viscous,
}

RELEASE_PROFILES: dict[str, Callable[[float], AbstractForcing]] = {
    "linear": lambda release_time: LinearRelease(release_time),
    "smooth": lambda release_time: SmoothRelease(release_time),
    # The exponential profile has no end; its time constant is a fifth of the
    # release time so that F has fallen below 1% of F0 by then.
    "exponential": lambda release_time: ExponentialRelease(release_time / 5.0),
}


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
    if name not in FRICTION_MODELS:
        known = ", ".join(sorted(FRICTION_MODELS))
        raise ValueError(f"model: unknown friction model {name!r} (known: {known})")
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


def make_forcing(profile: str, release_time: float) -> AbstractForcing:
    """The release profile called `profile` over `release_time` seconds."""
    if profile not in RELEASE_PROFILES:
        known = ", ".join(sorted(RELEASE_PROFILES))
        raise ValueError(f"profile: unknown release profile {profile!r} ({known})")
    return RELEASE_PROFILES[profile](release_time)
