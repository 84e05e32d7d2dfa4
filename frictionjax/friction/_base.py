"""The interface every friction model implements."""

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float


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


def is_concrete(value) -> bool:
    """True where `value` is a Python number or a concrete array (not traced)."""
    return not isinstance(value, jax.core.Tracer)


def check_finite(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite."""
    if is_concrete(value) and not np.all(np.isfinite(np.asarray(value))):
        raise ValueError(f"{name} must be finite, got {value!r}")


def check_positive(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite and > 0."""
    check_finite(name, value)
    if is_concrete(value) and not np.all(np.asarray(value) > 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")


def check_positive_or_zero(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite and >= 0."""
    check_finite(name, value)
    if is_concrete(value) and not np.all(np.asarray(value) >= 0):
        raise ValueError(f"{name} must be >= 0, got {value!r}")


def check_bristles(law) -> None:
    """Raise `ValueError` unless `law`'s bristle stiffness `sigma0` is > 0 and
    its damping `sigma1` and viscous coefficient `sigma2` are >= 0 (where
    concrete): the checks every LuGre-type law shares."""
    check_positive("sigma0", law.sigma0)
    check_positive_or_zero("sigma1", law.sigma1)
    check_positive_or_zero("sigma2", law.sigma2)


def _to_float_array(value):
    if value is None or isinstance(value, jax.core.Tracer):
        return value
    return jnp.asarray(value, dtype=float)


#: Field metadata key of a shape parameter (`parameter(..., shape=True)`).
SHAPE = "shape"


def parameter(default=None, shape: bool = False):
    """A physical-parameter field, stored as a float64 array.

    Arrays (not Python floats) make parameters dynamic under `eqx.filter_jit`,
    so one compiled solve serves every parameter value.

    A `shape` parameter (a dimensionless exponent or ratio that sets the form
    of the law rather than its force or stiffness levels) is held at its
    default by a fit that does not name it.
    """
    return eqx.field(
        default=default, converter=_to_float_array, metadata={SHAPE: shape}
    )


def is_shape_parameter(field) -> bool:
    """True where the dataclass `field` is a shape parameter (`parameter`)."""
    return bool(field.metadata.get(SHAPE, False))
