"""Coulomb friction smoothed by a sigmoid (chapter eq. 26.8-26.9)."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._base import (
    AbstractFriction,
    force_level,
    sigmoid_sharpness,
    viscous_coefficient,
)

STANDARD_GRAVITY = 9.81  # m/s^2, the value Table 26.1 uses


class CoulombSigmoid(AbstractFriction):
    """Coulomb friction `Fc*sign(v)` smoothed by a logistic sigmoid.

    `Ff = Fc*(2/(1 + exp(-n*v)) - 1)`, evaluated as the identical
    `Fc*tanh(n*v/2)`, which cannot overflow for large `|n*v|`.

    Args:
        Fc: Coulomb (kinetic) friction level, N.
        n: sigmoid sharpness, s/m; the chapter uses 5000.

    Reference: Tripathi et al., eq. 26.8-26.9.
    """

    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY, closed=True)
    n: float | Float[Array, ""] = sigmoid_sharpness()
    state_size = 0

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        return self.Fc * jnp.tanh(0.5 * self.n * v)


class CoulombViscous(AbstractFriction):
    """Sigmoid-smoothed Coulomb plus viscous friction, `Fc*tanh(n*v/2) + Fv*v`.

    Args:
        Fc: Coulomb level, N.
        Fv: viscous coefficient, N s/m.
        n: sigmoid sharpness, s/m.
    """

    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY, closed=True)
    Fv: float | Float[Array, ""] = viscous_coefficient()
    n: float | Float[Array, ""] = sigmoid_sharpness()
    state_size = 0

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        return self.Fc * jnp.tanh(0.5 * self.n * v) + self.Fv * v


def coulomb_exact(v: ArrayLike, Fc: ArrayLike) -> Float[Array, "..."]:
    """The exact (set-valued at 0) Coulomb law `Fc*sign(v)`, N; 0 at `v = 0`.

    Only for plotting and for methods that handle the set-valued law.
    """
    return Fc * jnp.sign(v)
