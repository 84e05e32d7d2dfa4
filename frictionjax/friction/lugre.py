"""The LuGre friction model (chapter eq. 26.1-26.4, de Canudas Wit et al. 1995)."""

import math

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._base import (
    AbstractFriction,
    bristle_damping,
    bristle_stiffness,
    force_level,
    stribeck_velocity,
    viscous_coefficient,
)
from .coulomb import STANDARD_GRAVITY
from .stribeck import stribeck_curve, stribeck_exponent


class LuGre(AbstractFriction):
    """LuGre: bristle deflection `z` with a Stribeck steady state.

    `dz/dt = v - sigma0*|v|*z/g(v)`, `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)`,
    `Ff = sigma0*z + sigma1*dz/dt + sigma2*v`.

    The chapter prints `g(v)` divided by sigma0 in eq. 26.3 and divides by `g`
    in eq. 26.2; combined they give the form above (its eq. 26.4;
    docs/corrections.md, correction 4). At constant `v`,
    `z -> g(v)*sign(v)/sigma0` and `Ff` tends to the Stribeck map;
    `|z(0)| <= Fs/sigma0` implies `|z(t)| <= Fs/sigma0`.

    Args:
        sigma0: bristle stiffness, N/m.
        sigma1: bristle damping, N s/m.
        sigma2: viscous coefficient, N s/m.
        Fc: Coulomb (kinetic) level, N.
        Fs: static (stiction) level, N, `Fs >= Fc` in the usual case.
        Vs: Stribeck velocity, m/s.
        delta: Stribeck shape exponent (dimensionless, > 0); 2, the default,
            is the paper's Gaussian curve (`stribeck_curve`).

    Reference: C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky,
    "A new model for control of systems with friction", IEEE TAC 40(3), 1995.
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY)
    Fs: float | Float[Array, ""] = force_level(1.5 * 0.1 * STANDARD_GRAVITY)
    Vs: float | Float[Array, ""] = stribeck_velocity()
    delta: float | Float[Array, ""] = stribeck_exponent()
    state_size = 1

    @classmethod
    def from_damping_ratio(cls, zeta: float, mass: float = 1.0, **kwargs) -> "LuGre":
        """LuGre with `sigma1 = 2*zeta*sqrt(sigma0*mass)` (Table 26.2).

        Args:
            zeta: bristle damping ratio (dimensionless), 0.2..0.7 in the chapter.
            mass: the mass the bristles carry, kg.
            **kwargs: any other field (sigma0, sigma2, Fc, Fs, Vs, delta).
        """
        sigma0 = kwargs.pop("sigma0", 1e5)
        numbers = (zeta, sigma0, mass)
        if all(isinstance(n, float | int) for n in numbers):
            # Plain arithmetic: under jit a jnp operation would be traced.
            sigma1 = 2.0 * zeta * math.sqrt(sigma0 * mass)
        else:
            sigma1 = 2.0 * zeta * jnp.sqrt(sigma0 * mass)
        return cls(sigma0=sigma0, sigma1=sigma1, **kwargs)

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        """The Stribeck curve `g(v)`, N."""
        return stribeck_curve(v, self.Fc, self.Fs, self.Vs, self.delta)

    def state_rhs(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        return v - self.sigma0 * jnp.abs(v) * z / self.stribeck(v)

    def force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        dz = self.state_rhs(v, z)
        return self.sigma0 * z[0] + self.sigma1 * dz[0] + self.sigma2 * v

    def steady_state_force(self, v: ArrayLike) -> Float[Array, "..."]:
        """The static map `g(v)*sign(v) + sigma2*v`, N."""
        return self.stribeck(v) * jnp.sign(v) + self.sigma2 * v

    def state_scale(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.Fs / self.sigma0, dtype=float), (1,))
