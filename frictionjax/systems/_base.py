"""The one-degree-of-freedom systems: the mechanisms with one position and
one friction contact (`AbstractMechanism` with `dofs = 1`)."""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..friction import AbstractFriction
from .mechanism import AbstractMechanism


class AbstractSystem(AbstractMechanism):
    """A one-degree-of-freedom mechanism with friction.

    The state is `y = [x, v, *z]`: position (m), velocity (m/s) and the friction
    model's internal state. Subclasses give the equation of motion and the
    external input.
    """

    friction: eqx.AbstractVar[AbstractFriction]

    dofs = 1

    @abc.abstractmethod
    def acceleration(self, t: ArrayLike, x, v, friction_force) -> Float[Array, ""]:
        """`dv/dt` in m/s^2 given the friction force (N) acting on the mass."""

    @abc.abstractmethod
    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """The external drive at time `t` (s), N (pedal force or spring pull)."""

    @abc.abstractmethod
    def initial_position(self) -> Float[Array, ""]:
        """Position at t = 0, m."""

    def input_at(self, t: ArrayLike, y: Float[Array, " state"]) -> Float[Array, ""]:
        """`input_force` at time `t` (s) and state `y` (N)."""
        return self.input_force(t, y[0])

    def relative_velocity(self, t: ArrayLike, v: ArrayLike) -> ArrayLike:
        """Sliding velocity seen by the friction contact, m/s."""
        del t
        return v

    @property
    def contact_names(self) -> tuple[str]:
        """The one contact's law is the `friction` field."""
        return ("friction",)

    def contact_velocities(self, t, q, qd) -> Float[Array, " 1"]:
        del q
        return jnp.stack([self.relative_velocity(t, qd[0])])

    def accelerations(self, t, q, qd, friction_forces) -> Float[Array, " 1"]:
        return jnp.stack([self.acceleration(t, q[0], qd[0], friction_forces[0])])

    def initial_positions(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.initial_position(), dtype=float), (1,))

    def friction_force(self, t, y) -> Float[Array, ""]:
        """Friction force (N) at state `y`."""
        return self.friction.force(self.relative_velocity(t, y[1]), y[2:])
