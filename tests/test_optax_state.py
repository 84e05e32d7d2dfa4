"""The optax states the fits start from have the types their updates return,
so a jitted update step compiles once, not once more at its second call."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from identification.fitters import FITTERS
from identification.fitters.gradient import init_state, strongly_typed, update_step
from identification.fitters.host_loss import HostLoss

#: The optax fitters by name.
OPTAX_OPTIMIZERS = {name: FITTERS[name] for name in ("lbfgs", "adam")}


def _types(tree):
    return jax.tree.map(lambda leaf: str(jax.typeof(leaf)), tree)


def _quadratic(u):
    return jnp.sum(jnp.arange(1.0, 5.0) * jnp.square(u - 1.0))


@pytest.mark.parametrize("name", sorted(OPTAX_OPTIMIZERS))
def test_init_state_has_the_types_an_update_returns(name):
    optimizer = OPTAX_OPTIMIZERS[name]().transformation
    # Parameters computed from Python scalars alone are weakly typed.
    u = jnp.zeros(4) + jnp.log(1.0)

    @jax.jit
    def step(u, state):
        value, grad = jax.value_and_grad(_quadratic)(u)
        with jax.numpy_dtype_promotion("standard"):
            updates, state = optimizer.update(
                grad, state, u, value=value, grad=grad, value_fn=_quadratic
            )
        return optax.apply_updates(u, updates), state

    u0, state0 = strongly_typed(u), init_state(optimizer, u)
    u1, state1 = step(u0, state0)
    assert _types((u1, state1)) == _types((u0, state0))
    assert "~" not in repr(_types(state0))  # no weak type left
    # Without it the first state differs from the second (why this exists).
    with jax.numpy_dtype_promotion("standard"):
        raw = optimizer.init(u)
    if name == "lbfgs":
        assert _types(raw) != _types(state1)


def _rosenbrock(u):
    x, y = u["x"], u["y"]
    return jnp.sum(100.0 * jnp.square(y - jnp.square(x)) + jnp.square(1.0 - x))


def test_a_host_loss_drives_the_line_search_to_the_traced_search_iterates():
    """`HostLoss` hands optax's zoom line search the value and gradient of an
    evaluation run on the host: the iterates are those of the same search
    with the loss traced into the step, every trial point is one host
    evaluation, and the update program holds none of the loss."""
    optimizer = optax.lbfgs()
    start = {"x": jnp.asarray([-1.2, 0.5]), "y": jnp.asarray([1.0, 0.2])}
    evaluations, traces = [], []

    def counted(u):
        traces.append(u)
        return _rosenbrock(u)

    value_and_grad = jax.jit(jax.value_and_grad(counted))

    def evaluate(u):
        evaluations.append(u)
        return value_and_grad(u)

    host = HostLoss(evaluate, start)
    value, grad = jax.jit(jax.value_and_grad(host))(start)
    want = value_and_grad(start)
    assert float(value) == float(want[0])
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), grad, want[1]))

    @jax.jit
    def traced(u, state, value, grad):
        with jax.numpy_dtype_promotion("standard"):
            updates, state = optimizer.update(
                grad, state, u, value=value, grad=grad, value_fn=_rosenbrock
            )
        trial = optax.apply_updates(u, updates)
        return trial, state, *value_and_grad(trial)

    on_host = update_step.lower(
        host, optimizer, start, init_state(optimizer, start), *want
    ).compile()
    ours = mine = (start, init_state(optimizer, start), *want)
    for _ in range(25):
        evaluations.clear()
        ours = on_host(host, optimizer, *ours)
        mine = traced(*mine)
        steps = int(optax.tree_utils.tree_get(ours[1], "num_linesearch_steps"))
        assert len(evaluations) == steps >= 1
        for a, b in zip(jax.tree.leaves(ours[0]), jax.tree.leaves(mine[0])):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(float(ours[2]), float(mine[2]), rtol=1e-10)
    assert float(ours[2]) < 0.1 * float(want[0])  # down the valley
    # The callbacks ran the program compiled before them, not a new trace.
    assert len(traces) == 1
    # optax's arithmetic alone: the loss's constant 100 is in the traced
    # search's program, not in the host search's.
    hundred = "dense<1.000000e+02>"
    assert hundred in traced.lower(*mine).as_text()
    text = update_step.lower(host, optimizer, *ours).as_text()
    assert hundred not in text and "custom_call" in text
