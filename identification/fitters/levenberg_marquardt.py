"""Levenberg-Marquardt for weighted least squares, the default fitter.

`LevenbergMarquardt` runs a stage of any problem's fit (open-loop records,
the EMPS carriage's closed loop, multiple shooting's windows) through one
loop, `levenberg_marquardt`, which takes two functions of the coordinate
vector `theta`: a linearisation (loss
`0.5*sum(r^2)`, gradient `J^T r`, Gauss-Newton matrix `J^T J`, a success flag
and the residuals) and a loss-only trial evaluation. Steps use Marquardt's
diagonal scaling and Nielsen's damping update; a trial is accepted only if the
loss goes down and the Jacobian there is finite, so a failed or overflowing
simulation rejects the step instead of ending the fit.

Written here rather than taken from optimistix: on the short joint example
optimistix's `LevenbergMarquardt` reached the same minimum in 2.8-6 times the
run time (its damping is `lambda*I`, not Marquardt's `diag(J^T J)`, and near
the solver's noise floor it pays a Jacobian for every rejected trial) and
stops on a non-finite Jacobian rather than rejecting the step; optimistix's
Gauss-Newton is offered beside it (`optimistix_stage`).
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..uncertainty import newton_decrement
from ._base import AbstractFitter, StageContext, StageOutcome, StartFailed

#: The largest change of any log(param) in one trial of the output-error fits
#: (a factor e^2, about 7.4): `max_step` of `levenberg_marquardt`.
MAX_LOG_STEP = 2.0


@dataclass(frozen=True)
class LevenbergMarquardt(AbstractFitter):
    """Levenberg-Marquardt with Marquardt's diagonal scaling on forward-mode
    Jacobians (`levenberg_marquardt`).

    Attributes:
        loss_rtol: converged when an accepted step lowers the loss by less
            than this fraction...
        param_atol: ...and moves no coordinate by more than this (a relative
            change of a log-fitted parameter); or when
        decrement_tol: the remaining Gauss-Newton step is shorter than this,
            in standard errors (`sqrt(g^T H^-1 g)`); `None` skips that test
            (residuals not weighted by the noise, as the carriage's), and a
            loss no damping can lower then counts as converged.
        max_step: the largest change of a coordinate in one trial (`None`:
            unbounded).
        loose: `(loss_rtol, param_atol, decrement_tol)` of the intermediate
            stages of a continuation, which only need to bring the next stage
            near its minimum.
    """

    loss_rtol: float = 1e-8
    param_atol: float = 1e-6
    decrement_tol: float | None = 1e-2
    max_step: float | None = MAX_LOG_STEP
    loose: tuple = (1e-4, 1e-3, 1.0)

    default_max_iterations = 50

    def run_stage(self, theta: np.ndarray, context: StageContext) -> StageOutcome:
        if context.final:
            loss_rtol, param_atol, decrement_tol = (
                self.loss_rtol,
                self.param_atol,
                self.decrement_tol,
            )
        else:
            loss_rtol, param_atol, decrement_tol = self.loose
            if self.decrement_tol is None:
                decrement_tol = None
        # A trial that follows an accepted one is linearised at once: where
        # it is accepted too (every trial of the joint example is), the loop
        # asks for that linearisation next and gets it without simulating the
        # trial a second time. After a rejection, trials are simulated
        # without tangents until one is accepted, so a run of rejections
        # costs at most one Jacobian; the loss-only program is compiled only
        # once a trial is rejected.
        pending: dict = {}
        accepting = [True]
        progress = context.progress

        def linearized(th):
            key = np.asarray(th).tobytes()
            out = pending.pop(key, None)
            pending.clear()
            if out is None:
                out = context.linearized(th)
            accepting[0] = True
            if progress is not None:
                progress.update(1)
                progress.set_postfix(
                    loss=f"{out[0]:.6g}", t_end=f"{context.t_end:.3g}s"
                )
            return out

        def trial_loss(th):
            pending.clear()
            if accepting[0]:
                out = context.linearized(th)
                pending[np.asarray(th).tobytes()] = out
                # rejected unless linearized() takes it up next
                accepting[0] = False
                return out[0], out[3]
            return context.trial_loss(th)

        theta, value, iterations, evaluations, state, converged, message = (
            levenberg_marquardt(
                linearized,
                trial_loss,
                np.asarray(theta, dtype=float),
                context.max_iterations,
                loss_rtol,
                param_atol,
                decrement_tol,
                [] if context.history is None else context.history,
                context.stop,
                self.max_step,
            )
        )
        return StageOutcome(
            theta=np.asarray(theta),
            loss=value,
            iterations=iterations,
            evaluations=evaluations,
            hessian=state["hessian"],
            residuals=state["residuals"],
            converged=converged,
            message=message,
        )


def levenberg_marquardt(
    linearize: Callable,
    trial_loss: Callable,
    theta: np.ndarray,
    max_iterations: int,
    loss_rtol: float,
    param_atol: float,
    decrement_tol: float | None,
    history: list,
    stop: Callable | None = None,
    max_step=None,
):
    """Minimise `0.5*sum(r^2)` from `theta`.

    Args:
        linearize: `theta -> (loss, gradient, J^T J, ok, residuals)` (NumPy);
            `ok` False where the model failed or anything is not finite.
        trial_loss: `theta -> (loss, ok)`, the cheaper evaluation of a trial.
        theta: start.
        max_iterations: the most linearisations.
        loss_rtol, param_atol: converged when an accepted step lowers the loss
            by less than `loss_rtol` (relative) and moves no component of
            `theta` by more than `param_atol`;
        decrement_tol: or when the remaining Gauss-Newton step
            `sqrt(g^T H^-1 g)` is below this (in standard errors where the
            residuals are weighted by 1/noise); `None` skips that test, and a
            loss that no damping can lower then counts as converged.
        history: the loss after each accepted step is appended.
        stop: `theta -> reason or None`, asked after every accepted step; a
            reason ends the run there, unconverged, with that message.
        max_step: the largest change of each component of `theta` one trial
            may make (a number or an array like `theta`); a longer step is
            damped further before anything is simulated. Far outside the
            region where the linearisation holds, trial simulations can be
            very slow (the first iteration of a stick-slip fit spent 36 s on
            13 rejected trials that moved Vs by decades).

    Returns:
        `(theta, loss, iterations, trial evaluations, {"hessian", "residuals"}
        at theta, converged, message)`.

    Raises:
        StartFailed: `linearize` fails at the start.
    """
    state = {}

    def done(converged, message):
        return theta, value, iterations, evaluations, state, converged, message

    value, gradient, hessian, ok, r = linearize(theta)
    if not ok:
        raise StartFailed("the simulation failed at the starting parameters")
    state["hessian"], state["residuals"] = hessian, r
    damping = 1e-3
    evaluations = 0
    iterations = 1
    while True:
        if decrement_tol is not None and (
            newton_decrement(gradient, hessian) < decrement_tol
        ):
            return done(True, "remaining Gauss-Newton step below tolerance")
        if iterations >= max_iterations:
            return done(False, "maximum iterations reached")
        diagonal = np.diag(hessian)
        scale = np.maximum(diagonal, 1e-12 * max(np.max(diagonal), 1e-300))
        accepted = False
        while damping < 1e12:
            try:
                step = -np.linalg.solve(hessian + damping * np.diag(scale), gradient)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            if not np.all(np.isfinite(step)) or (
                max_step is not None and np.any(np.abs(step) > max_step)
            ):
                damping *= 10.0
                continue
            trial_value, trial_ok = trial_loss(theta + step)
            evaluations += 1
            if trial_ok and np.isfinite(trial_value) and trial_value < value:
                # The loss went down; the step stands only if the Jacobian
                # there is finite too (a failed or overflowing sensitivity
                # solve rejects the step like a failed simulation does).
                trial = linearize(theta + step)
                if trial[3]:
                    predicted = -(gradient @ step + 0.5 * step @ hessian @ step)
                    ratio = (value - trial_value) / max(predicted, 1e-300)
                    damping *= max(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
                    accepted = True
                    break
            damping *= 4.0
        if not accepted:
            # No decrease at any damping: the loss is flat to solver precision.
            if decrement_tol is None:
                return done(True, "no further decrease of the loss")
            converged = newton_decrement(gradient, hessian) < 10 * decrement_tol
            return done(converged, "no further decrease of the loss")
        change = (value - trial_value) / max(value, 1e-300)
        theta = theta + step
        value, gradient, hessian, _, r = trial
        state["hessian"], state["residuals"] = hessian, r
        iterations += 1
        history.append(value)
        reason = None if stop is None else stop(theta)
        if reason:
            return done(False, reason)
        if change < loss_rtol and np.max(np.abs(step)) < param_atol:
            return done(True, "relative change of loss and parameters below tolerance")
