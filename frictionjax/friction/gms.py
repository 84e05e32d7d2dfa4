"""The generalized Maxwell-slip (GMS) friction model (Al-Bender et al. 2005)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..parameters import parameter
from ._base import (
    AbstractFriction,
    bristle_damping,
    force_level,
    stribeck_velocity,
    viscous_coefficient,
)
from .coulomb import STANDARD_GRAVITY
from .elastoplastic import breakaway_switch
from .stribeck import stribeck_curve, stribeck_exponent


class GMS(AbstractFriction):
    """Generalized Maxwell-slip friction: `N` elasto-slip elements in parallel,
    each saturating at its share of the Stribeck curve.

    Element `i` is a spring of stiffness `k_i` (N/m) whose deflection `z_i`
    (m) is the state; its force `k_i*z_i` is capped by `alpha_i*g(v)` with
    `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)` (N). With
    `r_i = k_i*|z_i|/(alpha_i*g(v))` (the element's load as a fraction of
    its slip level) the smooth form integrated here is

        dz_i/dt = v*(1 - w_i*r_i)
        w_i = S(r_i)  if sign(v) = sign(z_i), else 0
        S(r) = 0 (r <= stick_ratio), (1 - cos(pi*s))/2 (between), 1 (r >= 1),
               s = (r - stick_ratio)/(1 - stick_ratio)
        Ff = sum_i k_i*(z_i + (sigma1/K)*dz_i/dt) + sigma2*v,  K = sum_i k_i

    The paper's element sticks (`dz_i/dt = v`) until its force reaches
    `alpha_i*s(v)`, then slips with the force held near that level, and
    sticks again when the velocity reverses. Here `w_i` is that switch made
    C1: an element sticks exactly while `r_i <= stick_ratio` or while it is
    unloading (`sign(v) != sign(z_i)`), and in slip its force is attracted to
    `alpha_i*g(v)*sign(v)` (`r_i = 1`, where `dz_i/dt = 0`). The paper's
    slip equation `dF_i/dt = sign(v)*C*(alpha_i - F_i/s(v))` relaxes at a
    time rate `C` and jumps with `sign(v)` at `v = 0`; the form above relaxes
    per unit of sliding displacement (rate independent) and is continuous in
    `v`, so the frictional lag set by `C` is not modelled. The damping
    `sigma1` is shared by the elements in proportion to their stiffness, so at
    small motion the contact is the spring `K` with the damper `sigma1`, as
    LuGre's `sigma0`, `sigma1`.

    At constant `v`, `z_i -> alpha_i*g(v)*sign(v)/k_i` and
    `Ff -> sum(alpha_i)*g(v)*sign(v) + sigma2*v`, the Stribeck map when the
    fractions sum to 1 (the paper's normalisation). Each `|z_i|` stays below
    `alpha_i*max(Fs, Fc)/k_i` if it starts there. Presliding under a
    displacement cycling between shrinking bounds traces closed, nested
    hysteresis loops (the elements below their slip level are exact springs).

    Args:
        k: element stiffnesses `k_i`, N/m, shape `(n_elements,)`.
        alpha: element fractions `alpha_i` of the Stribeck curve
            (dimensionless, > 0, usually summing to 1), shape `(n_elements,)`.
        sigma1: micro-damping of the presliding contact, N s/m.
        sigma2: viscous coefficient, N s/m.
        Fc: Coulomb (kinetic) level, N.
        Fs: static (stiction) level, N.
        Vs: Stribeck velocity, m/s.
        stick_ratio: load fraction below which an element is a pure spring,
            dimensionless, `0 < stick_ratio < 1`.
        delta: Stribeck shape exponent (dimensionless, > 0; 2 is Gaussian).
        n_elements: N, the number of elements (static: it fixes the state's
            length, `state_size`).

    Reference: F. Al-Bender, V. Lampaert, J. Swevers, "The generalized
    Maxwell-slip model: a novel model for friction simulation and
    compensation", IEEE TAC 50(11), 2005.
    """

    k: Float[Array, " n"] = parameter((6e4, 3e4, 1e4), lower=0.0, unit="N/m")
    alpha: Float[Array, " n"] = parameter((0.2, 0.3, 0.5), lower=0.0, shape=True)
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY)
    Fs: float | Float[Array, ""] = force_level(1.5 * 0.1 * STANDARD_GRAVITY)
    Vs: float | Float[Array, ""] = stribeck_velocity()
    stick_ratio: float | Float[Array, ""] = parameter(
        0.95, lower=0.0, upper=1.0, shape=True
    )
    delta: float | Float[Array, ""] = stribeck_exponent()
    n_elements: int = eqx.field(static=True, default=3)

    def __check_init__(self):
        if not (isinstance(self.n_elements, int) and self.n_elements >= 1):
            raise ValueError(
                f"n_elements must be an integer >= 1, got {self.n_elements!r}"
            )
        for name in ("k", "alpha"):
            shape = np.shape(getattr(self, name))
            if shape != (self.n_elements,):
                raise ValueError(
                    f"{name} must have shape (n_elements,) = ({self.n_elements},), "
                    f"got {shape}; give k and alpha with one entry per element"
                )

    @property
    def state_size(self) -> int:
        """The number of elements: one deflection each."""
        return self.n_elements

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        """The Stribeck curve `g(v)`, N."""
        return stribeck_curve(v, self.Fc, self.Fs, self.Vs, self.delta)

    def slip_weight(self, v: ArrayLike, z: Float[Array, " n"]) -> Float[Array, " n"]:
        """Each element's switch `w_i` in [0, 1]: 0 sticking, 1 slipping."""
        ratio = self.k * jnp.abs(z) / (self.alpha * self.stribeck(v))
        return jnp.where(v * z > 0, breakaway_switch(ratio, self.stick_ratio), 0.0)

    def state_rhs(self, v: ArrayLike, z: Float[Array, " n"]) -> Float[Array, " n"]:
        # v*(1 - w*r); w != 0 only where sign(z) = sign(v), where v*r equals
        # |v|*k*z/(alpha*g).
        plastic = jnp.abs(v) * self.k * z / (self.alpha * self.stribeck(v))
        return v - self.slip_weight(v, z) * plastic

    def force(self, v: ArrayLike, z: Float[Array, " n"]) -> Float[Array, ""]:
        dz = self.state_rhs(v, z)
        stiffness = jnp.sum(self.k)
        return jnp.sum(self.k * (z + self.sigma1 / stiffness * dz)) + self.sigma2 * v

    def steady_state_force(self, v: ArrayLike) -> Float[Array, "..."]:
        """The static map `sum(alpha)*g(v)*sign(v) + sigma2*v`, N."""
        return jnp.sum(self.alpha) * self.stribeck(v) * jnp.sign(v) + self.sigma2 * v

    def state_scale(self) -> Float[Array, " n"]:
        """Each element's slip deflection at rest, `alpha_i*Fs/k_i`, m."""
        return jnp.asarray(self.alpha * self.Fs / self.k, dtype=float)
