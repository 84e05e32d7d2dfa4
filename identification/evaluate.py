"""The compiled evaluations every fit runs: the loss, and the linearisation
(residuals and their forward-mode Jacobian) with its normal equations.

Each is `eqx.filter_jit`-ed over any `AbstractResidualProblem`, so one
compilation serves every stage of a continuation (the window end `t_end` is
a traced value) and every parameter value.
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


def checked_normal_equations(problem, theta, t_end, clock):
    """Loss, gradient, Gauss-Newton matrix, success and residuals at `theta`
    (NumPy), timed by `clock`; `ok` is False if the simulation failed or any
    of them is not finite."""
    value, gradient, hessian, ok, r = clock.timed(
        normal_equations, problem, jnp.asarray(theta), jnp.asarray(t_end, dtype=float)
    )
    value = float(value)
    gradient, hessian = np.asarray(gradient), np.asarray(hessian)
    ok = bool(ok) and all(np.all(np.isfinite(a)) for a in (value, gradient, hessian))
    return value, gradient, hessian, ok, np.asarray(r)


def checked_loss(problem, theta, t_end, clock) -> tuple[float, bool]:
    """`(loss, ok)` at `theta` without tangents, timed by `clock`."""
    value, ok = clock.timed(
        loss, problem, jnp.asarray(theta), jnp.asarray(t_end, dtype=float)
    )
    return float(value), bool(ok)


#: The functions `identification.clock.Clock` compiles ahead of time,
#: through stored programs.
STORED = (loss, normal_equations)
