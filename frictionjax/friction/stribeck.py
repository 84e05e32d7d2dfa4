"""The Stribeck static friction map (steady-state LuGre)."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..parameters import (
    INFO,
    KEEP_NUMBER,
    SHAPE,
    ParameterInfo,
    to_float_array,
)
from ._base import (
    AbstractFriction,
    force_level,
    stribeck_velocity,
    viscous_coefficient,
)
from .coulomb import STANDARD_GRAVITY

#: The exponent of de Canudas Wit et al.'s Gaussian Stribeck curve.
GAUSSIAN_EXPONENT = 2.0


def _to_exponent(value):
    # The Python number 2 stays a Python float: `eqx.filter_jit` holds it
    # static, so `stribeck_curve` evaluates the Gaussian curve as a square
    # (the general power made the chapter sweep 18 % slower). Any other
    # value, and any array (2.0 included), is a float64 array: a parameter
    # that `jax.grad` and the fits reach.
    if type(value) in (int, float) and value == GAUSSIAN_EXPONENT:
        return GAUSSIAN_EXPONENT
    return to_float_array(value)


def stribeck_exponent():
    """The field of a Stribeck shape exponent `delta` (dimensionless, > 0),
    default 2. The Python number 2 is held static (the Gaussian curve, as a
    square); give `jnp.asarray(2.0)` to fit `delta` from there."""
    return eqx.field(
        default=GAUSSIAN_EXPONENT,
        converter=_to_exponent,
        metadata={
            SHAPE: True,
            INFO: ParameterInfo(lower=0.0, shape=True),
            KEEP_NUMBER: True,
        },
    )


def is_gaussian_exponent(delta) -> bool:
    """True where `delta` is the static Python float 2 (`stribeck_exponent`)."""
    return type(delta) is float and delta == GAUSSIAN_EXPONENT


def stribeck_curve(
    v: ArrayLike, Fc: ArrayLike, Fs: ArrayLike, Vs: ArrayLike, delta: ArrayLike = 2.0
):
    """The generalized Stribeck curve `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)`, N.

    `delta = 2` (the default) is de Canudas Wit et al.'s Gaussian curve
    `exp(-(v/Vs)^2)`; Armstrong-Helouvry's survey reports exponents from
    about 0.5 to 2 in experiments.

    Args:
        v: sliding velocity, m/s.
        Fc: Coulomb level, N. Fs: static level, N. Vs: Stribeck velocity, m/s.
        delta: Stribeck shape exponent (dimensionless, > 0).

    `delta` as the Python number 2 (the default, and the friction laws'
    default: `stribeck_exponent`) is a compile-time constant and the curve is
    the square of the chapter; an array `delta` (a fitted one, say) goes
    through the general power, whose derivative with respect to `delta` is
    `-(Fs - Fc)*exp(-|x|^delta)*|x|^delta*log|x|`, `x = v/Vs`.

    `|x|^delta` is evaluated as 0 at `x = 0` with the zero kept out of `log`, so
    its derivatives with respect to `delta` (`|x|^delta*log|x|`, whose limit is
    0) and to `v` are finite there.

    Reference: B. Armstrong-Helouvry, P. Dupont, C. Canudas de Wit, "A survey
    of models, analysis tools and compensation methods for the control of
    machines with friction", Automatica 30(7), 1994.
    """
    if is_gaussian_exponent(delta):
        return Fc + (Fs - Fc) * jnp.exp(-jnp.square(v / Vs))
    ratio = jnp.abs(v / Vs)
    at_zero = ratio == 0
    # Double where: the unused branch must be finite too, or its derivative
    # (log 0 = -inf, times 0) turns into NaN.
    safe = jnp.where(at_zero, 1.0, ratio)
    power = jnp.where(at_zero, 0.0, jnp.power(safe, delta))
    return Fc + (Fs - Fc) * jnp.exp(-power)


class Stribeck(AbstractFriction):
    """Static Stribeck map `Ff = g(v)*sign(v) + sigma2*v` (no internal state).

    `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)` (`stribeck_curve`).
    Discontinuous at `v = 0`; meant for plotting, steady-state checks and
    methods that handle the set-valued law, not for stiff ODE integration.

    Args:
        Fc: Coulomb level, N. Fs: static level, N. Vs: Stribeck velocity, m/s.
        sigma2: viscous coefficient, N s/m.
        delta: Stribeck shape exponent (dimensionless, > 0; 2 is the Gaussian
            curve of de Canudas Wit et al. 1995).
    """

    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY, closed=True)
    Fs: float | Float[Array, ""] = force_level(
        1.5 * 0.1 * STANDARD_GRAVITY, closed=True
    )
    Vs: float | Float[Array, ""] = stribeck_velocity()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    delta: float | Float[Array, ""] = stribeck_exponent()
    state_size = 0
    continuous = False

    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        del z
        g = stribeck_curve(v, self.Fc, self.Fs, self.Vs, self.delta)
        return g * jnp.sign(v) + self.sigma2 * v
