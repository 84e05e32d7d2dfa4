"""The residual problem of any experiments, by the type of their systems."""

from collections.abc import Sequence

from frictionjax import AbstractSystem, ClosedLoop, SolverConfig

from .closed_loop import closed_loop_problem
from .open_loop import open_loop_problem


def make_problem(
    experiments: Sequence,
    params: Sequence[str],
    per_experiment: Sequence[str] = (),
    solver: SolverConfig | None = None,
    loss: str = "input",
):
    """The residual problem of `experiments`: an `OpenLoopProblem` where
    their systems are `frictionjax.AbstractSystem`s, a `ClosedLoopProblem`
    where they are `frictionjax.ClosedLoop`s (`loss` chooses its residuals).

    Raises:
        ValueError: experiments of both kinds, or of a system neither takes.
    """
    systems = {type(e.system) for e in experiments}
    if all(issubclass(t, ClosedLoop) for t in systems):
        return closed_loop_problem(experiments, params, per_experiment, loss)
    if all(issubclass(t, AbstractSystem) for t in systems):
        return open_loop_problem(experiments, params, per_experiment, solver)
    names = ", ".join(sorted(t.__name__ for t in systems))
    raise ValueError(
        f"experiments: open-loop systems and closed loops cannot share a problem "
        f"(got {names})"
    )
