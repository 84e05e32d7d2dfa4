"""What an experiment measures: a function of time, state and input.

An observable is named by the record column it is compared with: `"x"` is
the (first) position (m or rad), `"v"` its velocity; for a mechanism of
several degrees of freedom `"q1"`, `"q2"`, ... are its positions and
`"qd1"`, ... their velocities; any other name is a method of the system,
`system.name(t, y)`, returning one float per sample (a sensor of the user's
own: an angle through a gear ratio, a force, a strain; the drive train's
`motor_angle`). The closed loop's controller output is
what the carriage's problem compares (`identification.problems.closed_loop`).
"""

import re
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

#: Columns that are entries of the state besides `x` and `v`: `q<i>` and
#: `qd<i>`, counted from 1.
_INDEXED = re.compile(r"(q|qd)([1-9][0-9]*)")


def state_index(system, column: str) -> int | None:
    """The state entry the column `column` names for `system` (`None`: not
    an entry of the state)."""
    dofs = getattr(system, "dofs", 1)
    if column == "x":
        return 0
    if column == "v":
        return dofs
    match = _INDEXED.fullmatch(column)
    if match is None or int(match.group(2)) > dofs:
        return None
    index = int(match.group(2)) - 1
    return index if match.group(1) == "q" else dofs + index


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
        index = state_index(system, self.column)
        if index is not None:
            return ys[:, index]
        method = getattr(system, self.column)
        return jax.vmap(method)(ts, ys)


def check_observable(system, column: str) -> None:
    """Raise `ValueError` naming `column` unless `system` can produce it."""
    if state_index(system, column) is not None:
        return
    if not callable(getattr(system, column, None)):
        dofs = getattr(system, "dofs", 1)
        entries = "x, v" if dofs == 1 else f"x, v, q1..q{dofs}, qd1..qd{dofs}"
        raise ValueError(
            f"measured: {column!r} is neither {entries} nor a method (t, y) -> "
            f"float of {type(system).__name__}"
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
    index = state_index(experiment.system, column)
    dofs = getattr(experiment.system, "dofs", 1)
    if index is not None:
        return unit if index < dofs else f"{unit}/s"
    if column == "vir":
        return "V"
    return getattr(type(experiment.system), "signal_units", {}).get(column, "")
