"""Integrate one system, or a batch of them, over time and sample it on a
regular grid."""

import dataclasses
import functools
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PyTree

from .parameters import canonical
from .programs import ProgramCache, compile_tree, stores_programs, tree_key
from .solver import SolverConfig
from .solvers.fused import solve_batch
from .systems import AbstractMechanism
from .xla_settings import at_top_level, compile_time_options


class Trajectory(eqx.Module):
    """A sampled solution of one system.

    Attributes:
        ts: sample times, s, shape (n,).
        ys: states at `ts`, shape (n, state): `[x, v, *z]` for one degree of
            freedom, `[q, qd, *z]` for `dofs` of them
            (`frictionjax.systems.mechanism`).
        input_force: drive at each sample, N (or N m), shape (n,), or
            (n, inputs) for a mechanism with several inputs.
        friction_force: friction force at each sample, N (or N m), shape
            (n,), or (n, contacts) for a mechanism with several contacts.
        steps: solver steps taken (accepted + rejected).
        accepted_steps, rejected_steps: their split.
        rhs_evals: vector-field evaluations, where the solver counts them
            (-1 where it does not).
        result: diffrax result code (0 = success).
        dofs: degrees of freedom of the system (static).
    """

    ts: Float[Array, " n"]
    ys: Float[Array, "n state"]
    input_force: Float[Array, " n"]
    friction_force: Float[Array, " n"]
    steps: Int[Array, ""]
    accepted_steps: Int[Array, ""]
    rejected_steps: Int[Array, ""]
    rhs_evals: Int[Array, ""]
    result: Int[Array, ""]
    dofs: int = eqx.field(static=True, default=1)

    @property
    def x(self) -> Float[Array, " n"]:
        """Position (the first, for several degrees of freedom), m or rad."""
        return self.ys[..., 0]

    @property
    def v(self) -> Float[Array, " n"]:
        """Velocity (the first), m/s or rad/s."""
        return self.ys[..., self.dofs]

    @property
    def q(self) -> Float[Array, "n dofs"]:
        """Every generalised position, m or rad."""
        return self.ys[..., : self.dofs]

    @property
    def qd(self) -> Float[Array, "n dofs"]:
        """Every generalised velocity, m/s or rad/s."""
        return self.ys[..., self.dofs : 2 * self.dofs]

    @property
    def z(self) -> Float[Array, " n"]:
        """First internal friction state (m for bristle models), 0 if none."""
        if self.ys.shape[-1] > 2 * self.dofs:
            return self.ys[..., 2 * self.dofs]
        return jnp.zeros_like(self.ys[..., 0])

    @property
    def success(self) -> Bool[Array, ""]:
        """True where the solver reached the end without error."""
        return self.result == 0


def sample_times(duration: float, dt: float) -> Float[Array, " n"]:
    """A regular grid `0, dt, ..., duration` (s); `duration/dt` rounded."""
    n = int(round(duration / dt)) + 1
    return jnp.linspace(0.0, duration, n)


def _result_code(result) -> Int[Array, ""]:
    # diffrax results are equinox enumeration items; their integer code is the
    # only form that vmaps and round-trips through a CSV.
    return jnp.asarray(result._value, dtype=jnp.int32)


