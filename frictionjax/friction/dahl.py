"""The Dahl friction model (chapter eq. 26.5-26.6)."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._base import (
    AbstractFriction,
    bristle_stiffness,
    force_level,
)
from .coulomb import STANDARD_GRAVITY


class Dahl(AbstractFriction):
    """Dahl's model: `dz/dt = v - |v|*sigma0*z/Fc`, `Ff = sigma0*z`.

    At constant velocity `z -> Fc*sign(v)/sigma0` and `Ff -> Fc*sign(v)`.

    Args:
        sigma0: bristle (pre-sliding) stiffness, N/m.
        Fc: Coulomb level, N (> 0).

    Reference: P. R. Dahl, 1968; Tripathi et al., eq. 26.5-26.6.
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY)
    state_size = 1

    def state_rhs(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        return v - jnp.abs(v) * self.sigma0 * z / self.Fc

    def force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        return self.sigma0 * z[0]

    def state_scale(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.Fc / self.sigma0, dtype=float), (1,))
