"""System A: a mass dragged through a spring at constant speed (eq. 26.10)."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..friction import AbstractFriction, CoulombSigmoid
from ..parameters import parameter
from ._base import AbstractSystem


class DragSystem(AbstractSystem):
    """Spring-mass dragged at constant velocity `u`: `m*dv/dt = k*(u*t - x) - Ff`.

    The chapter prints eq. 26.10 as `m*x'' + k*(y - x) - Ff = 0`; Newton's law
    for a mass pulled by a spring whose far end moves as `y = u*t` is
    `m*x'' = k*(y - x) - Ff` (docs/corrections.md, correction 2), which is what
    this uses.

    Args:
        friction: the friction model between mass and floor.
        mass: m, kg (Table 26.1: 1).
        stiffness: k, N/m (5).
        speed: u, wall speed, m/s (0.1).
        x0: initial mass position, m (0).

    Reference: Tripathi et al., section 26.3, Table 26.1.
    """

    friction: AbstractFriction = eqx.field(default_factory=CoulombSigmoid)
    mass: float | Float[Array, ""] = parameter(1.0, lower=0.0, unit="kg", symbol="m")
    stiffness: float | Float[Array, ""] = parameter(
        5.0, lower=0.0, unit="N/m", symbol="k"
    )
    speed: float | Float[Array, ""] = parameter(0.1, unit="m/s", symbol="u")
    x0: float | Float[Array, ""] = parameter(0.0, unit="m")

    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """Spring pull `k*(u*t - x)`, N (with `x = 0` if not given)."""
        x = 0.0 if x is None else x
        return self.stiffness * (self.speed * t - x)

    def acceleration(self, t, x, v, friction_force):
        return (self.input_force(t, x) - friction_force) / self.mass

    def initial_position(self):
        return jnp.asarray(self.x0, dtype=float)

    @property
    def default_duration(self) -> float:
        return 20.0

    @property
    def position_scale(self) -> float:
        return 0.1
