"""The Stribeck static friction map (steady-state LuGre)."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._base import AbstractFriction, check_positive, check_positive_or_zero, parameter
from .coulomb import STANDARD_GRAVITY


def stribeck_curve(v: ArrayLike, Fc: ArrayLike, Fs: ArrayLike, Vs: ArrayLike):
    """`g(v) = Fc + (Fs - Fc)*exp(-(v/Vs)^2)`, N (de Canudas Wit et al. 1995)."""
    return Fc + (Fs - Fc) * jnp.exp(-jnp.square(v / Vs))


class Stribeck(AbstractFriction):
    """Static Stribeck map `Ff = g(v)*sign(v) + sigma2*v` (no internal state).

    Discontinuous at `v = 0`; meant for plotting, steady-state checks and
    methods that handle the set-valued law, not for stiff ODE integration.

    Args:
        Fc: Coulomb level, N. Fs: static level, N. Vs: Stribeck velocity, m/s.
        sigma2: viscous coefficient, N s/m.
    """

    Fc: float | Float[Array, ""] = parameter(0.1 * STANDARD_GRAVITY)
    Fs: float | Float[Array, ""] = parameter(1.5 * 0.1 * STANDARD_GRAVITY)
    Vs: float | Float[Array, ""] = parameter(0.01)
    sigma2: float | Float[Array, ""] = parameter(0.04)
    state_size = 0

    def __check_init__(self):
        check_positive_or_zero("Fc", self.Fc)
        check_positive_or_zero("Fs", self.Fs)
        check_positive("Vs", self.Vs)
        check_positive_or_zero("sigma2", self.sigma2)

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        g = stribeck_curve(v, self.Fc, self.Fs, self.Vs)
        return g * jnp.sign(v) + self.sigma2 * v