def _blocks(ts: Float[Array, " n"], per_block: int):
    """Split the grid into `(starts, block_ts)`: each block's start time and
    its `per_block` sample times, the last of which is its end (the first
    sample, t = 0, is the initial state and belongs to none); the last block
    is padded by repeating the final time."""
    n = ts.shape[0]
    k = max(1, min(per_block, n - 1))
    n_blocks = -(-(n - 1) // k)
    padded = jnp.concatenate([ts, jnp.full(n_blocks * k + 1 - n, ts[-1])])
    block_ts = padded[1:].reshape(n_blocks, k)
    return padded[:-1:k], block_ts


def _solve(
    system: AbstractMechanism,
    duration: float,
    dt: float,
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
) -> Trajectory:
    ts = sample_times(duration, dt)
    y0 = system.initial_state()
    atol = solver.atol * system.state_scale() / system.position_scale
    controller = solver.step_size_controller(atol, system.jump_ts())
    term = diffrax.ODETerm(system.vector_field)
    if solver.first_step is None:
        tnext, _ = controller.init(
            term,
            0.0,
            duration,
            y0,
            None,
            None,
            solver.solver.func,
            solver.solver.error_order(term),
        )
        first_dt = jnp.asarray(tnext, dtype=float)
    else:
        first_dt = jnp.asarray(solver.first_step, dtype=float)
    max_steps_code = _result_code(diffrax.RESULTS.max_steps_reached)
    zero = jnp.asarray(0, dtype=jnp.int32)

    def block(carry, inputs):
        y, dt_next, steps, accepted, rejected, result = carry
        t0, save_ts = inputs
        t1 = save_ts[-1]
        # A run that has failed stops: an empty interval takes no steps.
        alive = result == 0
        t1 = jnp.where(alive, t1, t0)
        save_ts = jnp.where(alive, save_ts, t0)
        sol = diffrax.diffeqsolve(
            term,
            solver.solver,
            t0=t0,
            t1=t1,
            dt0=dt_next,
            y0=y,
            saveat=diffrax.SaveAt(ts=save_ts, controller_state=True),
            stepsize_controller=controller,
            max_steps=solver.max_steps,
            adjoint=adjoint,
            throw=False,
        )
        stats = sol.stats
        steps = steps + stats["num_steps"]
        code = _result_code(sol.result)
        # The step budget is for the whole run, not for each block.
        code = jnp.where((code == 0) & (steps > solver.max_steps), max_steps_code, code)
        result = jnp.where(result == 0, code, result)
        dt_next = jnp.where(alive, solver.proposed_step(sol.controller_state), dt_next)
        carry = (
            sol.ys[-1],
            dt_next,
            steps,
            accepted + stats["num_accepted_steps"],
            rejected + stats["num_rejected_steps"],
            result,
        )
        return carry, sol.ys

    starts, block_ts = _blocks(ts, solver.samples_per_chunk)
    init = (y0, first_dt, zero, zero, zero, zero)
    (_, _, _, accepted, rejected, result), block_ys = jax.lax.scan(
        block, init, (starts, block_ts)
    )
    ys = jnp.concatenate([y0[None], block_ys.reshape(-1, y0.shape[0])])[: ts.shape[0]]
    # A failed run's samples (inf where diffrax did not reach them) become NaN
    # everywhere, so no metric can mistake them for numbers.
    ys = jnp.where(result != 0, jnp.nan, ys)
    return _trajectory(system, ts, ys, accepted, rejected, result, solver)


def _trajectory(system, ts, ys, accepted, rejected, result, solver) -> Trajectory:
    """The `Trajectory` of one run from its samples and solver counters."""
    steps = accepted + rejected
    return Trajectory(
        ts=ts,
        ys=ys,
        input_force=jax.vmap(system.input_at)(ts, ys),
        friction_force=jax.vmap(system.friction_force)(ts, ys),
        steps=steps,
        accepted_steps=accepted,
        rejected_steps=rejected,
        rhs_evals=jnp.asarray(solver.rhs_evals(steps)),
        result=result,
        dofs=system.dofs,
    )


def simulate(
    system: AbstractMechanism,
    duration: float | None = None,
    dt: float = 1e-3,
    solver: SolverConfig = SolverConfig(),
    adjoint: diffrax.AbstractAdjoint = diffrax.RecursiveCheckpointAdjoint(),
) -> Trajectory:
    """Simulate one system and sample it every `dt` seconds.

    The system's floats are made strongly typed float64 arrays first
    (`frictionjax.parameters.canonical`), so a new value of any parameter,
    however it is given (`eqx.tree_at(..., 0.2)`, `jnp.asarray(0.2)`), runs
    the solve already compiled for the system's shape.

    Args:
        system: the mechanism with its friction model and input.
        duration: horizon, s; default the system's chapter horizon
            (8 s linkage, 20 s drag).
        dt: output sample spacing, s (default 1 ms).
        solver: integrator, tolerances and step limit.
        adjoint: how to differentiate through the solve
            (`diffrax.ForwardMode()` for Jacobians by forward mode).

    Returns:
        A `Trajectory`. A failed solve (e.g. `max_steps` reached) does not
        raise: its `result` is nonzero and its samples are NaN.
    """
    if duration is None:
        duration = system.default_duration
    return _simulate(canonical(system), float(duration), float(dt), solver, adjoint)


def _simulate(system, duration, dt, solver, adjoint) -> Trajectory:
    top_level = at_top_level()
    if top_level and stores_programs():
        stored = _stored_simulation(system, duration, dt, solver, adjoint)
        if stored is not None:
            return stored
    return _simulate_program(top_level=top_level)(system, duration, dt, solver, adjoint)


_STORED_SIMULATIONS = ProgramCache(16)


def _stored_simulation(system, duration, dt, solver, adjoint) -> Trajectory | None:
    """`_solve` through a stored traced program (`frictionjax.programs`), so
    a warm start neither traces nor compiles it; kept in this process by the
    structure, static fields and shapes of its inputs. `None` where those do
    not hash (the jitted path then keys them its own way)."""
    args = (system, duration, dt, solver, adjoint)
    key = tree_key(args)
    if key is None:
        return None

    def solved_arrays(*args):
        trajectory = _solve(*args)
        # builtin containers only: jax.export stores no custom nodes
        return {name: getattr(trajectory, name) for name in _TRAJECTORY_ARRAYS}

    program = _STORED_SIMULATIONS.get(
        key,
        lambda: compile_tree(
            "simulate",
            solved_arrays,
            args,
            compiler_options=compile_time_options() or None,
        ),
    )
    return Trajectory(**program(*args), dofs=system.dofs)


_TRAJECTORY_ARRAYS = tuple(
    field.name for field in dataclasses.fields(Trajectory) if field.name != "dofs"
)


@functools.cache
def _simulate_program(top_level: bool):
    """`_solve` jitted, made at the first simulation (so that the compiler
    options are chosen after the command line has set up its cache). JAX
    takes compiler options only for a program it compiles on its own, not
    for one traced inside another (`jax.grad`, `jax.vmap`, a jit)."""

    def _simulate(system, duration, dt, solver, adjoint) -> Trajectory:
        return _solve(system, duration, dt, solver, adjoint)

    options = compile_time_options() if top_level else {}
    return eqx.filter_jit(_simulate, compiler_options=options or None)


def simulate_runs(
    build: Callable[[PyTree, PyTree], AbstractMechanism],
    base: PyTree,
    values: PyTree[Array],
    duration: float,
    dt: float,
    solver: SolverConfig,
) -> Trajectory:
    """Simulate the runs `build(base, values[i])` and sample each every `dt`
    seconds (not jitted: the building block of `simulate_batch` and the
    sweeps, called inside their compiled functions).

    Args:
        build: `(base, value) -> system`, traceable.
        base: what every run shares (e.g. the system before its swept fields
            are set).
        values: a PyTree of arrays with a leading run axis.
        duration: horizon, s.
        dt: output sample spacing, s.
        solver: integrator; its `batch_loop` chooses the fused batched loop or
            `jax.vmap` of `simulate`.

    Returns:
        A `Trajectory` whose fields carry the leading run axis.
    """
    if not solver.fuses_batches:
        solver = solver.for_wide_batches()
        adjoint = diffrax.RecursiveCheckpointAdjoint()

        def one(value):
            return _solve(build(base, value), duration, dt, solver, adjoint)

        return jax.vmap(one)(values)
    ts = sample_times(duration, dt)
    solution = solve_batch(build, base, values, ts, solver, lanes=solver.batch_lanes)

    def one(value, ys, accepted, rejected, result):
        system = build(base, value)
        return _trajectory(system, ts, ys, accepted, rejected, result, solver)

    return jax.vmap(one)(
        values,
        solution.ys,
        solution.accepted_steps,
        solution.rejected_steps,
        solution.result,
    )


_COUNTERS = ("steps", "accepted_steps", "rejected_steps", "rhs_evals", "result")


class SampledPositions(eqx.Module):
    """The first position of a batch of runs and their solver counters.

    Attributes:
        ts: sample times, s, shape (n,).
        x: first position at `ts`, m or rad, shape (runs, n); NaN where a run
            failed.
        steps, accepted_steps, rejected_steps, rhs_evals, result: as
            `Trajectory`'s, shape (runs,).
    """

    ts: Float[Array, " n"]
    x: Float[Array, "runs n"]
    steps: Int[Array, " runs"]
    accepted_steps: Int[Array, " runs"]
    rejected_steps: Int[Array, " runs"]
    rhs_evals: Int[Array, " runs"]
    result: Int[Array, " runs"]


def simulate_runs_position(
    build: Callable[[PyTree, PyTree], AbstractMechanism],
    base: PyTree,
    values: PyTree[Array],
    duration: float,
    dt: float,
    solver: SolverConfig,
) -> SampledPositions:
    """`simulate_runs`, keeping only the first position (what the sweep's
    metrics read). The fused loop then evaluates and writes that state alone
    at the samples: the other states are never sampled.

    Args: as `simulate_runs` (not jitted either).
    """
    if not solver.fuses_batches:
        trajectory = simulate_runs(build, base, values, duration, dt, solver)
        counters = {name: getattr(trajectory, name) for name in _COUNTERS}
        return SampledPositions(ts=trajectory.ts[0], x=trajectory.x, **counters)
    ts = sample_times(duration, dt)
    solution = solve_batch(
        build, base, values, ts, solver, lanes=solver.batch_lanes, components=(0,)
    )
    steps = solution.steps
    return SampledPositions(
        ts=ts,
        x=solution.ys[..., 0],
        steps=steps,
        accepted_steps=solution.accepted_steps,
        rejected_steps=solution.rejected_steps,
        rhs_evals=solver.rhs_evals(steps),
        result=solution.result,
    )


def _run_of(systems: AbstractMechanism, index) -> AbstractMechanism:
    """Run `index` of a batch of systems (array leaves with a leading axis)."""
    return jax.tree.map(lambda leaf: leaf[index], systems)


def simulate_batch(
    systems: AbstractMechanism,
    duration: float | None = None,
    dt: float = 1e-3,
    solver: SolverConfig = SolverConfig(),
) -> Trajectory:
    """Simulate a batch of systems and sample each every `dt` seconds.

    Args:
        systems: one system whose array leaves carry a leading batch axis
            (e.g. `jax.vmap(lambda p: eqx.tree_at(..., system, p))(values)`).
        duration: horizon, s; default the systems' chapter horizon.
        dt: output sample spacing, s.
        solver: integrator; its `batch_loop` chooses between the fused batched
            Rosenbrock loop (`frictionjax.solvers.fused`, the default where
            the solver allows it) and `jax.vmap` of `simulate`, and
            `batch_lanes` how many runs the fused loop steps at once.

    Returns:
        A `Trajectory` whose fields carry the leading batch axis, as
        `jax.vmap(simulate)` returns it. Forward only: for gradients through
        a batch, `jax.vmap` `simulate` (its loop is checkpointed), with
        `solver.for_wide_batches()` for more than a few runs.
    """
    if duration is None:
        duration = systems.default_duration
    return _simulate_batch(canonical(systems), float(duration), float(dt), solver)


@eqx.filter_jit
def _simulate_batch(systems, duration, dt, solver) -> Trajectory:
    runs = jax.tree.leaves(eqx.filter(systems, eqx.is_array))[0].shape[0]
    return simulate_runs(_run_of, systems, jnp.arange(runs), duration, dt, solver)
