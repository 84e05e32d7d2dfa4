"""The interface every mechanical system implements."""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..friction import AbstractFriction
from ..parameters import check_bounds


class AbstractSystem(eqx.Module):
    """A one-degree-of-freedom mechanism with friction.

    The state is `y = [x, v, *z]`: position (m), velocity (m/s) and the friction
    model's internal state. Subclasses give the equation of motion and the
    external input.
    """

    friction: eqx.AbstractVar[AbstractFriction]

    #: The unit of the position `x` (`"m"`; `"rad"` for a rotary joint, whose
    #: velocity is then rad/s and its "forces" torques in N m).
    position_unit = "m"

    def __check_init__(self):
        # every system's declared bounds (`frictionjax.parameter`)
        check_bounds(self)

    @abc.abstractmethod
    def acceleration(self, t: ArrayLike, x, v, friction_force) -> Float[Array, ""]:
        """`dv/dt` in m/s^2 given the friction force (N) acting on the mass."""

    @abc.abstractmethod
    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """The external drive at time `t` (s), N (pedal force or spring pull)."""

    @abc.abstractmethod
    def initial_position(self) -> Float[Array, ""]:
        """Position at t = 0, m."""

    @property
    @abc.abstractmethod
    def default_duration(self) -> float:
        """The chapter's simulation horizon for this system, s."""

    @property
    @abc.abstractmethod
    def position_scale(self) -> float:
        """Typical displacement, m (scales absolute tolerances)."""

    def jump_ts(self) -> Float[Array, " kinks"] | None:
        """Times (s) where the input has kinks; `None` if smooth."""
        return None

    def relative_velocity(self, t: ArrayLike, v: ArrayLike) -> ArrayLike:
        """Sliding velocity seen by the friction contact, m/s."""
        del t
        return v

    def initial_state(self) -> Float[Array, " state"]:
        """`[x0, 0, z0]` with the friction state relaxed."""
        x0 = jnp.asarray(self.initial_position(), dtype=float)
        return jnp.concatenate(
            [jnp.stack([x0, jnp.zeros_like(x0)]), self.friction.initial_state()]
        )

    def vector_field(self, t, y, args=None) -> Float[Array, " state"]:
        """`dy/dt` for `y = [x, v, *z]` (diffrax signature)."""
        del args
        x, v, z = y[0], y[1], y[2:]
        vrel = self.relative_velocity(t, v)
        friction_force = self.friction.force(vrel, z)
        dz = self.friction.state_rhs(vrel, z)
        dv = self.acceleration(t, x, v, friction_force)
        return jnp.concatenate([jnp.stack([v, dv]), jnp.atleast_1d(dz)])

    def friction_force(self, t, y) -> Float[Array, ""]:
        """Friction force (N) at state `y`."""
        return self.friction.force(self.relative_velocity(t, y[1]), y[2:])

    def state_scale(self) -> Float[Array, " state"]:
        """Typical magnitude of each state, for per-state absolute tolerances."""
        scale = jnp.asarray(self.position_scale, dtype=float)
        return jnp.concatenate([jnp.stack([scale, scale]), self.friction.state_scale()])
