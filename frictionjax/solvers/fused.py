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

It follows `frictionjax.simulate` with the same `SolverConfig` (PID gains,
tolerances per state, proposals rounded to the step lattice, steps clipped to
the input's kinks, the step budget) but is not the same discretisation:

- a run is one solve, not a scan of blocks, so no step is cut to a block's end
  and the PID history is never restarted;
- a step cut short by a kink or the end is followed by the longer of its own
  proposal and the one made before the cut (what `simulate` does only at a
  block's start, through `ProposalRecorder`);
- a step lands exactly on a kink and the next starts from it (diffrax's
  `ClipStepSizeController` stops just before it and restarts just after);
- any non-finite candidate state rejects the step;
- a run that fails by its step budget reports `max_steps + 1` steps.

Both are checked against the same SciPy Radau references
(`tests/test_fused.py`). It is forward only: reverse-mode differentiation of a
`while_loop` is not defined (the fits go through `simulate`, whose diffrax
loop is checkpointed); forward mode (`jax.jvp`) goes through.
"""

from collections.abc import Callable
from typing import TYPE_CHECKING

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, PyTree

if TYPE_CHECKING:
    from ..solver import SolverConfig
    from ..systems import AbstractSystem

from .resumable import round_to_lattice
from .rosenbrock import AbstractRosenbrock, RosenbrockInterpolation

SAMPLES_PER_PASS = 8
"""Output samples written per scatter; a step that covers more loops again."""

FEW_KINKS = 8
"""Kinks per run up to which the next one is found by comparing all."""

_FACTORMIN, _FACTORMAX, _SAFETY = 0.2, 10.0, 0.9  # diffrax.PIDController's


class BatchSolution(eqx.Module):
    """Samples and counters of a batch of runs (leading axis: the run).

    Attributes:
        ys: states `[x (m), v (m/s), *z]` at the sample times, shape
            (batch, n, state); NaN where a run failed.
        steps, accepted_steps, rejected_steps: solver steps per run.
        result: diffrax result code per run (0 = success).
    """

    ys: Float[Array, "batch n state"]
    steps: Int[Array, " batch"]
    accepted_steps: Int[Array, " batch"]
    rejected_steps: Int[Array, " batch"]
    result: Int[Array, " batch"]


def _code(result) -> int:
    """The integer code of a diffrax result (what `Trajectory.result` holds)."""
    return int(result._value)


def solve_batch(
    build: Callable[[PyTree, PyTree], "AbstractSystem"],
    base: PyTree,
    values: PyTree[Array],
    ts: Float[Array, " n"],
    solver: "SolverConfig",
    lanes: int | None = None,
    components: tuple[int, ...] | None = None,
) -> BatchSolution:
    """Integrate the runs `build(base, values[i])` (each a
    `frictionjax.systems` system) from `ts[0] = 0` to `ts[-1]` (s) and sample
    them at `ts`.

    The runs are queued over `lanes` lanes: each loop iteration steps one run
    per lane, and a lane whose run ends takes the next run of the queue, so
    runs of unequal cost keep every lane busy until the queue is empty (a
    plain batch waits for its dearest run). A lane holds its run's `values`
    and builds the system from them: what depends on `base` alone stays one
    scalar for the whole batch instead of a gathered array.

    Args:
        build: `(base, value) -> system`, traceable.
        base: what every run shares (any PyTree, e.g. a system).
        values: a PyTree of arrays with a leading run axis.
        ts: sample times, s, increasing; `ts[0]` must be 0 (the initial
            state is stored there, not checked: `ts` may be traced).
        solver: a `frictionjax.SolverConfig` with a Rosenbrock solver and an
            adaptive step (`fixed_step=None`).
        lanes: runs stepped at once, clamped to 1..runs; default every run.
        components: the state components sampled into `ys` (indices into
            the state), default all. A sweep that wants only metrics of a
            position samples that one: the dense output is evaluated and
            written for it alone.

    Returns:
        A `BatchSolution`, runs in the order of `values`; `ys` holds the
        `components` in their order.
    """
    method = solver.solver
    if not isinstance(method, AbstractRosenbrock) or solver.fixed_step is not None:
        raise ValueError(
            "solver: the batched loop needs a Rosenbrock solver with an adaptive "
            f"step, got {type(method).__name__} with fixed_step={solver.fixed_step}"
        )
    method = method.for_wide_batches()
    n_samples = ts.shape[0]
    t_end = ts[-1]

    def per_run(fn):
        """`fn(system, *args)` mapped over runs given by their values; the
        system is built inside the map, so its static leaves stay static."""
        return jax.vmap(lambda value, *args: fn(build(base, value), *args))

    y0 = per_run(lambda s: s.initial_state())(values)
    runs, width = y0.shape
    width_lanes = runs if lanes is None else max(1, min(int(lanes), runs))
    atol = per_run(lambda s: solver.atol * s.state_scale() / s.position_scale)(values)
    rtol = solver.rtol
    error_order = method.error_order(None)
    jumps = per_run(lambda s: s.jump_ts())(values)  # None for a smooth input
    if jumps is not None and jumps.shape[1] > FEW_KINKS:
        jumps = jnp.sort(jumps, axis=1)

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

        h0 = per_run(first)(values, y0, atol)
    else:
        h0 = jnp.full(runs, solver.first_step, dtype=y0.dtype)

    kept = _state_index(components, width)
    offsets = jnp.arange(SAMPLES_PER_PASS, dtype=jnp.int32)
    max_steps_code = _code(diffrax.RESULTS.max_steps_reached)
    run_zero = jnp.zeros(runs, dtype=jnp.int32)

    def fresh(run):
        """Lane state at the start of `run` (clamped to a valid index)."""
        r = jnp.minimum(run, runs - 1)
        one = jnp.ones_like(h0[r])
        return dict(
            t=jnp.zeros_like(h0[r]),
            y=y0[r],
            h=h0[r],
            # PID state: the previous two inverse scaled errors (diffrax's).
            prev=one,
            prev_prev=one,
            next_sample=jnp.ones_like(r),
            accepted=jnp.zeros_like(r),
            rejected=jnp.zeros_like(r),
            result=jnp.zeros_like(r),
        )

    run_of_lane = jnp.arange(width_lanes, dtype=jnp.int32)
    carry = dict(
        lane=fresh(run_of_lane),
        run=run_of_lane,
        lane_values=_take((values, atol, jumps), run_of_lane),
        queued=jnp.asarray(width_lanes, dtype=jnp.int32),
        done=jnp.zeros(width_lanes, dtype=bool),
        ys=jnp.zeros((runs, n_samples) + y0[:, kept].shape[1:], dtype=y0.dtype)
        .at[:, 0]
        .set(y0[:, kept]),
        accepted=run_zero,
        rejected=run_zero,
        result=run_zero,
    )

    def running(c):
        return jnp.any(c["run"] < runs)

    def stepping(c):
        return jnp.any(c["run"] < runs) & ~jnp.any(c["done"])

    def step(c):
        lane, run = c["lane"], c["run"]
        alive = run < runs
        r = jnp.minimum(run, runs - 1)
        lane_values, lane_atol, lane_jumps = c["lane_values"]
        t, y = lane["t"], lane["y"]
        h = jnp.minimum(lane["h"], t_end - t)
        t1 = jnp.where(h >= t_end - t, t_end, t + h)
        if jumps is not None:
            next_jump = _next_kink(lane_jumps, t)
            t1 = jnp.where(next_jump < t1, next_jump, t1)
        t1 = jnp.where(alive, t1, t)
        h = t1 - t
        y1, y_err, k = per_run(one_step)(lane_values, t, t1, y)

        # diffrax.PIDController.adapt_step_size, lane by lane.
        finite = jnp.all(jnp.isfinite(y1), axis=1)
        y1_safe = jnp.where(finite[:, None], y1, y)
        scale = lane_atol + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1_safe))
        error = jnp.sqrt(jnp.mean((y_err / scale) ** 2, axis=1))
        error = jnp.where(finite, error, jnp.inf)
        keep = (error < 1) & alive
        inv = 1 / error
        factor = _SAFETY * _pid_factor(
            inv, lane["prev"], lane["prev_prev"], solver, error_order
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
        # nothing about the step the solution allows; `lane["h"]` is the
        # step proposed before the cut.
        shortened = keep & (h < lane["h"])
        new_h = jnp.where(shortened, jnp.maximum(new_h, lane["h"]), new_h)
        inv = jnp.where((inv == 0) | jnp.isinf(inv), 1.0, inv)

        # The samples in (t, t1] of the accepted steps.
        interpolation = RosenbrockInterpolation(
            t0=t, t1=t1, y0=y[:, kept], y1=y1[:, kept], k=k[..., kept]
        )

        def pending(state):
            _, nxt = state
            at = ts[jnp.minimum(nxt, n_samples - 1)]
            return jnp.any(keep & (nxt < n_samples) & (at <= t1))

        def write(state):
            out, nxt = state
            index = nxt[:, None] + offsets
            at = ts[jnp.minimum(index, n_samples - 1)]
            covered = keep[:, None] & (index < n_samples) & (at <= t1[:, None])
            samples = jax.vmap(jax.vmap(_value, (None, 0)), (0, 0))(interpolation, at)
            target = jnp.where(covered, index, n_samples)
            out = out.at[r[:, None], target].set(samples, mode="drop")
            return out, nxt + jnp.sum(covered, axis=1, dtype=jnp.int32)

        ys, nxt = jax.lax.while_loop(pending, write, (c["ys"], lane["next_sample"]))

        accepted = lane["accepted"] + keep.astype(jnp.int32)
        rejected = lane["rejected"] + (alive & ~keep).astype(jnp.int32)
        result = jnp.where(
            (lane["result"] == 0) & (accepted + rejected > solver.max_steps),
            max_steps_code,
            lane["result"],
        )
        t_new = jnp.where(keep, t1, t)
        lane = dict(
            t=t_new,
            y=jnp.where(keep[:, None], y1, y),
            h=jnp.where(alive, new_h, lane["h"]),
            prev=jnp.where(keep, inv, lane["prev"]),
            prev_prev=jnp.where(keep, lane["prev"], lane["prev_prev"]),
            next_sample=nxt,
            accepted=accepted,
            rejected=rejected,
            result=result,
        )

        done = alive & ((t_new >= t_end) | (result != 0))
        return dict(c, lane=lane, ys=ys, done=done)

    def swap(c):
        """Record the runs that ended (`done` lanes) and give their lanes the
        next queued runs."""
        lane, run, done = c["lane"], c["run"], c["done"]
        slot = jnp.where(done, run, runs)
        record = {
            name: c[name].at[slot].set(lane[name], mode="drop")
            for name in ("accepted", "rejected", "result")
        }
        rank = jnp.cumsum(done.astype(jnp.int32)) - 1
        run = jnp.where(done, jnp.minimum(c["queued"] + rank, runs), run)
        swapped = (fresh(run), _take((values, atol, jumps), run))
        lane, lane_values = jax.tree.map(
            lambda new, old: jnp.where(
                jnp.reshape(done, done.shape + (1,) * (old.ndim - 1)), new, old
            ),
            swapped,
            (lane, c["lane_values"]),
        )
        return dict(
            c,
            lane=lane,
            run=run,
            lane_values=lane_values,
            queued=c["queued"] + jnp.sum(done, dtype=jnp.int32),
            done=jnp.zeros_like(done),
            **record,
        )

    def run_until_one_ends(c):
        # Step until some run ends, then swap: the swap's gathers and resets
        # run once per ended run, not once per step.
        return swap(jax.lax.while_loop(stepping, step, c))

    final = jax.lax.while_loop(running, run_until_one_ends, carry)
    failed = final["result"] != 0
    return BatchSolution(
        ys=jnp.where(failed[:, None, None], jnp.nan, final["ys"]),
        steps=final["accepted"] + final["rejected"],
        accepted_steps=final["accepted"],
        rejected_steps=final["rejected"],
        result=final["result"],
    )


def _next_kink(kinks: Float[Array, "lanes k"], t: Float[Array, " lanes"]):
    """The first of each lane's kinks after `t` (s), `inf` if none: a compare
    of all of them for a few, a binary search of the sorted ones for a table
    (a tabulated force has a kink at every sample)."""
    if kinks.shape[1] <= FEW_KINKS:
        return jnp.min(jnp.where(kinks > t[:, None], kinks, jnp.inf), axis=1)

    def first_after(row, time):
        return jnp.searchsorted(row, time, side="right", method="scan_unrolled")

    index = jax.vmap(first_after)(kinks, t)
    found = jnp.take_along_axis(
        kinks, jnp.minimum(index, kinks.shape[1] - 1)[:, None], axis=1
    )[:, 0]
    return jnp.where(index < kinks.shape[1], found, jnp.inf)


def _state_index(components: tuple[int, ...] | None, width: int):
    """`components` as an index into a state of `width`: a slice where they
    are contiguous (a view, not a gather), else an index array."""
    if components is None:
        return slice(None)
    components = tuple(int(c) for c in components)
    if not components or any(not 0 <= c < width for c in components):
        raise ValueError(f"components: indices in 0..{width - 1}, got {components}")
    first = components[0]
    if components == tuple(range(first, first + len(components))):
        return slice(first, first + len(components))
    return jnp.asarray(components, dtype=jnp.int32)


def _take(tree, run):
    """The leaves of `tree` (leading run axis) at runs `run`, clamped."""

    def take(leaf):
        return leaf[jnp.minimum(run, leaf.shape[0] - 1)]

    return jax.tree.map(take, tree)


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
