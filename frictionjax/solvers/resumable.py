"""A step-size controller wrapper that remembers its last full step proposal
and rounds every proposal to a fixed lattice of step sizes.

`frictionjax.simulate` integrates a run as a sequence of short solves (one per
block of output samples, see `SolverConfig.samples_per_chunk`). Each solve ends
with a step shortened to land on the block's end, so the step size that solve
would have taken next is lost. This wrapper keeps it in the controller state,
where `SaveAt(controller_state=True)` returns it, so the next block starts at
the step size the solver had reached instead of from scratch.

Why the lattice: XLA compiles the same step differently in a plain solve, in
forward mode (`jax.jvp`) and in the recomputation of diffrax's checkpointed
reverse pass (`jax.vjp` of the loop body), and the three agree only to a few
units in the last place. The error estimate is a small difference of large
stage values, and a PID controller turns it into the next step size, so those
last-place differences become step sizes that differ in the tenth digit, and
from there different step sequences. The reverse pass then differentiates a
step sequence other than the one the forward pass took (and forward and
reverse mode differentiate two different discretisations), which was measured
as gradients 1e-5 to 1e-2 off. Rounding each proposal to the nearest of
`2**mantissa_bits` steps per octave makes the step sequence a deterministic
function of the solution to far better than rounding: a proposal moves to
another lattice point only if it lay within a few units in the last place of
a midpoint between two.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


def round_to_lattice(dt: Float[Array, ""], mantissa_bits: int) -> Float[Array, ""]:
    """`dt` (s) rounded to the nearest number whose binary mantissa has
    `mantissa_bits` bits: `2**mantissa_bits` values per octave, spaced 3-6 %
    apart at 5 bits. Exact operations only (frexp, round, ldexp), so equal
    inputs give equal outputs under any compilation."""
    mantissa, exponent = jnp.frexp(dt)
    scale = 2.0**mantissa_bits
    return jnp.ldexp(jnp.round(mantissa * scale) / scale, exponent)


class ProposalRecorder(diffrax.AbstractAdaptiveStepSizeController):
    """Wrap `controller`; its state becomes `(inner_state, proposed_dt)`.

    `proposed_dt` (s) is the step the controller asked for last. When an
    accepted step was shorter than asked (cut by the end of the solve or by a
    jump time), the earlier, longer request is kept, since the shortened step
    says nothing about the step size the solution allows.

    Args:
        controller: the adaptive controller that proposes steps (a PID).
        mantissa_bits: every proposal is rounded to `mantissa_bits` binary
            digits (`round_to_lattice`), so that a solve and its recomputation
            in a reverse pass take the same steps; `None` keeps proposals as
            they are (reverse-mode gradients are then only approximately those
            of the forward solve).
    """

    controller: diffrax.AbstractAdaptiveStepSizeController
    mantissa_bits: int | None = eqx.field(static=True, default=5)

    @property
    def rtol(self):
        return self.controller.rtol

    @property
    def atol(self):
        return self.controller.atol

    @property
    def norm(self) -> Callable:
        return self.controller.norm

    def wrap(self, direction):
        return eqx.tree_at(
            lambda s: s.controller, self, self.controller.wrap(direction)
        )

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        tnext, state = self.controller.init(
            terms, t0, t1, y0, dt0, args, func, error_order
        )
        return tnext, (state, jnp.asarray(tnext - t0))

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        inner_state, proposed = controller_state
        keep, next_t0, next_t1, made_jump, inner_state, result = (
            self.controller.adapt_step_size(
                t0, t1, y0, y1_candidate, args, y_error, error_order, inner_state
            )
        )
        new = next_t1 - next_t0
        if self.mantissa_bits is not None:
            new = round_to_lattice(new, self.mantissa_bits)
            next_t1 = next_t0 + new
        shortened = keep & (t1 - t0 < proposed)
        new = jnp.where(shortened, jnp.maximum(new, proposed), new)
        return keep, next_t0, next_t1, made_jump, (inner_state, new), result
