"""The optax states the fits start from have the types their updates return,
so a jitted update step compiles once, not once more at its second call."""

import jax
import jax.numpy as jnp
import optax
import pytest

from identification.fitters import FITTERS
from identification.fitters.gradient import init_state, strongly_typed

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
