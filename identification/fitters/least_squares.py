"""The optimistix fitter: a stage of a fit by an optimistix least-squares
solver.

`optx.least_squares` linearises the residual function with `jax.linearize`,
which through diffrax's forward-mode loop keeps nothing of the forward pass,
so every Jacobian-vector product would re-run the simulation. The residuals
are therefore wrapped in a `jax.custom_jvp` whose rule takes the whole
Jacobian by one `jax.jacfwd` (as Levenberg-Marquardt does) and returns `J @ t`:
each product is then a matrix product, and Dogleg's `J^T r` works too (the
transpose of a dense product, not of a while loop).

Measured on the short joint example (`identification/examples/README.md`):
optimistix Gauss-Newton reaches the same minimum as the project's
Levenberg-Marquardt with 17 Jacobians against 11 (+7 loss-only trials), 1.2x
its run time; optimistix LevenbergMarquardt takes 2.8-6x (its damping is
`lambda*I`, not Marquardt's `diag(J^T J)`, and near the solver's noise floor it
pays a Jacobian for every rejected trial), so the project's own stays the
default. Gauss-Newton has no step rejection: a failed simulation ends it.
"""

from collections.abc import Callable
from dataclasses import dataclass

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from ..convergence import FINAL, LOOSE, ConvergenceTest, remaining
from ._base import AbstractFitter, StageContext, StageOutcome, StartFailed

#: optimistix solvers by `--optimizer` name.
OPTIMISTIX_SOLVERS = {
    "gauss-newton": lambda tol: optx.GaussNewton(
        rtol=tol, atol=tol, linear_solver=lx.AutoLinearSolver(well_posed=None)
    ),
}


@jax.custom_jvp
def _residuals(theta, problem, t_end):
    return problem.residuals(theta, t_end, diffrax.ForwardMode())[0]


@_residuals.defjvp
def _residuals_jvp(primals, tangents):
    theta, problem, t_end = primals

    def with_aux(th):
        r = problem.residuals(th, t_end, diffrax.ForwardMode())[0]
        return r, r

    jacobian, r = jax.jacfwd(with_aux, has_aux=True)(theta)
    return r, jacobian @ tangents[0]


def _fn(theta, args):
    problem, t_end = args
    return _residuals(theta, problem, t_end)


@eqx.filter_jit
def _solve(problem, solver, theta, t_end, max_steps):
    solution = optx.least_squares(
        _fn,
        solver,
        y0=theta,
        args=(problem, t_end),
        options={"jac": "fwd"},
        max_steps=max_steps,
        throw=False,
    )
    return solution.value, solution.result, solution.stats["num_steps"]


@dataclass(frozen=True)
class OptimistixLeastSquares(AbstractFitter):
    """An optimistix least-squares solver on the problem's residuals, their
    Jacobian taken whole by forward mode (module docstring).

    Attributes:
        solver: `tolerance -> optx.AbstractLeastSquaresSolver` (the
            tolerance is the solver's rtol = atol on residuals and `theta`,
            1e-8 in the last stage and 1e-4 before it, a traced value so
            that every stage shares one compilation); default optimistix's
            Gauss-Newton.
        test: the result counts as converged where the Gauss-Newton step
            that remains after the solver stops passes it
            (`identification.convergence`; `LOOSE` in intermediate stages).
    """

    solver: Callable = OPTIMISTIX_SOLVERS["gauss-newton"]
    test: ConvergenceTest = FINAL

    default_max_iterations = 50

    def run_stage(self, theta: np.ndarray, context: StageContext) -> StageOutcome:
        return optimistix_stage(
            context.problem,
            self.solver,
            theta,
            context.t_end,
            context.max_iterations,
            1e-8 if context.final else 1e-4,
            self.test if context.final else LOOSE,
            context.linearized,
            context.clock,
            context.progress,
            context.noise_scale,
        )


def optimistix_stage(
    problem,
    make_solver: Callable,
    theta: np.ndarray,
    t_end: float,
    max_iterations: int,
    tolerance: float,
    test: ConvergenceTest,
    linearized,
    clock,
    progress=None,
    noise_scale=None,
):
    """Run the optimistix solver `make_solver(tolerance)` on `problem`
    windowed at `t_end` (s).

    Args:
        tolerance: the solver's rtol = atol (on residuals and log(params));
            a traced value, so every stage shares one compilation.
        test: the result counts as converged where the Gauss-Newton step
            that remains passes it (`identification.convergence`).
        noise_scale: `loss -> s^2` of the test (default 1).
        Others as for `optax_stage`.

    Returns:
        A `StageOutcome`.
    """
    solver = make_solver(jnp.asarray(tolerance, dtype=float))
    value, gradient, hessian, ok, residuals = linearized(np.asarray(theta))
    if not ok:
        raise StartFailed("the simulation failed at the starting parameters")
    theta_out, result, steps = clock.timed(
        _solve,
        problem,
        solver,
        jnp.asarray(theta, dtype=float),
        jnp.asarray(t_end, dtype=float),
        max_iterations,
    )
    steps = int(steps)
    if progress is not None:
        progress.update(steps)
    theta_out = np.asarray(theta_out)
    value, gradient, hessian, ok, residuals = linearized(theta_out)
    if not ok:
        # Gauss-Newton has no step rejection: report where it stopped.
        return StageOutcome(
            theta_out,
            value,
            steps,
            0,
            hessian,
            residuals,
            False,
            "the simulation failed at the solver's last step",
        )
    where = remaining(gradient, hessian, value, noise_scale)
    converged = test.met(where)
    message = (
        f"converged: {where.text()}"
        if converged
        else f"optimistix: {result}; {where.text()}"
    )
    return StageOutcome(
        theta_out, value, steps, 0, hessian, residuals, converged, message, where
    )
