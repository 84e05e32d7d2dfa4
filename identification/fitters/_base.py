"""What a fitter is: an object that runs one stage of a fit.

`identification.fit` dispatches on the fitter's type as optimistix's
`least_squares` dispatches on its solver's: a new algorithm is a new
subclass, not a new branch. A stage minimises `0.5*sum(r^2)` of a problem's
residuals windowed at `t_end` from a start `theta`; the continuation in
record length, multiple shooting and the final report are the engine's.
"""

import abc
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..convergence import Distance


class StartFailed(RuntimeError):
    """The model cannot be evaluated at the starting parameters."""


@dataclass
class StageOutcome:
    """What one stage of a fit ended with.

    Attributes:
        theta: the coordinates at its end.
        loss: `0.5*sum(r^2)` there (over the stage's window).
        iterations: linearisations (or gradient evaluations).
        evaluations: trial evaluations without tangents.
        hessian: the Gauss-Newton matrix `J^T J` in `theta` at its end.
        residuals: the residuals at its end.
        converged: it met its convergence test.
        message: why it stopped.
        distance: how far from converged it stopped, in standard errors and
            chi-square units (`identification.convergence.Distance`).
    """

    theta: np.ndarray
    loss: float
    iterations: int
    evaluations: int
    hessian: np.ndarray
    residuals: np.ndarray
    converged: bool
    message: str
    distance: Distance | None = None


@dataclass
class StageContext:
    """What the engine hands every stage.

    Attributes:
        problem: the residual problem.
        t_end: the window end, s.
        final: the last stage (tight tolerances); an intermediate stage only
            needs to bring the next one near its minimum.
        max_iterations: the most iterations.
        linearized: `theta -> (loss, gradient, J^T J, ok, residuals)` by
            forward mode through the solver, timed (the engine's).
        trial_loss: `theta -> (loss, ok)` without tangents, timed.
        clock: the fit's compile and run timer (`identification.clock`).
        progress: a tqdm bar ticked once per iteration, or `None`.
        history: the loss after every accepted step is appended here.
        stop: `theta -> reason or None`, asked after accepted steps (the
            fitters that can honour it do).
        noise_scale: `loss -> s^2` of the convergence test
            (`identification.convergence.noise_scale`): 1 where the
            residuals are weighted by the true noise levels.
        saved: the stage's state at its last accepted iterate, from an
            interrupted run (`identification.checkpoint`), to continue from;
            `None` starts the stage afresh.
        save: `state -> None`, to be called with the stage's state (a dict
            of arrays and numbers) after every accepted iterate; the fitters
            that can continue from it (Levenberg-Marquardt, optax) do.
    """

    problem: object
    t_end: float
    final: bool
    max_iterations: int
    linearized: Callable
    trial_loss: Callable
    clock: object
    progress: object = None
    history: list | None = None
    stop: Callable | None = None
    noise_scale: Callable | None = None
    saved: dict | None = None
    save: Callable | None = None


class AbstractFitter(abc.ABC):
    """A fitting algorithm: Levenberg-Marquardt, an optimistix least-squares
    solver, an optax transformation."""

    #: The most iterations per stage where the caller gives none.
    default_max_iterations: int = 50

    @abc.abstractmethod
    def run_stage(self, theta: np.ndarray, context: StageContext) -> StageOutcome:
        """Minimise from `theta` over `context`'s window.

        Raises:
            StartFailed: the model cannot be evaluated at `theta`.
        """
