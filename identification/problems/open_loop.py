"""Open-loop records: each experiment's system integrated from its initial
state, its measured signals compared with the record.

Experiments of the same shape (the same system class and structure, the same
signals and number of samples) are stacked into one `RecordBatch` and
simulated under `vmap`. A parameter every experiment shares enters the
batch's simulation unbatched; a value per experiment (a per-record offset)
is gathered per row.
"""

from collections.abc import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from frictionjax import AbstractSystem, SolverConfig
from frictionjax.parameters import canonical

from ..fields import set_values
from ..observables import Observable, check_observable, observe
from ._base import AbstractResidualProblem, ParameterSet, ResidualLayout, Signals
from ._resolve import resolve_parameters


def solve_states(
    system: AbstractSystem,
    y0: Float[Array, " state"],
    t0,
    t1,
    save_ts: Float[Array, " n"],
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
) -> tuple[Float[Array, "n state"], Array]:
    """States of `system` at `save_ts` (s, within `[t0, t1]`) from `y0` at
    `t0`, integrated to `t1`; and whether the solve succeeded (the states
    are not masked where it failed)."""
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


def solve_record(
    system: AbstractSystem,
    ts: Float[Array, " n"],
    observables: tuple,
    solver: SolverConfig,
    adjoint: diffrax.AbstractAdjoint,
    t_end=None,
) -> tuple[Float[Array, "n signals"], Array]:
    """The `observables` of `system` at the sample times `ts` (s) from t = 0,
    integrated to `t_end` (a traced value: samples after it repeat the state
    there; default the last sample); NaN where the solve failed, and whether
    it succeeded."""
    t1 = ts[-1] if t_end is None else jnp.minimum(t_end, ts[-1])
    ys, ok = solve_states(
        system, system.initial_state(), 0.0, t1, jnp.minimum(ts, t1), solver, adjoint
    )
    signals = observe(observables, system, ts, ys)
    return jnp.where(ok, signals, jnp.nan), ok


def batch_axis(leaf) -> int | None:
    """The `vmap` axis of a leaf of stacked systems: 0 for an array with a
    leading batch axis; `None` (shared) for a Python float or a 0-d array,
    which is what the float becomes where a transformation turns the systems'
    leaves into arrays (optimistix's `custom_jvp` arguments do)."""
    return 0 if eqx.is_array(leaf) and leaf.ndim > 0 else None


def stack_leaves(*leaves):
    """One leaf of stacked systems: a Python float shared by every system (a
    Stribeck exponent of 2, held static) stays one Python float, a leaf that
    is no number (a network's activation function) is shared, anything else
    gets a leading batch axis."""
    first = leaves[0]
    if isinstance(first, float) and all(leaf == first for leaf in leaves):
        return first
    if not eqx.is_array_like(first) and all(leaf is first for leaf in leaves):
        return first
    return jnp.stack(leaves)


def stack_systems(systems: Sequence) -> eqx.Module:
    """The systems (of one structure) as one with a leading batch axis."""
    return jax.tree.map(stack_leaves, *systems)


class RecordBatch(eqx.Module):
    """Experiments of one shape, stacked along a leading axis for `vmap`.

    Attributes:
        names: experiment names.
        systems: the systems, every array leaf with a leading batch axis.
        ts: sample times, s, shape (batch, n).
        data: the measured signals, shape (batch, n, signals).
        weight: 1/noise_sd of each signal, shape (batch, signals).
        observables: what is measured (`identification.observables`).
        shared_paths: where each shared coordinate lies in the systems.
        shared_index: the `theta` index of each.
        row_paths: where each per-experiment coordinate lies.
        row_index: the `theta` index of each, per row, shape (batch, q).
    """

    names: tuple = eqx.field(static=True)
    systems: eqx.Module
    ts: Float[Array, "batch n"]
    data: Float[Array, "batch n signals"]
    weight: Float[Array, "batch signals"]
    observables: tuple = eqx.field(static=True)
    shared_paths: tuple = eqx.field(static=True)
    shared_index: tuple = eqx.field(static=True)
    row_paths: tuple = eqx.field(static=True)
    row_index: Int[Array, "batch q"]

    @property
    def size(self) -> int:
        """Number of residuals (samples times signals over the batch)."""
        return int(np.prod(self.data.shape))

    @property
    def x(self) -> Float[Array, "batch n"]:
        """The first measured signal (the position where it is measured)."""
        return self.data[..., 0]

    def simulate(self, values, solver, adjoint, t_end=None):
        """The simulated signals (batch, n, signals) at the fitted `values`,
        and each row's success flag.

        A shared scalar field is set once on the stacked systems, where it
        becomes unbatched (`batch_axis`); an entry of a shared array field is
        set inside the map with the same value for every row, and each row's
        own values are gathered by `row_index`."""
        pairs = list(zip(self.shared_index, self.shared_paths))
        scalar = [(i, p) for i, p in pairs if p.entry is None]
        entries = [(i, p) for i, p in pairs if p.entry is not None]
        systems = set_values(
            self.systems, [p for _, p in scalar], [values[i] for i, _ in scalar]
        )
        entry_values = [values[i] for i, _ in entries]
        rows = values[self.row_index]

        def one(system, ts, own):
            system = set_values(system, [p for _, p in entries], entry_values)
            system = set_values(system, self.row_paths, own)
            return solve_record(system, ts, self.observables, solver, adjoint, t_end)

        return eqx.filter_vmap(one, in_axes=(batch_axis, 0, 0))(systems, self.ts, rows)


