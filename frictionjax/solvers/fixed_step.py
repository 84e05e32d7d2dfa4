"""A constant step size that fits in the adaptive controller's place."""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float


class FixedStep(diffrax.AbstractAdaptiveStepSizeController):
    """Every step `dt` seconds and every step accepted.

    diffrax's `ConstantStepSize` cannot be wrapped by `ClipStepSizeController`
    (which clips steps to the input's kinks) nor resumed from block to block,
    so this controller takes the adaptive interface and ignores the error
    estimate. `rtol`/`atol` are only passed on to implicit solvers' Newton
    iterations. A step cut short by a kink or the end of a solve is followed
    by a full `dt` again, so the step sequence depends on the time grid alone,
    never on the solution: what finite differences through a solve need.

    Args:
        dt: the step, s.
        rtol, atol: tolerances for an implicit solver's root finder.
    """

    dt: float = eqx.field(static=True)
    rtol: float = 1e-8
    atol: float | Float[Array, " n"] = 1e-10
    norm: Callable = eqx.field(static=True, default=optx.rms_norm)

    def __check_init__(self):
        if not self.dt > 0:
            raise ValueError(f"fixed step dt must be > 0, got {self.dt}")

    def wrap(self, direction):
        return self

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        del terms, t1, y0, dt0, args, func, error_order
        return t0 + self.dt, None

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        del t0, y0, y1_candidate, args, y_error, error_order
        keep = jnp.asarray(True)
        return (
            keep,
            t1,
            t1 + self.dt,
            jnp.asarray(False),
            controller_state,
            diffrax.RESULTS.successful,
        )
