"""The elasto-plastic friction model (Dupont et al. 2002)."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..parameters import parameter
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


def breakaway_switch(ratio: ArrayLike, elastic_ratio: ArrayLike) -> Float[Array, "..."]:
    """The C1 switch `alpha_m` of the elasto-plastic model, on `r = |z|/z_ss`.

    `0` for `r <= elastic_ratio`, `1` for `r >= 1`, and between them
    `(1 - cos(pi*s))/2` with `s = (r - elastic_ratio)/(1 - elastic_ratio)`,
    which is the paper's `sin(pi*(|z| - (z_ss + z_ba)/2)/(z_ss - z_ba))/2 + 1/2`
    divided through by `z_ss`. Its slope vanishes at both ends, so the state
    equation's Jacobian is continuous; the clip keeps every branch finite, so
    its derivatives are too.
    """
    s = jnp.clip((ratio - elastic_ratio) / (1.0 - elastic_ratio), 0.0, 1.0)
    return 0.5 * (1.0 - jnp.cos(jnp.pi * s))


class ElastoPlastic(AbstractFriction):
    """Elasto-plastic friction: LuGre whose presliding is purely elastic below
    the breakaway displacement.

    With `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)` (N), the steady bristle
    deflection `z_ss(v) = g(v)/sigma0` (m), `r = |z|/z_ss(v)` and the
    breakaway displacement `z_ba = z_ba_ratio*z_ss(v)`:

        dz/dt = v*(1 - alpha(z, v)*r)
        alpha = 0                                   if sign(v) != sign(z)
        alpha = 0                                   if r <= z_ba_ratio
        alpha = (1 - cos(pi*s))/2, s = (r - z_ba_ratio)/(1 - z_ba_ratio)
                                                    if z_ba_ratio < r < 1
        alpha = 1                                   if r >= 1
        Ff = sigma0*z + sigma1*dz/dt + sigma2*v

    Below `z_ba`, `dz/dt = v`: the contact is a spring and a force that
    oscillates below breakaway makes no net (plastic) motion, where LuGre
    creeps ("drift"). `alpha = 1` gives LuGre's state equation
    `dz/dt = v - sigma0*|v|*z/g(v)`, so at constant `v` the state reaches
    `z_ss*sign(v)` and `Ff` the Stribeck map `g(v)*sign(v) + sigma2*v`; if
    `|z(0)| <= max(Fs, Fc)/sigma0`, `|z(t)|` stays below that bound.

    The paper takes a constant `z_ba` with `0 < z_ba < z_ss(v)` for every `v`;
    here it is the fraction `z_ba_ratio` of `z_ss(v)`, which meets that
    condition for every `v` by construction and equals `z_ba_ratio*Fs/sigma0`
    at rest. The right-hand side is continuous; it has a kink at `v = 0`
    (where `alpha` jumps, times `v = 0`), as LuGre's has through `|v|`.

    Args:
        sigma0: bristle stiffness, N/m.
        sigma1: bristle damping, N s/m.
        sigma2: viscous coefficient, N s/m.
        Fc: Coulomb (kinetic) level, N.
        Fs: static (stiction) level, N.
        Vs: Stribeck velocity, m/s.
        z_ba_ratio: breakaway displacement as a fraction of `z_ss(v)`,
            dimensionless, `0 < z_ba_ratio < 1`.
        delta: Stribeck shape exponent (dimensionless, > 0; 2 is Gaussian).

    Reference: P. Dupont, V. Hayward, B. Armstrong, F. Altpeter, "Single state
    elastoplastic friction models", IEEE TAC 47(5), 2002, eq. 9-11.
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY)
    Fs: float | Float[Array, ""] = force_level(1.5 * 0.1 * STANDARD_GRAVITY)
    Vs: float | Float[Array, ""] = stribeck_velocity()
    z_ba_ratio: float | Float[Array, ""] = parameter(
        0.7, lower=0.0, upper=1.0, shape=True
    )
    delta: float | Float[Array, ""] = stribeck_exponent()
    state_size = 1

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        """The Stribeck curve `g(v)`, N."""
        return stribeck_curve(v, self.Fc, self.Fs, self.Vs, self.delta)

    def alpha(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        """The paper's `alpha(z, v)` in [0, 1] (dimensionless)."""
        ratio = self.sigma0 * jnp.abs(z) / self.stribeck(v)
        switch = breakaway_switch(ratio, self.z_ba_ratio)
        return jnp.where(v * z > 0, switch, 0.0)

    def state_rhs(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        # v*(1 - alpha*r) with r = |z|/z_ss; alpha != 0 only where
        # sign(z) = sign(v), where v*r = |v|*z/z_ss, LuGre's plastic term.
        return v - self.alpha(v, z) * self.sigma0 * jnp.abs(v) * z / self.stribeck(v)

    def force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        dz = self.state_rhs(v, z)
        return self.sigma0 * z[0] + self.sigma1 * dz[0] + self.sigma2 * v

    def steady_state_force(self, v: ArrayLike) -> Float[Array, "..."]:
        """The static map `g(v)*sign(v) + sigma2*v`, N."""
        return self.stribeck(v) * jnp.sign(v) + self.sigma2 * v

    def state_scale(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.Fs / self.sigma0, dtype=float), (1,))
