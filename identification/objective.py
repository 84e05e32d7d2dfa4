"""A pure loss of the friction parameters, for users' own optimisation loops.

    problem, start = identification.load_problem("EXPERIMENTS.toml")
    loss = identification.loss_function(problem)
    value, grad = jax.jit(jax.value_and_grad(loss))(start)

`loss` maps a dict of `log(parameter)` values (the names of `problem.names`)
to `0.5*sum(r^2)` of the residuals weighted by 1/noise_sd, so one unit of
loss is half a squared standard deviation of the noise. It is pure: `jax.jit`,
`jax.grad`, `jax.vmap` (over a batch of parameter dicts) and, with
`adjoint=diffrax.ForwardMode()`, `jax.jacfwd` accept it. A failed simulation
makes it NaN.
"""

from collections.abc import Callable
from pathlib import Path

import diffrax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .experiments import ExperimentFile, check_fit_params, load_experiments, read_record
from .fit import Problem
from .model import make_batches


def load_problem(
    experiments: str | Path | ExperimentFile,
    params: tuple | None = None,
    solver=None,
) -> tuple[Problem, dict[str, Float[Array, ""]]]:
    """The least-squares problem of an `EXPERIMENTS.toml` and its start.

    Args:
        experiments: the file's path, or an already loaded `ExperimentFile`.
        params: names to fit (default `[fit] params`: sigma0, sigma1, Fs, Vs).
        solver: a `SolverConfig` (default the file's `[solver]`).

    Returns:
        `(problem, start)`: the `Problem`, and `log` of the `[initial]` value
        of every fitted parameter, by name (log of SI units).
    """
    from .pipeline import solver_from

    spec = (
        experiments
        if isinstance(experiments, ExperimentFile)
        else load_experiments(Path(experiments))
    )
    source = "params" if params else f"{spec.path}: [fit] params"
    names = check_fit_params(params or spec.fit_params, spec.experiments, source)
    records = [read_record(e.data) for e in spec.experiments]
    batches = make_batches(spec.experiments, records, spec.initial)
    problem = Problem(
        batches=batches,
        names=names,
        solver=solver_from(spec) if solver is None else solver,
    )
    start = {n: jnp.log(jnp.asarray(float(spec.initial[n]))) for n in names}
    return problem, start


def loss_function(
    problem: Problem,
    adjoint: diffrax.AbstractAdjoint | None = None,
    t_end: float | None = None,
) -> Callable[[dict], Float[Array, ""]]:
    """`log_params -> 0.5*sum(r^2)` for `problem` (see the module docstring).

    Args:
        problem: from `load_problem`, or built by hand.
        adjoint: how the solver is differentiated: the default (reverse mode,
            for `jax.grad`) or `diffrax.ForwardMode()` (for `jax.jacfwd`).
        t_end: fit only the samples up to this time, s (all by default);
            the returned `loss(log_params, t_end)` also takes it per call,
            so a continuation in record length compiles once.
    """
    names = problem.names
    default_window = None if t_end is None else jnp.asarray(t_end, dtype=float)

    def loss(log_params: dict, t_end=None) -> Float[Array, ""]:
        """`0.5*sum(r^2)` at `log_params`; `t_end` (s, may be traced) moves
        the window end of `loss_function`'s default."""
        theta = jnp.stack([jnp.asarray(log_params[n], dtype=float) for n in names])
        window = default_window if t_end is None else jnp.asarray(t_end, dtype=float)
        residuals, _ = problem.residuals(theta, window, adjoint)
        return 0.5 * jnp.sum(jnp.square(residuals))

    return loss
