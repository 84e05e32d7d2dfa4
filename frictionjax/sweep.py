"""Batched parameter sweeps: one compiled `vmap` per chunk, sharded over devices.

A sweep takes one system and a set of points, each assigning values to some of
its fields (dotted paths such as `"forcing.release_time"` or
`"friction.sigma1"`). Each point's system is built with `eqx.tree_at`, so the
swept values are traced arrays and one compilation serves every point. The
points run in chunks of bounded size; each chunk is one call of a compiled
function that simulates its runs as one batch (`simulate_runs_position`:
only the first position is sampled) and `vmap`s the section 4 metrics over
them,
inside a `shard_map` that splits the chunk over every JAX device (padded to a
multiple of the device count). Each device loops its own runs to completion:
a slow run holds up only the runs sharing its device and chunk, so order the
points so that neighbours cost alike (the chapter sweep puts release time
outermost).

Several hosts: start every process with `jax.distributed.initialize()` before
the sweep and give each the same points and arguments. `jax.devices()` then
lists every host's devices, each process builds and runs only the shards on
its own devices, and the results are gathered to every process
(`multihost_utils.process_allgather`); write files from process 0 only.
`devices=jax.local_devices()` instead runs a process's sweep on its own
devices alone, with nothing gathered.

Failed runs (e.g. `max_steps` reached) do not stop the sweep: their `result`
is nonzero and their metrics are NaN.
"""

import functools
import math
import time
from collections.abc import Callable, Collection, Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .forcing import LinearRelease
from .metrics import METRIC_NAMES, trajectory_metrics
from .models import FRICTION_MODELS, friction_parameters, make_friction
from .programs import ProgramCache, compile_flat
from .simulate import simulate_runs_position
from .solver import SolverConfig
from .systems import AbstractSystem, Linkage

STAT_NAMES = ("steps", "accepted_steps", "rejected_steps", "rhs_evals", "result")


class SweepResult(eqx.Module):
    """Per-run outputs of a sweep, in the order of its points.

    Attributes:
        values: the swept values, `{path: array (n,)}`.
        metrics: `{name: array (n,)}` for each of `METRIC_NAMES` (m or s).
        stats: `{name: int array (n,)}` for `STAT_NAMES` (solver steps,
            their split, RHS evaluations or -1, diffrax result code).
        wall_s: each run's share of its chunk's wall time, by its steps
            among the runs on its device, s (runs in a vmap are not timed
            one by one).
        compile_s: time to compile (or load from the persistent cache), s.
        run_s: wall time of the compiled chunks alone, s.
        devices: number of JAX devices the batch was sharded over.
    """

    values: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    stats: dict[str, np.ndarray]
    wall_s: np.ndarray
    compile_s: float
    run_s: float
    devices: int

    @property
    def size(self) -> int:
        """Number of runs."""
        return int(self.wall_s.shape[0])

    @property
    def success(self) -> np.ndarray:
        """True where the run's solver finished (result code 0)."""
        return self.stats["result"] == 0


def grid(**axes: Sequence[float]) -> dict[str, np.ndarray]:
    """The Cartesian product of `axes` as sweep points, first axis outermost.

    Dotted paths are not valid keywords; pass them as `grid(**{"a.b": [...]})`.
    """
    names = list(axes)
    arrays = [np.asarray(axes[name], dtype=float).ravel() for name in names]
    mesh = np.meshgrid(*arrays, indexing="ij")
    return {name: m.ravel() for name, m in zip(names, mesh)}


def _resolve(system, path: str):
    node = system
    for part in path.split("."):
        if not part or not hasattr(node, part):
            raise ValueError(
                f"sweep field {path!r}: {type(node).__name__} has no field {part!r}"
            )
        node = getattr(node, part)
    return node


def _getter(path: str):
    parts = path.split(".")

    def get(node):
        for part in parts:
            node = getattr(node, part)
        return node

    return get


def _check_points(system, points: Mapping[str, object]):
    if not points:
        raise ValueError("sweep points: give at least one field to sweep")
    paths = tuple(points)
    columns = []
    for path in paths:
        leaf = _resolve(system, path)
        if leaf is None or isinstance(leaf, eqx.Module):
            raise ValueError(f"sweep field {path!r} is not a numeric parameter")
        column = np.asarray(points[path], dtype=float).ravel()
        if not np.all(np.isfinite(column)):
            raise ValueError(f"sweep field {path!r}: values must be finite")
        columns.append(column)
    sizes = {column.size for column in columns}
    if len(sizes) != 1 or 0 in sizes:
        raise ValueError(
            f"sweep points: every field needs the same number (>= 1) of values, "
            f"got {dict(zip(paths, [c.size for c in columns]))}"
        )
    return paths, np.stack(columns, axis=1)


