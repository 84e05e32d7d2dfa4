"""A mechanism of a user's own with several degrees of freedom
(docs/own-mechanism.md, "Several bodies"): two carts on a floor coupled by a
spring, the first pushed by a sine force; friction of each cart on the
floor, and between them a rubbing contact that sees their relative speed."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

import frictionjax as fj


class TwoCarts(fj.AbstractMechanism):
    """m1*x1'' = F(t) - k*(x1 - x2) - F1 + F3,  m2*x2'' = k*(x1 - x2) - F2 - F3,
    F3 the rubbing contact's force at relative speed x2' - x1'; m, N, kg."""

    dofs = 2

    floor1: fj.AbstractFriction = eqx.field(default_factory=fj.LuGre)
    floor2: fj.AbstractFriction = eqx.field(default_factory=fj.LuGre)
    rubbing: fj.AbstractFriction = eqx.field(
        default_factory=lambda: fj.CoulombViscous(Fc=0.3, Fv=0.5, n=500.0)
    )
    m1: float | Float[Array, ""] = fj.parameter(1.0, lower=0.0, unit="kg")
    m2: float | Float[Array, ""] = fj.parameter(2.0, lower=0.0, unit="kg")
    k: float | Float[Array, ""] = fj.parameter(200.0, lower=0.0, unit="N/m")
    amplitude: float | Float[Array, ""] = fj.parameter(4.0, unit="N")
    frequency: float | Float[Array, ""] = fj.parameter(1.0, lower=0.0, unit="Hz")

    def contact_velocities(self, t, q, qd):
        # each cart on the floor, and the second relative to the first
        return jnp.stack([qd[0], qd[1], qd[1] - qd[0]])

    def input_force(self, t, q=None):
        return self.amplitude * jnp.sin(2.0 * jnp.pi * self.frequency * t)

    def mass_matrix(self, t, q):
        return jnp.diag(jnp.stack([self.m1, self.m2]))

    def generalised_forces(self, t, q, qd):
        spring = self.k * (q[0] - q[1])
        return jnp.stack([self.input_force(t) - spring, spring])

    def initial_positions(self):
        return jnp.zeros(2)

    @property
    def default_duration(self):
        return 3.0

    @property
    def position_scale(self):
        return 0.01
