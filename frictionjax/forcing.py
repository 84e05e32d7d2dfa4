"""Pedal release profiles `F(t)` for the linkage (chapter figure 26.8).

Each profile says where its kinks in time are (`jump_ts`), so the solver steps
onto them instead of rejecting steps across them.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .parameters import check_bounds, check_finite, is_concrete, parameter


def validated_table(times: ArrayLike, values: ArrayLike, name: str, min_size: int):
    """`(times, values)` as float arrays, checked: 1-D, same length >= `min_size`,
    finite, times strictly increasing (raises `ValueError` naming the field)."""
    times = jnp.asarray(times, dtype=float)
    values = jnp.asarray(values, dtype=float)
    if times.ndim != 1 or times.shape != values.shape or times.size < min_size:
        raise ValueError(
            f"times and {name} must be 1-D of the same length >= {min_size}, got "
            f"{times.shape} and {values.shape}"
        )
    if is_concrete(times):
        check_finite("times", times)
        check_finite(name, values)
        if not bool(np.all(np.diff(np.asarray(times)) > 0)):
            raise ValueError("times must be strictly increasing")
    return times, values


class AbstractForcing(eqx.Module):
    """A pedal force `F(t)` in N, given the force `hold_force` (N) that holds
    the linkage at its initial displacement."""

    def __check_init__(self):
        # every input's declared bounds (`frictionjax.parameter`)
        check_bounds(self)

    @abc.abstractmethod
    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        """Pedal force at time `t` (s), N."""

    @abc.abstractmethod
    def jump_ts(self) -> Float[Array, " kinks"] | None:
        """Times (s) where `F` or its derivatives jump; `None` if smooth."""


class LinearRelease(AbstractForcing):
    """Linear ramp `F(t) = F0*max(0, 1 - t/release_time)` (the chapter's default).

    Args:
        release_time: time to release the pedal fully, s.
        F0: initial force, N; `None` takes the linkage's holding force.
    """

    release_time: float | Float[Array, ""] = parameter(0.5, lower=0.0, unit="s")
    F0: float | Float[Array, ""] | None = parameter(None, unit="N")

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        F0 = hold_force if self.F0 is None else self.F0
        return F0 * jnp.maximum(0.0, 1.0 - t / self.release_time)

    def jump_ts(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.release_time, dtype=float), (1,))


class SmoothRelease(AbstractForcing):
    """Smooth-step release `F0*(1 - 3s^2 + 2s^3)`, `s = min(t/release_time, 1)`.

    Continuous with a continuous rate; its second derivative jumps at 0 and at
    `release_time`.

    Args:
        release_time: time to release fully, s.
        F0: initial force, N; `None` takes the linkage's holding force.
    """

    release_time: float | Float[Array, ""] = parameter(0.5, lower=0.0, unit="s")
    F0: float | Float[Array, ""] | None = parameter(None, unit="N")

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        F0 = hold_force if self.F0 is None else self.F0
        s = jnp.clip(t / self.release_time, 0.0, 1.0)
        return F0 * (1.0 - s * s * (3.0 - 2.0 * s))

    def jump_ts(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.release_time, dtype=float), (1,))


class BlendedRelease(AbstractForcing):
    """A release between the linear ramp and the smooth step, by a shape
    parameter: `F0*[(1 - shape)*(1 - s) + shape*(1 - 3s^2 + 2s^3)]`,
    `s = min(t/release_time, 1)`.

    `shape = 0` is `LinearRelease`, `shape = 1` is `SmoothRelease`; between
    them the force leaves and reaches zero with slope `-(1 - shape)/release_time`
    (times F0), so the shape sets how abruptly the release starts and ends.
    Differentiable in both parameters, for design by gradient.

    Args:
        release_time: time to release fully, s.
        shape: blend of the smooth step, in [0, 1].
        F0: initial force, N; `None` takes the linkage's holding force.
    """

    release_time: float | Float[Array, ""] = parameter(0.5, lower=0.0, unit="s")
    shape: float | Float[Array, ""] = parameter(0.5, lower=0.0, upper=1.0, closed=True)
    F0: float | Float[Array, ""] | None = parameter(None, unit="N")

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        F0 = hold_force if self.F0 is None else self.F0
        s = jnp.clip(t / self.release_time, 0.0, 1.0)
        smooth = 1.0 - s * s * (3.0 - 2.0 * s)
        return F0 * ((1.0 - self.shape) * (1.0 - s) + self.shape * smooth)

    def jump_ts(self) -> Float[Array, " 1"]:
        return jnp.reshape(jnp.asarray(self.release_time, dtype=float), (1,))


class ExponentialRelease(AbstractForcing):
    """Exponential release `F0*exp(-t/time_constant)`; smooth for t > 0.

    Args:
        time_constant: decay time, s.
        F0: initial force, N; `None` takes the linkage's holding force.
    """

    time_constant: float | Float[Array, ""] = parameter(0.2, lower=0.0, unit="s")
    F0: float | Float[Array, ""] | None = parameter(None, unit="N")

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        F0 = hold_force if self.F0 is None else self.F0
        return F0 * jnp.exp(-jnp.maximum(t, 0.0) / self.time_constant)

    def jump_ts(self) -> None:
        return None


class Sine(AbstractForcing):
    """A sinusoidal drive `F0*sin(2*pi*frequency*t + phase)`; smooth.

    For a mechanism driven by a torque or force of its own (`DriveTrain`,
    `TwoLinkArm`), `F0` defaults to the mechanism's amplitude field.

    Args:
        frequency: Hz.
        phase: rad.
        F0: amplitude, N (or N m); `None` takes the mechanism's.
    """

    frequency: float | Float[Array, ""] = parameter(1.0, lower=0.0, unit="Hz")
    phase: float | Float[Array, ""] = parameter(0.0, unit="rad")
    F0: float | Float[Array, ""] | None = parameter(None, unit="N")

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        F0 = hold_force if self.F0 is None else self.F0
        return F0 * jnp.sin(2.0 * jnp.pi * self.frequency * t + self.phase)

    def jump_ts(self) -> None:
        return None


class TabulatedForce(AbstractForcing):
    """A user's force record, linearly interpolated and held past its ends.

    Args:
        times: sample times, s, strictly increasing.
        forces: force at each time, N.

    Every interior sample is a kink of the interpolant, so all are `jump_ts`.
    """

    times: Float[Array, " n"]
    forces: Float[Array, " n"]

    def __init__(self, times: ArrayLike, forces: ArrayLike):
        self.times, self.forces = validated_table(times, forces, "forces", 2)

    def __call__(self, t: ArrayLike, hold_force: ArrayLike) -> Float[Array, ""]:
        del hold_force
        return jnp.interp(t, self.times, self.forces)

    def jump_ts(self) -> Float[Array, " n"]:
        return self.times
