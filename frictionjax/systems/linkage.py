"""System B: the pedal-lever-cable linkage (chapter eq. 26.11, Table 26.2)."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..forcing import AbstractForcing, LinearRelease
from ..friction import AbstractFriction, LuGre
from ..parameters import is_concrete, parameter
from ._base import AbstractSystem


class Linkage(AbstractSystem):
    """A pedal lever pulling a spring-held cable mass with friction.

    Cable displacement `x` (|x| < l2), `c = sqrt(l2^2 - x^2)`:

        (I/c + m*c) dv/dt = -F(t)*l1*c/l2 - Ff*c - k*x*c - I*x*v^2/c^3

    The chapter prints `+k*x*c`, which makes the spring push the mass away and
    the linkage unstable; the spring restores, so the sign is `-k*x*c`
    (docs/corrections.md, correction 1). Its small-motion natural frequency is
    `sqrt(k/(m + I/l2^2))`, about 38.6 rad/s with Table 26.2's values
    (correction 3: the table's 5 rad/s does not follow from them).

    Args:
        friction: the friction model on the cable mass.
        forcing: the pedal release profile (default: linear over 0.5 s).
        mass: m, cable mass, kg (1).
        inertia: I, pedal inertia, kg m^2 (0.01234).
        pedal_arm: l1, m (0.25).
        cable_arm: l2, m (0.06).
        stiffness: k, return spring, N/m (6600).
        x0: initial displacement, m (-0.04), |x0| < l2.

    Reference: Tripathi et al., section 26.4, Table 26.2.
    """

    friction: AbstractFriction = eqx.field(default_factory=LuGre)
    forcing: AbstractForcing = eqx.field(default_factory=LinearRelease)
    mass: float | Float[Array, ""] = parameter(1.0, lower=0.0, unit="kg", symbol="m")
    inertia: float | Float[Array, ""] = parameter(
        0.01234, lower=0.0, unit="kg m^2", symbol="I"
    )
    pedal_arm: float | Float[Array, ""] = parameter(
        0.25, lower=0.0, unit="m", symbol="l1"
    )
    cable_arm: float | Float[Array, ""] = parameter(
        0.06, lower=0.0, unit="m", symbol="l2"
    )
    stiffness: float | Float[Array, ""] = parameter(
        6600.0, lower=0.0, unit="N/m", symbol="k"
    )
    x0: float | Float[Array, ""] = parameter(-0.04, unit="m")

    def __check_init__(self):
        if (
            is_concrete(self.x0)
            and is_concrete(self.cable_arm)
            and not abs(float(self.x0)) < float(self.cable_arm)
        ):
            raise ValueError(
                f"x0 must satisfy |x0| < cable_arm = {float(self.cable_arm)} m, "
                f"got {float(self.x0)} m"
            )

    @property
    def hold_force(self) -> Float[Array, ""]:
        """Pedal force holding the linkage at `x0`: `k*|x0|*l2/l1`, N."""
        return self.stiffness * jnp.abs(self.x0) * self.cable_arm / self.pedal_arm

    @property
    def natural_frequency(self) -> Float[Array, ""]:
        """Small-motion natural frequency `sqrt(k/(m + I/l2^2))`, rad/s."""
        return jnp.sqrt(self.stiffness / (self.mass + self.inertia / self.cable_arm**2))

    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """Pedal force F(t), N."""
        del x
        return self.forcing(t, self.hold_force)

    def acceleration(self, t, x, v, friction_force):
        l2 = self.cable_arm
        c = jnp.sqrt(l2 * l2 - x * x)
        inertia_term = self.inertia / c + self.mass * c
        rhs = (
            -self.input_force(t) * self.pedal_arm * c / l2
            - friction_force * c
            - self.stiffness * x * c
            - self.inertia * x * v * v / c**3
        )
        return rhs / inertia_term

    def initial_position(self):
        return jnp.asarray(self.x0, dtype=float)

    def jump_ts(self):
        return self.forcing.jump_ts()

    @property
    def default_duration(self) -> float:
        return 8.0

    @property
    def position_scale(self) -> float:
        return 0.04
