"""Fitting transforms: the unconstrained coordinate `theta` each fitted value
moves in, derived from the bounds its field declares (`frictionjax.parameter`).

- a lower bound only (`sigma0 > 0`, `sigma1 >= 0`, an inertia): `Log`,
  `value = lower + exp(theta)`, so every step is relative and the bound holds;
- both bounds (a latency in `[0, dt]`, a breakaway ratio in `(0, 1)`):
  `Logit`, `value = lower + (upper - lower)*sigmoid(theta)`;
- an upper bound only: `Log` mirrored, `value = upper - exp(theta)`;
- none (an offset, a spline's raw increments, a network's weights):
  `Identity`.

Every fitter (Levenberg-Marquardt, optimistix, optax, the learned laws) and
the standard errors (`dvalue/dtheta`) go through these, and nothing here
reads a parameter's name.
"""

import abc
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from frictionjax.parameters import ParameterInfo


class AbstractTransform(abc.ABC):
    """A smooth bijection from the real line onto a parameter's domain."""

    @abc.abstractmethod
    def to_theta(self, value: float) -> float:
        """The coordinate of `value` (a float inside the domain)."""

    @abc.abstractmethod
    def to_value(self, theta):
        """The value at `theta` (traceable: floats or JAX arrays)."""

    @abc.abstractmethod
    def derivative(self, value: float) -> float:
        """`dvalue/dtheta` at `value`: what turns a standard error of `theta`
        into one of the value."""

    @property
    @abc.abstractmethod
    def relative(self) -> bool:
        """True where a step in `theta` is a relative change of the value
        (`Log` with a zero bound), the unit of the fit's step tests."""


@dataclass(frozen=True)
class Identity(AbstractTransform):
    """`value = theta`: an unbounded value."""

    def to_theta(self, value: float) -> float:
        return float(value)

    def to_value(self, theta):
        return theta

    def derivative(self, value: float) -> float:
        return 1.0

    @property
    def relative(self) -> bool:
        return False


@dataclass(frozen=True)
class Log(AbstractTransform):
    """`value = bound + sign*exp(theta)`: one bound, below (`sign = 1`, the
    default) or above (`sign = -1`)."""

    bound: float = 0.0
    sign: float = 1.0

    def to_theta(self, value: float) -> float:
        gap = self.sign * (float(value) - self.bound)
        if not gap > 0:
            raise ValueError(
                f"{value!r} is not inside its bound {self.bound!r}: a fit cannot "
                "start on or beyond it"
            )
        return math.log(gap)

    def to_value(self, theta):
        return self.bound + self.sign * jnp.exp(theta)

    def derivative(self, value: float) -> float:
        return float(value) - self.bound

    @property
    def relative(self) -> bool:
        return self.bound == 0.0 and self.sign == 1.0


@dataclass(frozen=True)
class Logit(AbstractTransform):
    """`value = lower + (upper - lower)*sigmoid(theta)`: two bounds. A start
    on a bound moves in by a millionth of the interval."""

    lower: float
    upper: float

    #: How far inside the interval a start on a bound is put, relative.
    margin: float = 1e-6

    def to_theta(self, value: float) -> float:
        width = self.upper - self.lower
        fraction = (float(value) - self.lower) / width
        fraction = min(max(fraction, self.margin), 1.0 - self.margin)
        return math.log(fraction / (1.0 - fraction))

    def to_value(self, theta):
        return self.lower + (self.upper - self.lower) * jax.nn.sigmoid(theta)

    def derivative(self, value: float) -> float:
        width = self.upper - self.lower
        fraction = (float(value) - self.lower) / width
        return width * fraction * (1.0 - fraction)

    @property
    def relative(self) -> bool:
        return False


def transform_for(info: ParameterInfo | None, owner=None) -> AbstractTransform:
    """The transform of a value whose field declares `info` (`None`: no
    declaration, an unbounded value); `owner` is the Module holding the field,
    for bounds that name another of its fields."""
    if info is None:
        return Identity()
    lower = info.bound(owner, "lower") if owner is not None else info.lower
    upper = info.bound(owner, "upper") if owner is not None else info.upper
    if isinstance(lower, str) or isinstance(upper, str):
        raise ValueError("a bound naming another field needs the Module holding it")
    if lower is not None and upper is not None:
        return Logit(float(lower), float(upper))
    if lower is not None:
        return Log(float(lower), 1.0)
    if upper is not None:
        return Log(float(upper), -1.0)
    return Identity()
