"""A loss for optax's line searches, evaluated by the fit's compiled programs.

`optax.lbfgs()` searches along each direction with its zoom line search,
which calls `jax.value_and_grad(value_fn)` in both branches of a `lax.cond`
inside its `while_loop`. Traced into a jitted update step, the reverse-mode
solve is written into that step's program twice, beside the program that
evaluates the loss and gradient elsewhere in the fit: three compilations of
the same solve, the largest programs of a gradient fit (benchmarks/README.md,
"A line search's loss on the host").

`HostLoss` is a `value_fn` whose value and gradient come from a host
callback (`jax.pure_callback`) into one evaluation the fit compiles once
(for example one reverse-mode program per batch of records, compiled side by
side), handed to `jax.value_and_grad` by a custom VJP. The update step then
compiles only optax's own arithmetic, and each trial point of the search
costs one call of the evaluation every other step uses. The callback runs
between solves, never inside one. No library offers a line search driven
from the host on compiled evaluations, hence this small adapter.
"""

from collections.abc import Callable

import jax
import numpy as np


class HostLoss:
    """`u -> loss(u)` (a scalar) whose value and gradient are
    `evaluate(u)`, run on the host.

    Args:
        evaluate: `u -> (value, gradient)` for NumPy `u` of the shapes of
            `like` (the gradient a PyTree like `u`); it may run jitted
            programs of its own (the fit's compiled evaluations).
        like: a PyTree of arrays of the shapes and dtypes of `u`.

    An instance is hashed by identity, so a jitted function that takes it
    as a static argument traces once per instance.
    """

    def __init__(self, evaluate: Callable, like):
        self.evaluate = evaluate
        leaves = jax.tree.leaves(like)
        dtype = leaves[0].dtype if leaves else np.float64
        self._shapes = (
            jax.ShapeDtypeStruct((), dtype),
            jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), like),
        )

        @jax.custom_vjp
        def loss(u):
            return self._value_and_grad(u)[0]

        def forward(u):
            return self._value_and_grad(u)

        def backward(gradient, cotangent):
            return (jax.tree.map(lambda g: cotangent * g, gradient),)

        loss.defvjp(forward, backward)
        self._loss = loss

    def _on_host(self, u):
        # JAX runs a callback with its device as the default device, a
        # setting that is part of a jitted function's cache key: without
        # this the evaluation's programs would be traced again for it.
        with jax.default_device(None):
            value, gradient = self.evaluate(jax.tree.map(np.asarray, u))
        value_shape, gradient_shapes = self._shapes
        return (
            np.asarray(value, dtype=value_shape.dtype),
            jax.tree.map(
                lambda g, s: np.asarray(g, dtype=s.dtype).reshape(s.shape),
                gradient,
                gradient_shapes,
            ),
        )

    def _value_and_grad(self, u):
        return jax.pure_callback(self._on_host, self._shapes, u)

    def __call__(self, u) -> jax.Array:
        """The loss at `u` (traced or concrete)."""
        return self._loss(u)
