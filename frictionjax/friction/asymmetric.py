"""Coulomb plus viscous friction with different levels for each direction."""

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._base import (
    AbstractFriction,
    force_level,
    sigmoid_sharpness,
    viscous_coefficient,
)


class AsymmetricCoulombViscous(AbstractFriction):
    """Coulomb + viscous friction whose levels depend on the sliding direction.

    For `v > 0` the law is `Fc_pos + Fv_pos*v`, for `v < 0` it is
    `-Fc_neg + Fv_neg*v`. The two branches are blended by the logistic weight
    `h(v) = (1 + tanh(n*v/2))/2`:

        Ff = h(v)*(Fc_pos + Fv_pos*v) + (1 - h(v))*(-Fc_neg + Fv_neg*v)

    which is `CoulombViscous` exactly when `Fc_pos = Fc_neg` and
    `Fv_pos = Fv_neg`. Ball-screw drives show this asymmetry (the EMPS
    benchmark's reference model has Fv+ = 167, Fv- = 240 N s/m).

    Args:
        Fc_pos: Coulomb level for positive velocity, N.
        Fc_neg: Coulomb level for negative velocity, N (a magnitude, >= 0).
        Fv_pos: viscous coefficient for positive velocity, N s/m.
        Fv_neg: viscous coefficient for negative velocity, N s/m.
        n: sigmoid sharpness, s/m.

    Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models
    of EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
    """

    direction_dependent: ClassVar[bool] = True

    Fc_pos: float | Float[Array, ""] = force_level(20.0, closed=True)
    Fc_neg: float | Float[Array, ""] = force_level(20.0, closed=True)
    Fv_pos: float | Float[Array, ""] = viscous_coefficient(200.0)
    Fv_neg: float | Float[Array, ""] = viscous_coefficient(200.0)
    n: float | Float[Array, ""] = sigmoid_sharpness()
    state_size = 0

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        weight = 0.5 * (1.0 + jnp.tanh(0.5 * self.n * v))
        positive = self.Fc_pos + self.Fv_pos * v
        negative = -self.Fc_neg + self.Fv_neg * v
        return weight * positive + (1.0 - weight) * negative
