"""Viscous friction."""

from jaxtyping import Array, ArrayLike, Float

from ._base import (
    AbstractFriction,
    viscous_coefficient,
)


class Viscous(AbstractFriction):
    """Linear viscous friction `Ff = sigma2*v`.

    Args:
        sigma2: viscous coefficient, N s/m.
    """

    sigma2: float | Float[Array, ""] = viscous_coefficient()
    state_size = 0

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        return self.sigma2 * v