def _replaced(system, paths, values):
    """`system` with the fields at `paths` set to `values` (one run)."""
    where = tuple(_getter(path) for path in paths)
    return eqx.tree_at(
        lambda s: tuple(get(s) for get in where),
        system,
        tuple(values[i] for i in range(len(paths))),
    )


CHUNK_SAMPLE_BYTES = 2**28
"""Bytes of output samples a default chunk holds per device with the fused
loop, counted as 4 states of float64 per sample (the sweep samples one, so its
buffer is a quarter of this): 256 runs of 8 s at 1 ms."""


def _default_chunk(solver: SolverConfig, duration: float, dt: float) -> int:
    """Runs per device of a default chunk. The fused loop queues a chunk's
    runs over its lanes, so a long chunk keeps them busy (`jax.vmap` waits
    for each chunk's dearest run, so short chunks suit it)."""
    if not solver.fuses_batches:
        return 16
    samples = int(round(duration / dt)) + 1
    return max(16, min(256, CHUNK_SAMPLE_BYTES // (32 * samples)))


def _runs(system, paths, values, solver, duration, dt):
    """Metrics and solver counters of the runs at `values` (one row each)."""

    def build(system, value):
        return _replaced(system, paths, value)

    # the metrics are of the (first) position, the one state sampled
    sampled = simulate_runs_position(build, system, values, duration, dt, solver)
    x0 = jax.vmap(lambda value: build(system, value).initial_positions()[0])(values)
    metrics = jax.vmap(trajectory_metrics, (None, 0, 0))(sampled.ts, sampled.x, x0)
    return (
        {name: getattr(metrics, name) for name in METRIC_NAMES},
        {name: getattr(sampled, name) for name in STAT_NAMES},
    )


@functools.lru_cache(maxsize=32)
def _batch_function(mesh: Mesh, paths, duration, dt):
    """The compiled chunk: shard_map over devices of a vmap over runs.

    Cached, so sweeps of the same fields, horizon and devices share one
    jitted function and JAX's in-memory compilation cache."""

    @eqx.filter_jit
    def run_chunk(system, solver, values):
        dynamic, static = eqx.partition((system, solver), eqx.is_array)

        def local(dynamic, local_values):
            system, solver = eqx.combine(dynamic, static)
            return _runs(system, paths, local_values, solver, duration, dt)

        # check_vma off: each device runs its own while loops and the
        # replicated parameters are only read.
        return jax.shard_map(
            local,
            mesh=mesh,
            in_specs=(P(), P("batch")),
            out_specs=P("batch"),
            check_vma=False,
        )(dynamic, values)

    devices = [f"{d.platform}:{d.id}" for d in mesh.devices.flat]
    _BATCH_KEYS[run_chunk] = repr((devices, mesh.axis_names, paths, duration, dt))
    return run_chunk


_BATCH_KEYS: dict = {}
_COMPILED = ProgramCache(16)


def _compiled(run_chunk, system, solver, values):
    """Ahead-of-time compile the chunk function (timed apart from running),
    reusing the executable for the same function, shapes and static fields;
    the traced program is kept on disk for later processes (`frictionjax.programs`)."""
    dynamic, static = eqx.partition((system, solver), eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    static_leaves, static_def = jax.tree.flatten(static)
    key = (
        run_chunk,
        values.shape,
        values.sharding,
        treedef,
        tuple((leaf.shape, leaf.dtype) for leaf in leaves),
        static_def,
        tuple(static_leaves),
    )
    try:
        hash(key)
    except TypeError:
        return run_chunk.lower(system, solver, values).compile()

    def build():
        def flat(values, *leaves):
            system, solver = eqx.combine(jax.tree.unflatten(treedef, leaves), static)
            return run_chunk(system, solver, values)

        program = compile_flat(
            "sweep_chunk",
            flat,
            [values, *leaves],
            key="\n".join(
                [_BATCH_KEYS[run_chunk], repr(treedef), repr(static_def)]
                + [repr(leaf) for leaf in static_leaves]
            ),
        )

        def call(system, solver, values):
            arrays = jax.tree.leaves(eqx.filter((system, solver), eqx.is_array))
            return program(values, *arrays)

        return call

    return _COMPILED.get(key, build)


def _to_host(leaf):
    """One output as a NumPy array of the whole chunk, on every process."""
    if leaf.is_fully_addressable:
        # Also with several processes when `devices` are all this process's
        # own: process_allgather would concatenate every process's copy.
        return np.asarray(leaf)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))


def _replicate(tree, sharding: NamedSharding):
    """`tree` with its arrays as global arrays replicated over `sharding`
    (every process passes the same values).

    Left on each process's own default device, they would give each process
    a different `frictionjax.programs` key (it names the argument shardings), so
    processes sharing a cache folder would each trace and store the program."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    dynamic = jax.tree.map(
        lambda leaf: jax.make_array_from_callback(
            leaf.shape, sharding, lambda index, host=np.asarray(leaf): host[index]
        ),
        dynamic,
    )
    return eqx.combine(dynamic, static)


def sweep(
    system: AbstractSystem,
    points: Mapping[str, Sequence[float]],
    *,
    solver: SolverConfig = SolverConfig(),
    duration: float | None = None,
    dt: float = 1e-3,
    chunk_size: int | None = None,
    devices: Sequence[jax.Device] | None = None,
    progress: bool = True,
    description: str = "sweep",
    on_chunk: Callable[[np.ndarray, "SweepResult"], None] | None = None,
) -> SweepResult:
    """Simulate `system` at every point and compute the section 4 metrics.

    Args:
        system: the base system; fields not swept keep its values.
        points: `{dotted field path: values}`, all of the same length n (one
            run per index); see `grid` for a Cartesian product.
        solver: integrator configuration for every run.
        duration: horizon, s (default the system's own, 8 s for the linkage).
        dt: sample spacing of the metrics, s (1 ms in the chapter).
        chunk_size: runs per compiled call (rounded up to a multiple of the
            device count); bounds memory. Default per device: with the fused
            batched loop (`SolverConfig.batch_loop`) 256, fewer where a
            chunk's samples would pass `CHUNK_SAMPLE_BYTES` (at least 16);
            with `vmap`, 16.
        devices: devices to shard over; default every JAX device (all hosts).
            With several processes, some of them must be this process's own.
        progress: show a tqdm progress bar (process 0 only).
        description: progress bar label.
        on_chunk: called after each chunk with the indices of its points and
            a `SweepResult` of those runs alone, so a caller can save finished
            runs before the sweep ends (an interrupted sweep keeps them).

    Returns:
        A `SweepResult` with one entry per point, in order.
    """
    from tqdm.auto import tqdm

    paths, table = _check_points(system, points)
    if duration is None:
        duration = system.default_duration
    duration, dt = float(duration), float(dt)
    devices = list(jax.devices() if devices is None else devices)
    here = jax.process_index()
    if jax.process_count() > 1 and all(d.process_index != here for d in devices):
        # Its peers would wait for it in their gathers until they time out.
        raise ValueError(
            f"devices: none is on this process (process {here} of "
            f"{jax.process_count()}); include some of its jax.local_devices()"
        )
    count = len(devices)
    if chunk_size is None:
        chunk_size = _default_chunk(solver, duration, dt) * count
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    chunk = count * math.ceil(min(chunk_size, len(table)) / count)
    mesh = Mesh(np.asarray(devices), ("batch",))
    sharding = NamedSharding(mesh, P("batch", None))
    n = len(table)
    chunks = math.ceil(n / chunk)
    # Padding repeats the first point, so padded runs are valid and cheap to
    # discard.
    padded = np.concatenate([table, np.repeat(table[:1], chunks * chunk - n, axis=0)])
    run_chunk = _batch_function(mesh, paths, duration, dt)
    if any(d.process_index != here for d in devices):
        system, solver = _replicate((system, solver), NamedSharding(mesh, P()))

    def device_values(k):
        block = padded[k * chunk : (k + 1) * chunk]
        return jax.make_array_from_callback(
            block.shape, sharding, lambda index: block[index]
        )

    start = time.perf_counter()
    compiled = _compiled(run_chunk, system, solver, device_values(0))
    compile_s = time.perf_counter() - start

    values = {path: table[:, i].copy() for i, path in enumerate(paths)}
    parts = []
    start = time.perf_counter()
    show = progress and jax.process_index() == 0
    with tqdm(total=n, unit="run", desc=description, disable=not show) as bar:
        for k in range(chunks):
            tick = time.perf_counter()
            metrics, stats = jax.tree.map(
                _to_host,
                jax.block_until_ready(compiled(system, solver, device_values(k))),
            )
            wall = time.perf_counter() - tick
            keep = slice(0, min(chunk, n - k * chunk))
            part = SweepResult(
                values={p: v[k * chunk : (k + 1) * chunk] for p, v in values.items()},
                metrics={name: metrics[name][keep] for name in METRIC_NAMES},
                stats={name: stats[name][keep] for name in STAT_NAMES},
                wall_s=_wall_shares(stats["steps"], wall, count)[keep],
                compile_s=compile_s if k == 0 else 0.0,
                run_s=wall,
                devices=count,
            )
            parts.append(part)
            if on_chunk is not None:
                on_chunk(np.arange(k * chunk, k * chunk + part.size), part)
            bar.update(part.size)
    run_s = time.perf_counter() - start

    return SweepResult(
        values=values,
        metrics={
            m: np.concatenate([p.metrics[m] for p in parts]) for m in METRIC_NAMES
        },
        stats={m: np.concatenate([p.stats[m] for p in parts]) for m in STAT_NAMES},
        wall_s=np.concatenate([p.wall_s for p in parts]),
        compile_s=compile_s,
        run_s=run_s,
        devices=count,
    )


def _wall_shares(steps: np.ndarray, wall: float, count: int) -> np.ndarray:
    """Split one chunk's wall time (s) among its runs, by their steps among
    the runs on the same device (a device's runs share its time)."""
    steps = np.asarray(steps, dtype=float)
    shares = np.empty_like(steps)
    for device_steps, device_shares in zip(
        np.split(steps, count), np.split(shares, count), strict=True
    ):
        total = device_steps.sum()
        if total > 0:
            device_shares[:] = wall * device_steps / total
        else:
            device_shares[:] = wall / device_steps.size
    return shares


# --- The chapter's release-time sweep (docs/metrics.md) ----------------------

CHAPTER_RELEASE_TIMES = tuple(float(t) for t in np.linspace(0.1, 2.0, 20))
"""Release times of figures 26.9-26.14, s."""

CHAPTER_ZETAS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
"""LuGre bristle damping ratios of figures 26.9-26.14."""

CHAPTER_MODELS = tuple(name for name, law in FRICTION_MODELS.items() if law.continuous)
"""Friction models `chapter_sweep` knows: every law of the registry a solver
can step through (not the discontinuous Stribeck map); those with a bristle
stiffness and damping (`zeta_swept`) are swept over zeta too."""


def zeta_swept(model: str) -> bool:
    """True where `chapter_sweep` sweeps `model` over the bristle damping
    ratio as well: laws with `sigma0` and `sigma1` (LuGre, elasto-plastic),
    where `sigma1 = 2*zeta*sqrt(sigma0*m)`."""
    names = friction_parameters(model)
    return "sigma0" in names and "sigma1" in names


ROW_FIELDS = (
    ("model", "release_time", "zeta")
    + METRIC_NAMES
    + (
        "steps",
        "accepted_steps",
        "rejected_steps",
        "rhs_evals",
        "wall_s",
        "result",
        "success",
    )
)
"""Columns of a chapter sweep row (and of `sweep.csv`)."""


def _chapter_linkage(friction) -> Linkage:
    # Array leaves everywhere: the swept ones are replaced by tracers anyway,
    # and array parameters keep one compilation for every base value. A
    # Python float leaf is a shape constant held static on purpose (the
    # Gaussian Stribeck exponent 2, `stribeck_exponent`) and stays one.
    friction = jax.tree.map(
        lambda x: x if isinstance(x, float) else jnp.asarray(x, dtype=float), friction
    )
    return Linkage(
        friction=friction,
        forcing=LinearRelease(release_time=jnp.asarray(1.0)),
        mass=jnp.asarray(1.0),
        inertia=jnp.asarray(0.01234),
        pedal_arm=jnp.asarray(0.25),
        cable_arm=jnp.asarray(0.06),
        stiffness=jnp.asarray(6600.0),
        x0=jnp.asarray(-0.04),
    )


def row_key(model: str, release_time: float, zeta: float) -> tuple[str, str, str]:
    """The identity of a chapter-sweep run as text: `(model, tr, zeta)` with
    10 significant digits (as `sweep.csv` writes them), zeta empty for the
    models that do not use it. Used to skip runs already done."""
    zeta_text = f"{zeta:.10g}" if zeta_swept(model) else ""
    return (model, f"{release_time:.10g}", zeta_text)


def chapter_row_keys(
    release_times: Sequence[float], zetas: Sequence[float], models: Sequence[str]
) -> list[tuple[str, str, str]]:
    """The `row_key` of every run of a `chapter_sweep`, in the order of its rows
    (per model; LuGre release time outer, zeta inner)."""
    keys = []
    for model in models:
        if zeta_swept(model):
            keys += [row_key(model, t, z) for t in release_times for z in zetas]
        else:
            keys += [row_key(model, t, math.nan) for t in release_times]
    return keys


def _rows(model: str, part: SweepResult, zeta_column: np.ndarray) -> list[dict]:
    rows = []
    for i in range(part.size):
        row = {
            "model": model,
            "release_time": float(part.values["forcing.release_time"][i]),
            "zeta": float(zeta_column[i]),
        }
        row.update({name: float(part.metrics[name][i]) for name in METRIC_NAMES})
        row.update(
            {name: int(part.stats[name][i]) for name in STAT_NAMES if name != "result"}
        )
        row["wall_s"] = float(part.wall_s[i])
        row["result"] = int(part.stats["result"][i])
        row["success"] = bool(part.stats["result"][i] == 0)
        rows.append(row)
    return rows


def chapter_sweep(
    release_times: Sequence[float] = CHAPTER_RELEASE_TIMES,
    zetas: Sequence[float] = CHAPTER_ZETAS,
    models: Sequence[str] = ("lugre", "coulomb"),
    *,
    solver: SolverConfig = SolverConfig(),
    chunk_size: int | None = None,
    devices: Sequence[jax.Device] | None = None,
    progress: bool = True,
    skip: Collection[tuple[str, str, str]] = (),
    on_rows: Callable[[list[dict]], None] | None = None,
) -> tuple[list[dict], dict[str, SweepResult]]:
    """The linkage release-time sweep of figures 26.9-26.14 (Table 26.2).

    LuGre (and every law `zeta_swept`) runs every `(release_time, zeta)`
    pair with `sigma1 = 2*zeta*sqrt(sigma0*m)`; Coulomb (sigmoid, n = 5000),
    Dahl and the other laws run every release time (their `zeta` is NaN),
    each with its Table 26.2 defaults (`frictionjax.models.make_friction`).
    Release time is the outer loop, so each chunk holds runs of similar cost.

    Args:
        release_times: ramp durations `tr`, s.
        zetas: bristle damping ratios (the `zeta_swept` laws only).
        models: any of `CHAPTER_MODELS`.
        solver, devices, progress: as for `sweep`.
        chunk_size: runs per compiled batch; default four release times'
            worth of zetas for LuGre (neighbouring release times cost alike,
            and a wider batch amortises the per-step loop overhead).
        skip: `row_key`s of runs not to simulate (done earlier); a model
            whose runs are all skipped is not compiled.
        on_rows: called with the rows of each chunk as it finishes.

    Returns:
        `(rows, results)`: one dict per run simulated with the keys
        `ROW_FIELDS` (LuGre first, then the models in the order given) and
        each simulated model's `SweepResult`.
    """
    unknown = [m for m in models if m not in CHAPTER_MODELS]
    if unknown or not models:
        raise ValueError(
            f"models: unknown {', '.join(unknown) or '(none given)'}; "
            f"choose from {', '.join(CHAPTER_MODELS)}"
        )
    release_times = np.asarray(release_times, dtype=float)
    zetas = np.asarray(zetas, dtype=float)
    if release_times.size == 0 or not np.all(release_times > 0):
        raise ValueError("release_times must be > 0 (s), at least one")
    swept = any(zeta_swept(m) for m in models)
    if swept and (zetas.size == 0 or not np.all(zetas >= 0)):
        raise ValueError("zetas must be >= 0, at least one")
    skip = set(skip)
    rows, results = [], {}
    for model in models:
        base = _chapter_linkage(make_friction(model))
        if zeta_swept(model):
            mass = 1.0
            points = grid(**{"forcing.release_time": release_times, "zeta": zetas})
            zeta_column = points.pop("zeta")
            sigma0 = float(base.friction.sigma0)
            points["friction.sigma1"] = 2.0 * zeta_column * np.sqrt(sigma0 * mass)
        else:
            points = {"forcing.release_time": release_times}
            zeta_column = np.full(release_times.size, np.nan)
        todo = np.array(
            [
                row_key(model, tr, z) not in skip
                for tr, z in zip(points["forcing.release_time"], zeta_column)
            ]
        )
        if not todo.any():
            continue
        points = {path: values[todo] for path, values in points.items()}
        zeta_column = zeta_column[todo]

        def report(indices, part, model=model, zeta_column=zeta_column):
            if on_rows is not None:
                on_rows(_rows(model, part, zeta_column[indices]))

        result = sweep(
            base,
            points,
            solver=solver,
            chunk_size=chunk_size or (4 * zetas.size if zeta_swept(model) else None),
            devices=devices,
            progress=progress,
            description=model,
            on_chunk=report,
        )
        results[model] = result
        rows.extend(_rows(model, result, zeta_column))
    return rows, results
