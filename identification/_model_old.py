"""From experiments to systems, and the batched weighted residuals.

Each experiment becomes a `frictionjax` system whose every float is a JAX
array, so one compiled residual function serves every parameter value.
Experiments of the same shape (system, friction model, release profile, number
of samples) are stacked into one `ExperimentBatch` and simulated under `vmap`.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import AbstractSystem, SolverConfig
from frictionjax.models import (
    SYSTEM_FIELDS,
    SYSTEMS,
    friction_from_values,
    make_forcing,
    replace_parameters,
)

from .experiments import MODEL_PARAMETERS, Experiment, Record


def build_system(experiment: Experiment, friction_values: dict) -> AbstractSystem:
    """The system of one experiment with the given friction parameters.

    Args:
        experiment: its system kind, input (release_time + profile, or u) and
            known overrides.
        friction_values: every parameter of the experiment's friction model,
            by name (`MODEL_PARAMETERS`), SI units (N/m, N s/m, N, m/s).

    Returns:
        A `Linkage` or `DragSystem` with all floats as float64 arrays.
    """
    names = MODEL_PARAMETERS[experiment.model]
    friction = friction_from_values(
        experiment.model, {name: friction_values[name] for name in names}
    )
    cls = SYSTEMS[experiment.system]
    fields = {
        name: jnp.asarray(getattr(cls, name), dtype=float)
        for name in SYSTEM_FIELDS[experiment.system].values()
    }
    fields.update({k: jnp.asarray(v, dtype=float) for k, v in experiment.known.items()})
    if experiment.system == "linkage":
        release = jnp.asarray(experiment.release_time, dtype=float)
        fields["forcing"] = make_forcing(experiment.profile, release)
    else:
        fields["speed"] = jnp.asarray(experiment.speed, dtype=float)
    return cls(friction=friction, **fields)


def solve_at(
    system: AbstractSystem,
    ts: Float[Array, " n"],
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
    t_end: Float[Array, ""] | None = None,
) -> tuple[Float[Array, " n"], Array]:
    """Position of `system` at the sample times `ts` (s) from t = 0.

    Args:
        system: the mechanism.
        ts: increasing sample times, s (need not be regular).
        solver: integrator and tolerances (`SolverConfig`).
        adjoint: how to differentiate (`diffrax.ForwardMode()` for `jacfwd`).
        t_end: integrate only to this time, s (samples after it repeat the
            state at `t_end`); a traced value, so a continuation in record
            length does not recompile. Default: the last sample.

    Returns:
        `(x, ok)`: positions (m), NaN where the solve failed, and whether it
        succeeded.
    """
    t1 = ts[-1] if t_end is None else jnp.minimum(t_end, ts[-1])
    ys, ok = solve_states(
        system, system.initial_state(), 0.0, t1, jnp.minimum(ts, t1), solver, adjoint
    )
    x = jnp.where(ok, ys[:, 0], jnp.nan)
    return x, ok


def solve_states(
    system: AbstractSystem,
    y0: Float[Array, " state"],
    t0,
    t1,
    save_ts: Float[Array, " n"],
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
) -> tuple[Float[Array, "n state"], Array]:
    """States `[x, v, *z]` of `system` at `save_ts` (s, within `[t0, t1]`)
    from `y0` at `t0`, integrated to `t1`; and whether the solve succeeded
    (the states are not masked where it failed)."""
    atol = solver.atol * system.state_scale() / system.position_scale
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(system.vector_field),
        solver.solver,
        t0=t0,
        t1=t1,
        dt0=solver.first_step,
        y0=y0,
        saveat=diffrax.SaveAt(ts=save_ts),
        stepsize_controller=solver.step_size_controller(atol, system.jump_ts()),
        max_steps=solver.max_steps,
        adjoint=adjoint,
        throw=False,
    )
    return sol.ys, sol.result == diffrax.RESULTS.successful


class ExperimentBatch(eqx.Module):
    """Experiments of one shape, stacked along a leading axis for `vmap`.

    Attributes:
        names: experiment names (static).
        systems: the systems, every array leaf with a leading batch axis.
        ts: sample times, s, shape (batch, n).
        x: measured positions, m, shape (batch, n).
        weight: 1/noise_sd per experiment, 1/m, shape (batch,).
    """

    names: tuple = eqx.field(static=True)
    systems: AbstractSystem
    ts: Float[Array, "batch n"]
    x: Float[Array, "batch n"]
    weight: Float[Array, " batch"]

    @property
    def size(self) -> int:
        """Number of residuals (samples over all experiments of the batch)."""
        return int(np.prod(self.x.shape))


def group_key(experiment: Experiment, record: Record) -> tuple:
    """Experiments with the same key can share one vmapped simulation."""
    return (
        experiment.system,
        experiment.model,
        experiment.profile if experiment.system == "linkage" else None,
        tuple(sorted(experiment.known)),
        record.t.size,
    )


def batch_axis(leaf) -> int | None:
    """The `vmap` axis of a leaf of stacked systems: 0 for an array with a
    leading batch axis; `None` (shared) for a Python float or a 0-d array,
    which is what the float becomes where a transformation turns the systems'
    leaves into arrays (optimistix's `custom_jvp` arguments do)."""
    return 0 if eqx.is_array(leaf) and leaf.ndim > 0 else None


def _stack(*leaves):
    # A Python float shared by every system (a Stribeck exponent of 2, held
    # static by `stribeck_exponent`) stays one Python float; anything else
    # gets a leading batch axis.
    first = leaves[0]
    if isinstance(first, float) and all(leaf == first for leaf in leaves):
        return first
    # A leaf that is no number (a network's activation function) is shared.
    if not eqx.is_array_like(first) and all(leaf is first for leaf in leaves):
        return first
    return jnp.stack(leaves)


def make_batches(experiments, records, friction_values: dict) -> list:
    """Group experiments of the same shape into `ExperimentBatch`es.

    Args:
        experiments: `Experiment`s.
        records: their `Record`s, same order.
        friction_values: the starting value of every friction parameter.

    Returns:
        A list of batches, in order of first appearance.
    """
    groups: dict = {}
    for experiment, record in zip(experiments, records):
        groups.setdefault(group_key(experiment, record), []).append(
            (experiment, record)
        )
    batches = []
    for members in groups.values():
        systems = [build_system(e, friction_values) for e, _ in members]
        stacked = jax.tree.map(_stack, *systems)
        batches.append(
            ExperimentBatch(
                names=tuple(e.name for e, _ in members),
                systems=stacked,
                ts=jnp.asarray(np.stack([r.t for _, r in members])),
                x=jnp.asarray(np.stack([r.x for _, r in members])),
                weight=jnp.asarray([1.0 / e.noise_sd for e, _ in members]),
            )
        )
    return batches


def with_friction(system: AbstractSystem, names: tuple, values) -> AbstractSystem:
    """`system` with the friction parameters `names` (`MODEL_PARAMETERS`'
    spelling: a GMS element's `k_2` is entry 1 of the field `k`) replaced by
    `values`."""
    friction = replace_parameters(system.friction, names, values)
    return eqx.tree_at(lambda s: s.friction, system, replace=friction)


def batch_positions(
    batch: ExperimentBatch,
    names: tuple,
    values: Float[Array, " p"],
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
    t_end=None,
) -> tuple[Float[Array, "batch n"], Array]:
    """Simulated positions (m) of every experiment of `batch` at its sample
    times, with the friction parameters `names` set to `values` (SI)."""

    def one(system, ts):
        return solve_at(
            with_friction(system, names, values), ts, solver, adjoint, t_end
        )

    return eqx.filter_vmap(one, in_axes=(batch_axis, 0))(batch.systems, batch.ts)


@eqx.filter_jit
def simulated_positions(
    batch: ExperimentBatch,
    names: tuple,
    values: Float[Array, " p"],
    solver: SolverConfig,
) -> tuple[Float[Array, "batch n"], Array]:
    """`batch_positions` with the default adjoint, compiled once per batch
    shape: the forward simulation that `synth` and `compare` run."""
    return batch_positions(
        batch, names, values, solver, diffrax.RecursiveCheckpointAdjoint()
    )


def batch_residuals(
    batch: ExperimentBatch,
    names: tuple,
    values: Float[Array, " p"],
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
    t_end=None,
) -> tuple[Float[Array, "batch n"], Array]:
    """Weighted residuals `(x_model - x_data)/noise_sd` of `batch`, zero for
    samples after `t_end`; and the per-experiment success flags."""
    x, ok = batch_positions(batch, names, values, solver, adjoint, t_end)
    residual = (x - batch.x) * batch.weight[:, None]
    if t_end is not None:
        residual = jnp.where(batch.ts <= t_end, residual, 0.0)
    return residual, ok
