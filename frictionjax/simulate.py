"""Integrate one system over time and sample it on a regular grid."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .solver import SolverConfig
from .systems import AbstractSystem


class Trajectory(eqx.Module):
    """A sampled solution of one system.

    Attributes:
        ts: sample times, s, shape (n,).
        ys: states `[x, v, *z]` at `ts`, shape (n, 2 + state_size).
        input_force: drive F(t), N, shape (n,).
        friction_force: Ff at each sample, N, shape (n,).
        steps: solver steps taken (accepted + rejected).
        accepted_steps, rejected_steps: their split.
        rhs_evals: vector-field evaluations, where the solver counts them
            (-1 where it does not).
        result: diffrax result code (0 = success).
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

    @property
    def x(self) -> Float[Array, " n"]:
        """Position, m."""
        return self.ys[..., 0]

    @property
    def v(self) -> Float[Array, " n"]:
        """Velocity, m/s."""
        return self.ys[..., 1]

    @property
    def z(self) -> Float[Array, " n"]:
        """First internal friction state (m for bristle models), 0 if none."""
        if self.ys.shape[-1] > 2:
            return self.ys[..., 2]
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


def _solve(
    system: AbstractSystem,
    duration: float,
    dt: float,
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
) -> Trajectory:
    ts = sample_times(duration, dt)
    y0 = system.initial_state()
    atol = solver.atol * system.state_scale() / system.position_scale
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(system.vector_field),
        solver.solver,
        t0=0.0,
        t1=duration,
        dt0=solver.dt0,
        y0=y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=solver.step_size_controller(atol, system.jump_ts()),
        max_steps=solver.max_steps,
        adjoint=adjoint,
        throw=False,
    )
    ys = sol.ys
    failed = sol.result != diffrax.RESULTS.successful
    # A failed run's unreached samples are inf in diffrax; make them NaN so no
    # metric can mistake them for numbers.
    ys = jnp.where(failed, jnp.nan, ys)
    input_force = jax.vmap(system.input_force)(ts, ys[:, 0])
    friction_force = jax.vmap(system.friction_force)(ts, ys)
    stats = sol.stats
    return Trajectory(
        ts=ts,
        ys=ys,
        input_force=input_force,
        friction_force=friction_force,
        steps=jnp.asarray(stats["num_steps"]),
        accepted_steps=jnp.asarray(stats["num_accepted_steps"]),
        rejected_steps=jnp.asarray(stats["num_rejected_steps"]),
        rhs_evals=jnp.asarray(solver.rhs_evals(stats["num_steps"])),
        result=_result_code(sol.result),
    )


@eqx.filter_jit
def simulate(
    system: AbstractSystem,
    duration: float | None = None,
    dt: float = 1e-3,
    solver: SolverConfig = SolverConfig(),
    adjoint: diffrax.AbstractAdjoint = diffrax.RecursiveCheckpointAdjoint(),
) -> Trajectory:
    """Simulate one system and sample it every `dt` seconds.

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
    return _solve(system, float(duration), float(dt), solver, adjoint)