class OpenLoopProblem(AbstractResidualProblem):
    """Weighted residuals `(signal_model - signal_data)/noise_sd` of open-loop
    records, over batches of experiments.

    Attributes:
        batches: the `RecordBatch`es.
        parameters: the fitted parameters.
        solver: the integrator of every simulation.
        noise_given: every experiment gave its noise levels.
    """

    batches: list
    parameters: ParameterSet
    solver: SolverConfig
    noise_given: bool = eqx.field(static=True, default=True)

    def residuals(self, theta, t_end=None, adjoint=None):
        if adjoint is None:
            adjoint = diffrax.RecursiveCheckpointAdjoint()
        values = self.parameters.values(theta)
        parts, oks = [], []
        for batch in self.batches:
            simulated, ok = batch.simulate(values, self.solver, adjoint, t_end)
            residual = (simulated - batch.data) * batch.weight[:, None, :]
            if t_end is not None:
                residual = jnp.where(batch.ts[..., None] <= t_end, residual, 0.0)
            parts.append(residual.reshape(-1))
            oks.append(jnp.all(ok))
        return jnp.concatenate(parts), jnp.all(jnp.stack(oks))

    @property
    def size(self) -> int:
        return sum(b.size for b in self.batches)

    def parts(self) -> tuple["OpenLoopProblem", ...]:
        """One problem per batch of records (experiments of one shape)."""
        if len(self.batches) == 1:
            return (self,)
        return tuple(eqx.tree_at(lambda p: p.batches, self, [b]) for b in self.batches)

    @property
    def noise_known(self) -> bool:
        return self.noise_given

    def split_residuals(self, residuals) -> list[np.ndarray]:
        """The flattened `residuals` as one array per batch, shaped like its
        data (experiments, samples, signals)."""
        parts, offset = [], 0
        for batch in self.batches:
            part = np.asarray(residuals[offset : offset + batch.size])
            parts.append(part.reshape(batch.data.shape))
            offset += batch.size
        return parts

    def curves(self, residuals) -> dict:
        """`{name: (t, data, model)}` of each experiment's measured signals
        (its position, usually), from `residuals` at the fitted parameters:
        no further simulation. An experiment's second and further signals
        are named `"name: column"`."""
        out = {}
        for batch, r in zip(self.batches, self.split_residuals(residuals)):
            data = np.asarray(batch.data)
            model = data + r / np.asarray(batch.weight)[:, None, :]
            ts = np.asarray(batch.ts)
            for i, name in enumerate(batch.names):
                for j, observable in enumerate(batch.observables):
                    key = name if j == 0 else f"{name}: {observable.column}"
                    out[key] = (ts[i], data[i, :, j], model[i, :, j])
        return out

    def placements(self) -> dict:
        out = {}
        for batch in self.batches:
            shared = list(zip(batch.shared_index, batch.shared_paths))
            index = np.asarray(batch.row_index)
            for i, name in enumerate(batch.names):
                out[name] = shared + list(zip(index[i].tolist(), batch.row_paths))
        return out

    def systems_at(self, theta) -> dict:
        values = np.asarray(self.parameters.values(jnp.asarray(theta, dtype=float)))
        out = {}
        for batch in self.batches:
            index = np.asarray(batch.row_index)
            for i, name in enumerate(batch.names):
                # rows taken on the host: indexing JAX arrays compiles a
                # gather per shape
                system = jax.tree.map(
                    lambda a: (
                        jnp.asarray(np.asarray(a)[i]) if batch_axis(a) == 0 else a
                    ),
                    batch.systems,
                )
                paths = batch.shared_paths + batch.row_paths
                own = [values[j] for j in batch.shared_index] + [
                    values[j] for j in index[i]
                ]
                out[name] = set_values(system, paths, [float(v) for v in own])
        return out

    def layout(self) -> ResidualLayout:
        times, series, names = [], [], []
        for batch in self.batches:
            rows, n, signals = batch.data.shape
            ts = np.asarray(batch.ts)
            times.append(np.broadcast_to(ts[:, :, None], (rows, n, signals)).ravel())
            ids = len(names) + np.arange(rows * signals).reshape(rows, 1, signals)
            series.append(np.broadcast_to(ids, (rows, n, signals)).ravel())
            names += [name for name in batch.names for _ in range(signals)]
        return ResidualLayout(
            np.concatenate(times), np.concatenate(series), tuple(names)
        )

    def signals(self, theta) -> list[Signals]:
        simulated = simulated_signals(self, jnp.asarray(theta, dtype=float))
        out = {}
        for batch, (sim, ok) in zip(self.batches, simulated):
            sim, ok = np.asarray(sim), np.asarray(ok)
            data, ts = np.asarray(batch.data), np.asarray(batch.ts)
            for i, name in enumerate(batch.names):
                columns = [o.column for o in batch.observables]
                out[name] = Signals(
                    name=name,
                    t=ts[i],
                    measured={c: data[i, :, j] for j, c in enumerate(columns)},
                    simulated={c: sim[i, :, j] for j, c in enumerate(columns)},
                    ok=bool(ok[i]),
                )
        return list(out.values())


