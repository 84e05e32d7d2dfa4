"""A user's own mechanism, defined outside the package: a rotary joint.

`J*theta'' = tau(t) - k*theta - Ff(theta', z) - offset`, with the drive
torque `tau(t) = amplitude*sin(2*pi*frequency*t)`, a torsion spring `k` and a
friction law at the joint (LuGre by default). Angles in rad, torques in N m,
so the law's levels are torques (N m), its stiffness N m/rad and its
Stribeck velocity rad/s. The acceptance tests of the identification engine
(tests/test_own_mechanism.py) import it from a TOML's folder, as a user's
`system = "rotary_joint:RotaryJoint"` would.
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

import frictionjax as fj


class RotaryJoint(fj.AbstractSystem):
    """A rotary joint driven by a sinusoidal torque against a torsion spring.

    Args:
        friction: the law at the joint (torques in N m, angles in rad).
        inertia: J, kg m^2.
        stiffness: k, torsion spring, N m/rad.
        offset: a constant torque opposing positive rotation (a cable's drag,
            an amplifier's offset), N m.
        amplitude: drive torque amplitude, N m.
        frequency: drive frequency, Hz.
    """

    position_unit = "rad"

    friction: fj.AbstractFriction = eqx.field(default_factory=fj.LuGre)
    inertia: float | Float[Array, ""] = fj.parameter(
        0.05, lower=0.0, unit="kg m^2", symbol="J"
    )
    stiffness: float | Float[Array, ""] = fj.parameter(
        2.0, lower=0.0, closed=True, unit="N m/rad"
    )
    offset: float | Float[Array, ""] = fj.parameter(0.0, unit="N m")
    amplitude: float | Float[Array, ""] = fj.parameter(2.0, unit="N m")
    frequency: float | Float[Array, ""] = fj.parameter(0.5, lower=0.0, unit="Hz")

    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """Drive torque, N m."""
        del x
        return self.amplitude * jnp.sin(2.0 * jnp.pi * self.frequency * t)

    def acceleration(self, t, x, v, friction_force):
        torque = self.input_force(t) - self.stiffness * x - friction_force
        return (torque - self.offset) / self.inertia

    def initial_position(self):
        return jnp.zeros(())

    @property
    def default_duration(self) -> float:
        return 4.0

    @property
    def position_scale(self) -> float:
        return 0.1
