"""A whole batch of runs integrated by one Rosenbrock loop, written batched.

`jax.vmap` of a diffrax solve turns its `while` loop into one whose every
carried value is selected lane by lane at every iteration, the output buffer
included, and nests a second loop (the `SaveAt` interpolation) in each step;
on a CPU, where a batched kernel costs about the same whatever its width, that
bookkeeping was measured at half of a batched step (`benchmarks/
step_profile.py`). This module writes the loop over the batch directly: one
`lax.while_loop` whose predicate is "any run still going", whose body takes one
Rosenbrock step of every run (the same `AbstractRosenbrock.step` diffrax
calls, `vmap`ped), accepts or rejects it and proposes the next step lane by
lane with diffrax's PID formula, and writes the samples each accepted step
covers into the output by a scatter that drops masked lanes, so no lane-wise
select ever touches the output. A finished run takes steps of zero length,
which change nothing.

It does what `frictionjax.simulate` under `vmap` does with the same
`SolverConfig` (PID gains, tolerances per state, proposals rounded to the
step lattice, steps clipped to the input's kinks, the step budget), except
that a run is one solve, not a scan of blocks, so no step is cut to a block's
end. It is forward only: reverse-mode differentiation of a `while_loop` is not
defined (the fits go through `simulate`, whose diffrax loop is checkpointed).
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .resumable import round_to_lattice
from .rosenbrock import AbstractRosenbrock, RosenbrockInterpolation

SAMPLES_PER_PASS = 4
"""Output samples written per scatter; a step that covers more loops again."""

_FACTORMIN, _FACTORMAX, _SAFETY = 0.2, 10.0, 0.9  # diffrax.PIDController's


class BatchSolution(eqx.Module):
    """Samples and counters of a batch of runs (leading axis: the run).

    Attributes:
        ys: states at the sample times, shape (batch, n, state); NaN where a
            run failed.
        steps, accepted_steps, rejected_steps: solver steps per run.
        result: diffrax result code per run (0 = success).
    """

    ys: Float[Array, "batch n state"]
    steps: Int[Array, " batch"]
    accepted_steps: Int[Array, " batch"]
    rejected_steps: Int[Array, " batch"]
    result: Int[Array, " batch"]


def _code(result) -> int:
    return int(result._value)


def solve_batch(
    systems,
    ts: Float[Array, " n"],
    solver,
) -> BatchSolution:
    """Integrate every run of `systems` (a system whose array leaves carry a
    leading batch axis, as `jax.vmap` of `eqx.tree_at` builds them) from
    `ts[0] = 0` to `ts[-1]` (s) and sample it at `ts`.

    Args:
        systems: the batch, each run a `frictionjax.systems` system.
        ts: sample times, s, increasing, `ts[0] = 0`.
        solver: a `frictionjax.SolverConfig` with a Rosenbrock solver and an
            adaptive step (`fixed_step=None`).
    """
    method = solver.solver
    if not isinstance(method, AbstractRosenbrock) or solver.fixed_step is not None:
        raise ValueError(
            "solver: the batched loop needs a Rosenbrock solver with an adaptive "
            f"step, got {type(method).__name__} with fixed_step={solver.fixed_step}"
        )
    n_samples = ts.shape[0]
    t_end = ts[-1]
    y0 = jax.vmap(lambda s: s.initial_state())(systems)
    batch, width = y0.shape
    atol = jax.vmap(lambda s: solver.atol * s.state_scale() / s.position_scale)(systems)
    rtol = solver.rtol
    error_order = method.error_order(None)
    jumps = jax.vmap(lambda s: s.jump_ts())(systems) if _has_jumps(systems) else None

    def one_step(system, t0, t1, y):
        term = diffrax.ODETerm(system.vector_field)
        y1, y_err, dense, _, _ = method.step(term, t0, t1, y, None, None, False)
        return y1, y_err, dense["k"]

    if solver.first_step is None:

        def first(system, y, scale):
            term = diffrax.ODETerm(system.vector_field)
            pid = diffrax.PIDController(rtol=rtol, atol=scale)
            t_next, _ = pid.init(
                term, 0.0, t_end, y, None, None, method.func, error_order
            )
            return t_next

        h0 = jax.vmap(first)(systems, y0, atol)
    else:
        h0 = jnp.full(batch, solver.first_step, dtype=y0.dtype)

    lanes = jnp.arange(batch)
    offsets = jnp.arange(SAMPLES_PER_PASS, dtype=jnp.int32)
    max_steps_code = _code(diffrax.RESULTS.max_steps_reached)
    zero = jnp.zeros(batch, dtype=jnp.int32)

    ys = jnp.zeros((batch, n_samples, width), dtype=y0.dtype).at[:, 0].set(y0)
    # PID state: the previous two inverse scaled errors (diffrax's).
    carry = dict(
        t=jnp.zeros(batch, dtype=y0.dtype),
        y=y0,
        h=h0,
        proposed=h0,
        prev=jnp.ones(batch, dtype=y0.dtype),
        prev_prev=jnp.ones(batch, dtype=y0.dtype),
        next_sample=jnp.ones(batch, dtype=jnp.int32),
        ys=ys,
        steps=zero,
        accepted=zero,
        rejected=zero,
        result=zero,
    )

    def running(c):
        return (c["t"] < t_end) & (c["result"] == 0)

    def cond(c):
        return jnp.any(running(c))

    def body(c):
        alive = running(c)
        t = c["t"]
        h = jnp.minimum(c["h"], t_end - t)
        t1 = jnp.where(h >= t_end - t, t_end, t + h)
        if jumps is not None:
            ahead = jnp.where(jumps > t[:, None], jumps, jnp.inf)
            next_jump = jnp.min(ahead, axis=1)
            clip = next_jump < t1
            t1 = jnp.where(clip, next_jump, t1)
        t1 = jnp.where(alive, t1, t)
        h = t1 - t
        y1, y_err, k = jax.vmap(one_step)(systems, t, t1, c["y"])

        # diffrax.PIDController.adapt_step_size, lane by lane.
        finite = jnp.all(jnp.isfinite(y1), axis=1)
        y1_safe = jnp.where(finite[:, None], y1, c["y"])
        scale = atol + rtol * jnp.maximum(jnp.abs(c["y"]), jnp.abs(y1_safe))
        error = jnp.sqrt(jnp.mean((y_err / scale) ** 2, axis=1))
        error = jnp.where(finite, error, jnp.inf)
        keep = (error < 1) & alive
        inv = 1 / error
        factor = _SAFETY * _pid_factor(
            inv, c["prev"], c["prev_prev"], solver, error_order
        )
        factor = jnp.clip(
            factor,
            jnp.where(keep, 1.0, _FACTORMIN),
            jnp.where(keep, _FACTORMAX, _SAFETY),
        )
        factor = jnp.where(jnp.isfinite(factor), factor, _FACTORMIN)
        new_h = h * factor
        if solver.step_mantissa_bits is not None:
            new_h = round_to_lattice(new_h, solver.step_mantissa_bits)
        # ProposalRecorder: a step cut short (by the end or a kink) says
        # nothing about the step the solution allows.
        shortened = keep & (h < c["proposed"])
        new_h = jnp.where(shortened, jnp.maximum(new_h, c["proposed"]), new_h)
        inv = jnp.where((inv == 0) | jnp.isinf(inv), 1.0, inv)

        # The samples in (t, t1] of the accepted steps.
        interpolation = RosenbrockInterpolation(t0=t, t1=t1, y0=c["y"], y1=y1, k=k)

        def pending(state):
            _, nxt = state
            at = ts[jnp.minimum(nxt, n_samples - 1)]
            return jnp.any(keep & (nxt < n_samples) & (at <= t1))

        def write(state):
            out, nxt = state
            index = nxt[:, None] + offsets
            at = ts[jnp.minimum(index, n_samples - 1)]
            covered = keep[:, None] & (index < n_samples) & (at <= t1[:, None])
            values = jax.vmap(jax.vmap(_value, (None, 0)), (0, 0))(interpolation, at)
            target = jnp.where(covered, index, n_samples)
            out = out.at[lanes[:, None], target].set(values, mode="drop")
            return out, nxt + jnp.sum(covered, axis=1, dtype=jnp.int32)

        out, nxt = jax.lax.while_loop(pending, write, (c["ys"], c["next_sample"]))

        steps = c["steps"] + alive.astype(jnp.int32)
        result = jnp.where(
            (c["result"] == 0) & (steps > solver.max_steps), max_steps_code, c["result"]
        )
        return dict(
            t=jnp.where(keep, t1, t),
            y=jnp.where(keep[:, None], y1, c["y"]),
            h=jnp.where(alive, new_h, c["h"]),
            proposed=jnp.where(alive, new_h, c["proposed"]),
            prev=jnp.where(keep, inv, c["prev"]),
            prev_prev=jnp.where(keep, c["prev"], c["prev_prev"]),
            next_sample=nxt,
            ys=out,
            steps=steps,
            accepted=c["accepted"] + keep.astype(jnp.int32),
            rejected=c["rejected"] + (alive & ~keep).astype(jnp.int32),
            result=result,
        )

    final = jax.lax.while_loop(cond, body, carry)
    failed = final["result"] != 0
    return BatchSolution(
        ys=jnp.where(failed[:, None, None], jnp.nan, final["ys"]),
        steps=final["steps"],
        accepted_steps=final["accepted"],
        rejected_steps=final["rejected"],
        result=final["result"],
    )


def _value(interpolation: RosenbrockInterpolation, t):
    return interpolation.evaluate(t)


def _pid_factor(inv, prev, prev_prev, solver, error_order):
    """`inv**b1 * prev**b2 * prev_prev**b3` with diffrax's PID exponents."""
    b1 = (solver.icoeff + solver.pcoeff + solver.dcoeff) / error_order
    b2 = -(solver.pcoeff + 2 * solver.dcoeff) / error_order
    b3 = solver.dcoeff / error_order
    factor = inv**b1
    if b2 != 0:
        factor = factor * prev**b2
    if b3 != 0:
        factor = factor * prev_prev**b3
    return factor


def _has_jumps(systems) -> bool:
    # jump_ts is None or an array; known at trace time.
    probe = jax.eval_shape(jax.vmap(lambda s: s.jump_ts()), systems)
    return probe is not None
