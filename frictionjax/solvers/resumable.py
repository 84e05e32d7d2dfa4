"""A step-size controller wrapper that remembers its last full step proposal.

`frictionjax.simulate` integrates a run as a sequence of short solves (one per
block of output samples, see `SolverConfig.samples_per_chunk`). Each solve ends
with a step shortened to land on the block's end, so the step size that solve
would have taken next is lost. This wrapper keeps it in the controller state,
where `SaveAt(controller_state=True)` returns it, so the next block starts at
the step size the solver had reached instead of from scratch.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp


class ProposalRecorder(diffrax.AbstractAdaptiveStepSizeController):
    """Wrap `controller`; its state becomes `(inner_state, proposed_dt)`.

    `proposed_dt` (s) is the step the controller asked for last. When an
    accepted step was shorter than asked (cut by the end of the solve or by a
    jump time), the earlier, longer request is kept, since the shortened step
    says nothing about the step size the solution allows.
    """

    controller: diffrax.AbstractAdaptiveStepSizeController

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
        shortened = keep & (t1 - t0 < proposed)
        new = jnp.where(shortened, jnp.maximum(new, proposed), new)
        return keep, next_t0, next_t1, made_jump, (inner_state, new), result
