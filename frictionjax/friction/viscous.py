"""Viscous friction."""

from jaxtyping import Array, ArrayLike, Float

from ._base import AbstractFriction, check_positive_or_zero, parameter


class Viscous(AbstractFriction):
    """Linear viscous friction `Ff = sigma2*v`.

    Args:
        sigma2: viscous coefficient, N s/m.
    """

    sigma2: float | Float[Array, ""] = parameter(0.04)
    state_size = 0

    def __check_init__(self):
        check_positive_or_zero("sigma2", self.sigma2)

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        return self.sigma2 * v