@eqx.filter_jit
def simulated_signals(problem: OpenLoopProblem, theta):
    """Per batch, the simulated signals at `theta` and the success flags (the
    forward simulation `synth`, `score` and `compare` run)."""
    values = problem.parameters.values(theta)
    adjoint = diffrax.RecursiveCheckpointAdjoint()
    return [b.simulate(values, problem.solver, adjoint) for b in problem.batches]


def _shape_key(experiment) -> tuple:
    """Experiments with the same key share one vmapped simulation: the same
    tree structure, leaf shapes and static numbers, signals and samples."""
    leaves, treedef = jax.tree.flatten(experiment.system)
    shapes = tuple(
        ("array", np.shape(leaf), str(np.asarray(leaf).dtype))
        if eqx.is_array(leaf)
        else ("value", repr(leaf))
        for leaf in leaves
    )
    samples = None if experiment.record is None else len(experiment.record.t)
    return (treedef, shapes, experiment.measured, samples)


def open_loop_problem(
    experiments: Sequence,
    params: Sequence[str],
    per_experiment: Sequence[str] = (),
    solver: SolverConfig | None = None,
) -> OpenLoopProblem:
    """The least-squares problem of open-loop `experiments`.

    Args:
        experiments: `identification.Experiment`s whose systems are
            `frictionjax.AbstractSystem`s, each with its record.
        params: the names fitted, shared by every experiment
            (`identification.fields`: `"sigma0"`, `"inertia"`, a full path).
        per_experiment: names fitted once per experiment (`"offset"`).
        solver: the integrator (default `SolverConfig(rtol=1e-8, atol=1e-10)`).

    Returns:
        An `OpenLoopProblem` whose start is the systems' values.

    Raises:
        ValueError: a name that no experiment's system has, a record without
            a measured column, a system that cannot produce a measured
            signal; the message names the experiment and the field.
    """
    if solver is None:
        solver = SolverConfig(rtol=1e-8, atol=1e-10, max_steps=1_000_000)
    experiments = [e.with_system(canonical(e.system)) for e in experiments]
    for experiment in experiments:
        if experiment.record is None:
            raise ValueError(f"experiment {experiment.name!r}: no record to fit")
        for column in experiment.measured:
            check_observable(experiment.system, column)
            if not experiment.record.has(column):
                raise ValueError(
                    f"experiment {experiment.name!r}: the record has no column "
                    f"{column!r} (measured)"
                )
    parameters, placement = resolve_parameters(experiments, params, per_experiment)
    groups: dict = {}
    for experiment in experiments:
        groups.setdefault(_shape_key(experiment), []).append(experiment)
    batches = []
    for members in groups.values():
        batches.append(_batch(members, parameters, placement))
    return OpenLoopProblem(
        batches=batches,
        parameters=parameters,
        solver=solver,
        noise_given=all(e.noise_sd_given for e in experiments),
    )


def _batch(members, parameters: ParameterSet, placement: dict) -> RecordBatch:
    """The `RecordBatch` of experiments of one shape."""
    first = placement[members[0].name]
    shared = [
        (i, path) for i, path in first if parameters.parameters[i].experiment is None
    ]
    own = [path for i, path in first if parameters.parameters[i].experiment is not None]
    rows = []
    for experiment in members:
        indices = [
            i
            for i, _ in placement[experiment.name]
            if parameters.parameters[i].experiment is not None
        ]
        rows.append(indices)
    return RecordBatch(
        names=tuple(e.name for e in members),
        systems=stack_systems([e.system for e in members]),
        ts=jnp.asarray(
            np.stack([np.asarray(e.record.t, dtype=float) for e in members])
        ),
        data=jnp.asarray(
            np.stack(
                [
                    np.stack([e.record.signal(c) for c in e.measured], axis=-1)
                    for e in members
                ]
            ),
            dtype=float,
        ),
        weight=jnp.asarray([[1.0 / s for s in e.noise_sd] for e in members]),
        observables=tuple(Observable(c) for c in members[0].measured),
        shared_paths=tuple(path for _, path in shared),
        shared_index=tuple(i for i, _ in shared),
        row_paths=tuple(own),
        row_index=jnp.asarray(rows, dtype=jnp.int32).reshape(len(members), len(own)),
    )
