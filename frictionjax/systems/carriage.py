"""A driven carriage: a mass pushed by a motor force against friction.

`M*q'' = gtau*u(t) - Ff(q', z) - offset`: the electro-mechanical positioning
system (EMPS) benchmark's plant, a DC motor and ball screw moving a carriage.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..forcing import AbstractForcing, validated_table
from ..friction import AbstractFriction, CoulombViscous
from ..parameters import is_concrete, parameter
from ._base import AbstractSystem


class ZeroOrderHold(AbstractForcing):
    """A sampled input held constant from each sample time to the next.

    `u(t) = values[k]` for `times[k] <= t < times[k+1]`; before the first
    sample the first value, after the last the last. This is what a digital
    controller's output does between its samples.

    Args:
        times: sample times, s, strictly increasing.
        values: the input at each sample (any unit; volts for a motor drive).

    Every interior sample is a jump of the input, so all are `jump_ts`.
    """

    times: Float[Array, " n"]
    values: Float[Array, " n"]

    def __init__(self, times: ArrayLike, values: ArrayLike):
        self.times, self.values = validated_table(times, values, "values", 1)

    def __call__(self, t: ArrayLike, hold_force: ArrayLike = 0.0) -> Float[Array, ""]:
        del hold_force
        index = jnp.searchsorted(self.times, t, side="right") - 1
        return self.values[jnp.clip(index, 0, self.values.size - 1)]

    def jump_ts(self) -> Float[Array, " n"]:
        return self.times


class Carriage(AbstractSystem):
    """A carriage of mass `M` driven by a motor: `M*q'' = gtau*u - Ff - offset`.

    Args:
        friction: the friction model of the guide and screw (any model of
            `frictionjax.friction`; `z` is its internal state).
        mass: M, the moving mass seen at the carriage (motor and screw inertia
            included), kg. EMPS reference: 95.1089.
        gain: gtau, motor force per unit of input, N/V. EMPS: 35.15065188.
        offset: a constant force opposing motion in the positive direction
            (amplifier offset, cable drag), N. EMPS reference: -3.1648.
        drive: the input `u(t)` (V) for open-loop runs, e.g. a
            `ZeroOrderHold` of a recorded voltage; `None` means `u = 0`.
            Closed-loop runs (`frictionjax.controllers`) compute `u` instead.
        x0: initial position, m.
        v0: initial velocity, m/s.

    Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models
    of EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
    """

    friction: AbstractFriction = eqx.field(
        default_factory=lambda: CoulombViscous(Fc=20.3935, Fv=203.5034)
    )
    mass: float | Float[Array, ""] = parameter(
        95.1089, lower=0.0, unit="kg", symbol="M"
    )
    gain: float | Float[Array, ""] = parameter(35.15065188, unit="N/V", symbol="gtau")
    offset: float | Float[Array, ""] = parameter(-3.1648, unit="N")
    drive: AbstractForcing | None = None
    x0: float | Float[Array, ""] = parameter(0.0, unit="m")
    v0: float | Float[Array, ""] = parameter(0.0, unit="m/s")

    def voltage(self, t: ArrayLike) -> Float[Array, ""]:
        """The open-loop input `u(t)`, V (0 without a drive)."""
        if self.drive is None:
            return jnp.zeros_like(jnp.asarray(t, dtype=float))
        return self.drive(t, 0.0)

    def input_force(self, t: ArrayLike, x=None) -> Float[Array, ""]:
        """Motor force `gtau*u(t)`, N."""
        del x
        return self.gain * self.voltage(t)

    def acceleration_from_input(self, u, v, friction_force) -> Float[Array, ""]:
        """`q''` in m/s^2 for input `u` (V), velocity `v` and friction (N)."""
        del v
        return (self.gain * u - friction_force - self.offset) / self.mass

    def acceleration(self, t, x, v, friction_force):
        del x
        return self.acceleration_from_input(self.voltage(t), v, friction_force)

    def initial_position(self):
        return jnp.asarray(self.x0, dtype=float)

    def initial_state(self) -> Float[Array, " state"]:
        """`[x0, v0, z0]` with the friction state relaxed."""
        head = jnp.stack(
            [jnp.asarray(self.x0, dtype=float), jnp.asarray(self.v0, dtype=float)]
        )
        return jnp.concatenate([head, self.friction.initial_state()])

    def jump_ts(self) -> Float[Array, " kinks"] | None:
        return None if self.drive is None else self.drive.jump_ts()

    @property
    def default_duration(self) -> float:
        if self.drive is not None and is_concrete(self.drive.jump_ts()):
            times = np.asarray(self.drive.jump_ts())
            return float(times[-1]) if times[-1] > 0 else 1.0
        return 1.0

    @property
    def position_scale(self) -> float:
        return 0.1
