"""What an experiment measures: a function of time, state and input.

An observable is named by the record column it is compared with: `"x"` is
the position (the state's first entry, m or rad), `"v"` the velocity (its
second), and any other name is a method of the system, `system.name(t, y)`,
returning one float per sample (a sensor of the user's own: an angle through
a gear ratio, a force, a strain). The closed loop's controller output is
what the carriage's problem compares (`identification.problems.closed_loop`).
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

#: Columns that are entries of the state.
STATE_COLUMNS = {"x": 0, "v": 1}


@dataclass(frozen=True)
class Observable:
    """One measured signal.

    Attributes:
        column: the record column it is compared with: `"x"`, `"v"`, or the
            name of a method `(t, y) -> float` of the system.
    """

    column: str

    def __call__(self, system, ts: Float[Array, " n"], ys: Float[Array, "n state"]):
        """The signal at the sample times `ts` (s) from the states `ys`."""
        if self.column in STATE_COLUMNS:
            return ys[:, STATE_COLUMNS[self.column]]
        method = getattr(system, self.column)
        return jax.vmap(method)(ts, ys)


def check_observable(system, column: str) -> None:
    """Raise `ValueError` naming `column` unless `system` can produce it."""
    if column in STATE_COLUMNS:
        return
    if not callable(getattr(system, column, None)):
        raise ValueError(
            f"measured: {column!r} is neither x, v nor a method (t, y) -> float "
            f"of {type(system).__name__}"
        )


def observe(observables: tuple, system, ts, ys) -> Float[Array, "n signals"]:
    """Every observable at `ts`, shape (samples, signals)."""
    return jnp.stack([o(system, ts, ys) for o in observables], axis=-1)


def signal_unit(experiment) -> str:
    """The unit of an experiment's first measured signal: the system's
    position unit for `x` (and per second for `v`), V for a carriage's
    controller output, none for a sensor method of the user's."""
    column = experiment.measured[0]
    unit = getattr(type(experiment.system), "position_unit", "")
    if column == "x":
        return unit
    if column == "v":
        return f"{unit}/s"
    if column == "vir":
        return "V"
    return ""
