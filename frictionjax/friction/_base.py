"""The interface every friction model implements."""

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..parameters import check_bounds, parameter


class AbstractFriction(eqx.Module):
    """A friction law `Ff(v, z)` with an optional internal state `z`.

    Every float field is a physical parameter, so `eqx.tree_at`, `eqx.partition`
    and `jax.grad` act on the model directly. `z` always has shape
    `(state_size,)`; state-free models use `state_size = 0`. `state_size` is
    a class variable, or a property where the size is the instance's (a
    static field's, as `GMS.n_elements`): it must be a Python int.
    """

    state_size: eqx.AbstractClassVar[int]

    #: True where the law sets its force level separately for each sliding
    #: direction, so that a constant force offset in the system is collinear
    #: with its parameters (the carriage then does not fit one).
    direction_dependent: ClassVar[bool] = False

    #: False for a map that is discontinuous at `v = 0` (the static Stribeck
    #: map): no ODE solver steps through it, so it is for plotting and steady
    #: states, not for simulations or fits.
    continuous: ClassVar[bool] = True

    def __check_init__(self):
        # every law's declared bounds (`frictionjax.parameter`)
        check_bounds(self)

    @abc.abstractmethod
    def force(self, v: ArrayLike, z: Float[Array, " state"]) -> Float[Array, ""]:
        """Friction force in N at relative velocity `v` (m/s) and state `z`."""

    def state_rhs(
        self, v: ArrayLike, z: Float[Array, " state"]
    ) -> Float[Array, " state"]:
        """Rate of the internal state `dz/dt` (state units per s)."""
        del v
        return jnp.zeros_like(z)

    def initial_state(self) -> Float[Array, " state"]:
        """The relaxed internal state (all zeros), shape `(state_size,)`."""
        return jnp.zeros((self.state_size,))

    def state_scale(self) -> Float[Array, " state"]:
        """Typical magnitude of each internal state, used to scale tolerances."""
        return jnp.ones((self.state_size,))


def bristle_stiffness(default: float = 1e5):
    """The field of a bristle stiffness `sigma0`, N/m, > 0."""
    return parameter(default, lower=0.0, unit="N/m")


def bristle_damping(default: float = 2 * 0.5 * (1e5 * 1.0) ** 0.5):
    """The field of a bristle damping `sigma1`, N s/m, >= 0 (default: half
    of critical damping of Table 26.2's 1 kg on sigma0 = 1e5 N/m)."""
    return parameter(default, lower=0.0, closed=True, unit="N s/m")


def viscous_coefficient(default: float = 0.04):
    """The field of a viscous coefficient, N s/m, >= 0."""
    return parameter(default, lower=0.0, closed=True, unit="N s/m")


def force_level(default: float, closed: bool = False):
    """The field of a friction force level (Fc, Fs), N, > 0 (>= 0 where
    `closed`)."""
    return parameter(default, lower=0.0, closed=closed, unit="N")


def stribeck_velocity(default: float = 0.01):
    """The field of a Stribeck velocity `Vs`, m/s, > 0."""
    return parameter(default, lower=0.0, unit="m/s")


def sigmoid_sharpness(default: float = 5000.0):
    """The field of a smoothed sign's sharpness `n`, s/m, > 0 (a shape
    parameter: `tanh(n*v/2)` tends to `sign(v)` as it grows)."""
    return parameter(default, lower=0.0, unit="s/m", shape=True)
