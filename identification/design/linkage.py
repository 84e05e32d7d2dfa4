"""Designing the linkage for control under friction uncertainty.

Choose the return spring's stiffness `k` (N/m), the release time (s) and the
shape of a `BlendedRelease` (0 = the chapter's linear ramp, 1 = the smooth
step) so that the linkage settles fast (SPEC section 4: the last time the
position is outside a band of 2 % of |x0| about its final value), for
friction parameters drawn from an earlier fit's covariance.

The settling time is a step function of the design (the last exit jumps
whenever a ringing peak crosses the band), so the gradient works on a smooth
surrogate, `soft_settling_time`: a time-weighted integral of a soft measure
of being outside the band (zero inside, the log of the squared excess
outside), on a shorter horizon and coarser samples than the true metric's.
It is averaged
over friction draws (vmapped) and minimised by Adam (optax) in coordinates
normalised to [0, 1] and projected onto the bounds, from several starts
(vmapped too); the true settling time of each start's end is then
simulated, and the best is kept.
"""

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import BlendedRelease, Linkage, LuGre, SolverConfig, simulate
from frictionjax.metrics import BAND_FRACTION, trajectory_metrics

from .projected_adam import projected_adam

#: The design variables, in order, and their default bounds: stiffness
#: (N/m) from half to twice Table 26.2's 6600, the chapter's release times
#: (s), and the whole shape range.
DESIGN_NAMES = ("stiffness", "release_time", "shape")
DEFAULT_BOUNDS = {
    "stiffness": (3300.0, 13200.0),
    "release_time": (0.1, 2.0),
    "shape": (0.0, 1.0),
}

#: Friction parameters a draw varies (the fitted ones of the joint example).
DRAWN = ("sigma0", "sigma1", "Fs", "Vs")


def design_linkage(
    design: Float[Array, " 3"], friction: LuGre, base: Linkage | None = None
) -> Linkage:
    """The linkage of `design = (stiffness N/m, release_time s, shape)` with
    `friction`; other fields from `base` (default Table 26.2)."""
    base = Linkage() if base is None else base
    forcing = BlendedRelease(release_time=design[1], shape=design[2])
    return eqx.tree_at(
        lambda s: (s.friction, s.forcing, s.stiffness),
        base,
        (friction, forcing, design[0]),
    )


def soft_settling_time(
    ts: Float[Array, " n"],
    x: Float[Array, " n"],
    x0,
    softness: float = 0.1,
) -> Float[Array, ""]:
    """A smooth surrogate of the settling time: `sqrt(2*sum_i t_i*o_i*dt)`, s.

    `o_i = log1p(softplus((e_i^2/band^2 - 1)/softness))`, `e_i = x_i -
    x_final` with `x_final` the last sample and the band `0.02*|x0|` (SPEC
    section 4): about 0 inside the band and the log of the squared excess
    outside it (the log keeps the release itself, tens of bands away, from
    outweighing the ringing after it). A response outside the band with
    `o = 1` until `T` and inside after it gives `T`; time-weighting makes a
    late excursion cost more than an early one.
    """
    band = BAND_FRACTION * jnp.abs(x0)
    excess = ((x - x[-1]) ** 2 / band**2 - 1.0) / softness
    outside = jnp.log1p(jax.nn.softplus(excess))
    dt = ts[1] - ts[0]
    return jnp.sqrt(2.0 * jnp.sum(ts * outside) * dt)


def friction_draws(
    params: dict, covariance: np.ndarray, names: tuple, count: int, seed: int = 0
) -> dict:
    """`count` draws of the friction parameters `names`: `log(p)` normal
    about `log(params)` with `covariance` (of log params, as a fit reports
    it); returns `{name: array (count,)}`, SI. Draw 0 is the fitted value."""
    rng = np.random.default_rng(seed)
    mean = np.log([params[n] for n in names])
    draws = rng.multivariate_normal(mean, covariance, size=count)
    draws[0] = mean
    return {n: np.exp(draws[:, i]) for i, n in enumerate(names)}


def batched_friction(base: LuGre, draws: dict) -> LuGre:
    """`base` with the fields of `draws` (`{name: values (m,)}`) replaced, so
    that they carry a leading axis of draws (`settling_times` pairs run i
    with draw i)."""
    names = tuple(draws)
    return eqx.tree_at(
        lambda f: tuple(getattr(f, n) for n in names),
        base,
        tuple(jnp.asarray(draws[n]) for n in names),
    )


@dataclass
class LinkageDesignResult:
    """Outcome of `optimise_linkage`.

    Attributes:
        design: the chosen `{stiffness, release_time, shape}`.
        settling_time: its true settling time at the nominal friction, s.
        surrogate: its surrogate averaged over the optimisation's draws, s.
        starts: per start: initial and final design, final surrogate and
            true settling time (nominal friction).
        history: the mean surrogate of every start after each step, s.
    """

    design: dict
    settling_time: float
    surrogate: float
    starts: list
    history: list


