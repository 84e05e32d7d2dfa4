"""Grey-box friction: LuGre plus a small neural-network correction of its force."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..parameters import (
    BLOCK,
    check_positive,
)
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

#: Hidden units of the default correction network (one hidden layer).
DEFAULT_WIDTH = 8


@eqx.filter_jit
def zero_correction(
    width: int = DEFAULT_WIDTH, depth: int = 1, seed: int = 0
) -> eqx.nn.MLP:
    """An `eqx.nn.MLP` from the 2 inputs `(v, z)` (scaled) to one force
    (scaled), tanh hidden units, whose output layer is zero: its output is 0
    for every input, while its hidden layers start at equinox's random
    initialisation (key `seed`), so the output layer's gradient is not 0.
    Built in one compiled program: op by op, its thirty-odd small
    compilations took a second of every process that made a grey-box law."""
    network = eqx.nn.MLP(
        in_size=2,
        out_size="scalar",
        width_size=width,
        depth=depth,
        activation=jnp.tanh,
        key=jax.random.PRNGKey(seed),
    )
    last = network.layers[-1]
    return eqx.tree_at(
        lambda n: (n.layers[-1].weight, n.layers[-1].bias),
        network,
        replace=(jnp.zeros_like(last.weight), jnp.zeros_like(last.bias)),
    )


class GreyBoxLuGre(AbstractFriction):
    """LuGre plus a learned correction of its friction force.

        dz/dt = v - sigma0*|v|*z/g(v),  g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)
        Ff = sigma0*z + sigma1*dz/dt + sigma2*v
             + force_scale*N(v/velocity_scale, z/deflection_scale)

    `N` is a small multilayer perceptron (`eqx.nn.MLP`, tanh hidden units,
    linear output, `zero_correction`) whose output layer starts at zero, so
    at its initial parameters the law is `LuGre` exactly, and a fit starts
    from the physical model. The correction acts on the force only: the
    state equation, its bristle bound `|z| <= max(Fs, Fc)/sigma0` and the
    stiffness of the solve are LuGre's. Inputs and output are scaled by fixed
    (static) magnitudes so that the network works with numbers of order one;
    its output is bounded (tanh hidden units), so the correction is a bounded
    force of the velocity and the bristle deflection.

    Args:
        sigma0, sigma1, sigma2, Fc, Fs, Vs, delta: LuGre's (`LuGre`), N/m,
            N s/m, N s/m, N, N, m/s, dimensionless.
        correction: the network `N` (its weights and biases are the learned
            parameters).
        velocity_scale: the velocity that scales the network's first input,
            m/s (static).
        deflection_scale: the bristle deflection that scales its second
            input, m (static; Table 26.2's `Fs/sigma0`).
        force_scale: the force its output is multiplied by, N (static).

    Reference: the physical part, C. Canudas de Wit et al., IEEE TAC 40(3),
    1995; grey-box (hybrid physical/neural) friction models in the sense of
    e.g. J. Schoukens, L. Ljung, "Nonlinear system identification: a
    user-oriented road map", IEEE Control Systems 39(6), 2019.
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc: float | Float[Array, ""] = force_level(0.1 * STANDARD_GRAVITY)
    Fs: float | Float[Array, ""] = force_level(1.5 * 0.1 * STANDARD_GRAVITY)
    Vs: float | Float[Array, ""] = stribeck_velocity()
    delta: float | Float[Array, ""] = stribeck_exponent()
    correction: eqx.nn.MLP = eqx.field(
        default_factory=zero_correction, metadata={BLOCK: True}
    )
    velocity_scale: float = eqx.field(static=True, default=0.01)
    deflection_scale: float = eqx.field(
        static=True, default=1.5 * 0.1 * STANDARD_GRAVITY / 1e5
    )
    force_scale: float = eqx.field(static=True, default=0.1 * STANDARD_GRAVITY)
    state_size = 1

    def __check_init__(self):
        for name in ("velocity_scale", "deflection_scale", "force_scale"):
            check_positive(name, getattr(self, name))

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        """The Stribeck curve `g(v)`, N."""
        return stribeck_curve(v, self.Fc, self.Fs, self.Vs, self.delta)

    def correction_force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        """The network's term `force_scale*N(...)`, N."""
        inputs = jnp.stack(
            [
                jnp.asarray(v, dtype=float) / self.velocity_scale,
                z[0] / self.deflection_scale,
            ]
        )
        return self.force_scale * self.correction(inputs)

    def state_rhs(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        return v - self.sigma0 * jnp.abs(v) * z / self.stribeck(v)

    def force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        dz = self.state_rhs(v, z)
        lugre = self.sigma0 * z[0] + self.sigma1 * dz[0] + self.sigma2 * v
        return lugre + self.correction_force(v, z)

    def steady_state_force(self, v: ArrayLike) -> Float[Array, "..."]:
        """`g(v)*sign(v) + sigma2*v` plus the correction at the steady
        deflection `z = g(v)*sign(v)/sigma0`, N (scalar `v`; vmap for more)."""
        static = self.stribeck(v) * jnp.sign(v)
        z = jnp.reshape(static / self.sigma0, (1,))
        return static + self.sigma2 * v + self.correction_force(v, z)

    def state_scale(self) -> Float[Array, " 1"]:
        bound = jnp.maximum(self.Fs, self.Fc) / self.sigma0
        return jnp.reshape(jnp.asarray(bound, dtype=float), (1,))
