"""A pure loss of the fitted parameters, for users' own optimisation loops.

    problem, start = identification.load_problem("EXPERIMENTS.toml")
    loss = identification.loss_function(problem)
    value, grad = jax.jit(jax.value_and_grad(loss))(start)

`loss` maps a dict of coordinates (by the names of `problem.names`: the log
of each positive parameter, `identification.transforms`) to `0.5*sum(r^2)`
of the residuals weighted by 1/noise_sd, so one unit of loss is half a
squared standard deviation of the noise. It is pure: `jax.jit`, `jax.grad`,
`jax.vmap` (over a batch of parameter dicts) and, with
`adjoint=diffrax.ForwardMode()`, `jax.jacfwd` accept it. A failed simulation
makes it NaN.
"""

from collections.abc import Callable
from pathlib import Path

import diffrax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .formats.toml import ExperimentFile, load_experiments
from .problems import AbstractResidualProblem


def load_problem(
    experiments: str | Path | ExperimentFile,
    params: tuple | None = None,
    solver=None,
) -> tuple[AbstractResidualProblem, dict[str, Float[Array, ""]]]:
    """The least-squares problem of an `EXPERIMENTS.toml` and its start.

    Args:
        experiments: the file's path, or an already loaded `ExperimentFile`.
        params: names to fit (default `[fit] params`: sigma0, sigma1, Fs, Vs).
        solver: a `SolverConfig` (default the file's `[solver]`).

    Returns:
        `(problem, start)`: the residual problem, and the coordinates of the
        `[initial]` value of every fitted parameter, by name (the log of a
        positive parameter in SI units).
    """
    from .pipeline import file_problem, with_records

    spec = (
        experiments
        if isinstance(experiments, ExperimentFile)
        else load_experiments(Path(experiments))
    )
    problem = file_problem(with_records(spec), params, solver, source="params")
    start = {n: jnp.asarray(t) for n, t in zip(problem.names, problem.start())}
    return problem, start


def loss_function(
    problem: AbstractResidualProblem,
    adjoint: diffrax.AbstractAdjoint | None = None,
    t_end: float | None = None,
) -> Callable[[dict], Float[Array, ""]]:
    """`coordinates -> 0.5*sum(r^2)` for `problem` (see the module docstring).

    Args:
        problem: from `load_problem`, or built by hand.
        adjoint: how the solver is differentiated: the default (reverse mode,
            for `jax.grad`) or `diffrax.ForwardMode()` (for `jax.jacfwd`).
        t_end: fit only the samples up to this time, s (all by default);
            the returned `loss(coordinates, t_end)` also takes it per call,
            so a continuation in record length compiles once.
    """
    names = problem.names
    default_window = None if t_end is None else jnp.asarray(t_end, dtype=float)

    def loss(coordinates: dict, t_end=None) -> Float[Array, ""]:
        """`0.5*sum(r^2)` at `coordinates`; `t_end` (s, may be traced) moves
        the window end of `loss_function`'s default."""
        theta = jnp.stack([jnp.asarray(coordinates[n], dtype=float) for n in names])
        window = default_window if t_end is None else jnp.asarray(t_end, dtype=float)
        residuals, _ = problem.residuals(theta, window, adjoint)
        return 0.5 * jnp.sum(jnp.square(residuals))

    return loss