def settling_times(
    designs: Float[Array, "runs 3"],
    friction: LuGre,
    solver: SolverConfig,
    duration: float = 8.0,
    dt: float = 1e-3,
    base: Linkage | None = None,
) -> np.ndarray:
    """True settling times (s, SPEC section 4, 1 ms samples over 8 s) of
    `designs` (rows of stiffness N/m, release time s, shape), vmapped; a
    `friction` with a leading axis on some fields pairs run i with friction
    i. NaN where a solve failed."""
    batched = jax.tree.map(lambda leaf: eqx.is_array(leaf) and leaf.ndim > 0, friction)
    solver = solver.for_wide_batches()  # every design in one vmap

    @eqx.filter_jit
    def run(designs, friction):
        def one(design, friction):
            system = design_linkage(design, friction, base)
            trajectory = simulate(system, duration=duration, dt=dt, solver=solver)
            metrics = trajectory_metrics(trajectory.ts, trajectory.x, system.x0)
            return metrics.t_settle

        axes = jax.tree.map(lambda b: 0 if b else None, batched)
        return jax.vmap(one, in_axes=(0, axes))(designs, friction)

    return np.asarray(run(jnp.asarray(designs, dtype=float), friction))


def optimise_linkage(
    friction: LuGre,
    draws: dict,
    starts: Float[Array, "starts 3"],
    bounds: dict = DEFAULT_BOUNDS,
    solver: SolverConfig = SolverConfig(rtol=1e-6, atol=1e-8),
    iterations: int = 40,
    learning_rate: float = 0.03,
    duration: float = 4.0,
    dt: float = 4e-3,
    progress=None,
) -> LinkageDesignResult:
    """Minimise the mean `soft_settling_time` over friction `draws`.

    Args:
        friction: the nominal LuGre (fields not drawn are kept).
        draws: `{name: values (m,)}` of friction draws (`friction_draws`).
        starts: initial designs (stiffness N/m, release time s, shape).
        bounds: `{name: (lower, upper)}` of each of `DESIGN_NAMES`.
        solver: integrator (rtol 1e-6, the chapter sweep's).
        iterations: Adam steps.
        learning_rate: Adam step in normalised coordinates.
        duration, dt: horizon and sample spacing of the surrogate, s (the
            true settling times are simulated over 8 s at 1 ms).
        progress: called with 1 after each step.

    Returns:
        A `LinkageDesignResult`. Each start keeps its iterate of lowest mean
        surrogate; the start whose kept design has the lowest true settling
        time at the nominal friction wins.
    """
    for name in DESIGN_NAMES:
        lower, upper = bounds[name]
        if not lower < upper:
            raise ValueError(
                f"bounds: {name} must have lower < upper, got [{lower}, {upper}]"
            )
    lower = jnp.asarray([bounds[n][0] for n in DESIGN_NAMES])
    upper = jnp.asarray([bounds[n][1] for n in DESIGN_NAMES])
    drawn = batched_friction(friction, draws)
    axes = jax.tree.map(lambda leaf: eqx.is_array(leaf) and leaf.ndim > 0, drawn)
    axes = jax.tree.map(lambda b: 0 if b else None, axes)

    solver = solver.for_wide_batches()  # every draw in one vmap

    def surrogate(unit):
        design = lower + (upper - lower) * unit

        def one(friction):
            system = design_linkage(design, friction)
            trajectory = simulate(system, duration=duration, dt=dt, solver=solver)
            return soft_settling_time(trajectory.ts, trajectory.x, system.x0)

        return jnp.mean(jax.vmap(one, in_axes=(axes,))(drawn))

    starts = jnp.asarray(starts, dtype=float)
    units = (starts - lower) / (upper - lower)
    kept_value, kept_units, values = projected_adam(
        surrogate, units, iterations, learning_rate, progress
    )
    history = [row.tolist() for row in values]
    finals = np.asarray(lower) + (np.asarray(upper) - np.asarray(lower)) * kept_units
    true = settling_times(finals, friction, solver)
    best = int(np.nanargmin(true))
    return LinkageDesignResult(
        design=dict(zip(DESIGN_NAMES, finals[best].tolist())),
        settling_time=float(true[best]),
        surrogate=float(kept_value[best]),
        starts=[
            {
                "start": dict(zip(DESIGN_NAMES, np.asarray(starts[i]).tolist())),
                "end": dict(zip(DESIGN_NAMES, finals[i].tolist())),
                "surrogate_s": float(kept_value[i]),
                "settling_time_s": float(true[i]),
            }
            for i in range(finals.shape[0])
        ],
        history=history,
    )
