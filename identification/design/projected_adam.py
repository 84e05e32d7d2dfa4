"""Adam (optax) projected onto the unit box, over a batch of starts: the
refinement both experiment design (`criteria.optimise_design`) and the
linkage's design (`linkage.optimise_linkage`) run.

Written here rather than taken from optax whole: optax has Adam and a
projection (`optax.projections.projection_box`) but no loop that keeps, for
every start of a vmapped batch, the best point it has seen, which a
criterion evaluated on a grid start needs (a step may make it worse).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax


def projected_adam(
    objective: Callable,
    units,
    iterations: int,
    learning_rate: float,
    progress: Callable | None = None,
):
    """Minimise `objective` from each start of `units` by Adam in `[0, 1]`.

    Args:
        objective: `units -> value` of one start (a PyTree of arrays in
            `[0, 1]`), differentiable.
        units: the starts, every leaf with a leading start axis.
        iterations: Adam steps.
        learning_rate: Adam's step size, in units of the box.
        progress: called with 1 after every step (a progress bar's update).

    Returns:
        `(values, best_units, history)`: per start the lowest finite value
        seen and the units where it was seen (NumPy), and the values at
        every iteration, shape (iterations + 1, starts).
    """
    optimizer = optax.adam(learning_rate)

    @eqx.filter_jit
    def step(units, state):
        values, grads = jax.vmap(jax.value_and_grad(objective))(units)
        # optax's Adam counter meets float decays, which strict dtype
        # promotion refuses.
        with jax.numpy_dtype_promotion("standard"):
            updates, state = jax.vmap(optimizer.update)(grads, state)
        units = optax.apply_updates(units, updates)
        units = jax.tree.map(lambda u: jnp.clip(u, 0.0, 1.0), units)
        return units, state, values

    state = jax.vmap(optimizer.init)(units)
    starts = jax.tree.leaves(units)[0].shape[0]
    kept = np.full(starts, np.inf)
    kept_units = jax.tree.map(lambda u: np.asarray(u).copy(), units)
    history = []
    for _ in range(iterations + 1):
        new_units, state, values = step(units, state)
        values = np.asarray(values)
        # `values` are the objective at `units` (before this step).
        better = np.isfinite(values) & (values < kept)
        kept = np.where(better, values, kept)
        kept_units = jax.tree.map(
            lambda k, u: np.where(
                better.reshape((-1,) + (1,) * (np.ndim(k) - 1)), np.asarray(u), k
            ),
            kept_units,
            units,
        )
        history.append(values)
        units = new_units
        if progress is not None:
            progress(1)
    return kept, kept_units, np.asarray(history)
