"""The compiled evaluations every fit runs: the loss, and the linearisation
(residuals and their forward-mode Jacobian) with its normal equations.

Each is `eqx.filter_jit`-ed over any `AbstractResidualProblem` and compiled
once per part of the problem (`parts`: an open-loop problem's batches of
records); that compilation serves every stage of a continuation (the window
end `t_end` is a traced value) and every parameter value.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


def _loss_of(residual):
    return 0.5 * jnp.sum(jnp.square(residual))


@eqx.filter_jit
def loss(problem, theta: Float[Array, " p"], t_end=None):
    """`0.5*sum(r^2)` of the problem's residuals at `theta`, and the success
    flag."""
    r, ok = problem.residuals(theta, t_end)
    return _loss_of(r), ok


@eqx.filter_jit
def linearize(problem, theta: Float[Array, " p"], t_end=None):
    """Residuals, their Jacobian with respect to `theta` (forward mode through
    the solver) and the success flag."""

    def f(th):
        r, ok = problem.residuals(th, t_end, diffrax.ForwardMode())
        return r, (r, ok)

    jacobian, (r, ok) = jax.jacfwd(f, has_aux=True)(theta)
    return r, jacobian, ok


@eqx.filter_jit
def normal_equations(problem, theta: Float[Array, " p"], t_end=None):
    """Loss, gradient `J^T r`, Gauss-Newton matrix `J^T J` (all in `theta`),
    the success flag and the residuals; the Jacobian never leaves the device."""
    r, jacobian, ok = linearize(problem, theta, t_end)
    return _loss_of(r), jacobian.T @ r, jacobian.T @ jacobian, ok, r


def checked(value, gradient, hessian, ok, r):
    """NumPy copies of a Gauss-Newton evaluation `(loss, gradient, hessian,
    ok, residuals)`, `ok` False where the loss, gradient or matrix is not
    finite."""
    value, gradient, hessian = float(value), np.asarray(gradient), np.asarray(hessian)
    ok = bool(ok) and all(np.all(np.isfinite(a)) for a in (value, gradient, hessian))
    return value, gradient, hessian, ok, np.asarray(r)


def summed_loss(outs) -> tuple[float, bool]:
    """`(loss, ok)` of a problem from its parts' `(loss, ok)`."""
    return float(sum(float(o[0]) for o in outs)), all(bool(o[1]) for o in outs)


def checked_normal_equations(problem, theta, t_end, clock):
    """Loss, gradient, Gauss-Newton matrix, success and residuals at `theta`
    (NumPy, `checked`), timed by `clock`.

    Each of the problem's independent parts (`parts`: an open-loop
    problem's batches of records) is its own program, so that they compile
    side by side; their sums make the whole problem's."""
    theta, t_end = jnp.asarray(theta), jnp.asarray(t_end, dtype=float)
    outs = clock.timed_parts(
        normal_equations, [(part, theta, t_end) for part in problem.parts()]
    )
    value, ok = summed_loss([(o[0], o[3]) for o in outs])
    return checked(
        value,
        np.sum([np.asarray(o[1]) for o in outs], axis=0),
        np.sum([np.asarray(o[2]) for o in outs], axis=0),
        ok,
        np.concatenate([np.asarray(o[4]) for o in outs]),
    )


def checked_loss(problem, theta, t_end, clock) -> tuple[float, bool]:
    """`(loss, ok)` at `theta` without tangents, timed by `clock` (one
    program per part of the problem, as `checked_normal_equations`)."""
    theta, t_end = jnp.asarray(theta), jnp.asarray(t_end, dtype=float)
    parts = [(part, theta, t_end) for part in problem.parts()]
    return summed_loss(clock.timed_parts(loss, parts))


#: The functions `identification.clock.Clock` compiles ahead of time,
#: through stored programs (`compiled_ahead` adds to them).
STORED = {loss, normal_equations}


def compiled_ahead(fn):
    """Mark a jitted evaluation of a fit (multiple shooting's, the optax
    fitters' gradient) to be compiled ahead of its first call through a
    stored program, as `loss` and `normal_equations` are
    (`identification.clock.Clock`)."""
    STORED.add(fn)
    return fn
