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

from ..convergence import FINAL, LOOSE, ConvergenceTest, distance
from ._base import AbstractFitter, StageContext, StageOutcome, StartFailed

#: The largest change of any log(param) in one trial of the output-error fits
#: (a factor e^2, about 7.4): `max_step` of `levenberg_marquardt`.
MAX_LOG_STEP = 2.0


@dataclass(frozen=True)
class LevenbergMarquardt(AbstractFitter):
    """Levenberg-Marquardt with Marquardt's diagonal scaling on forward-mode
    Jacobians (`levenberg_marquardt`).

    Attributes:
        test: the last stage's convergence test, in standard errors and
            chi-square units (`identification.convergence`).
        loose: the test of the intermediate stages of a continuation, which
            only need to bring the next stage near its minimum.
        max_step: the largest change of a coordinate in one trial (`None`:
            unbounded).
    """

    test: ConvergenceTest = FINAL
    loose: ConvergenceTest = LOOSE
    max_step: float | None = MAX_LOG_STEP

    default_max_iterations = 50

    def run_stage(self, theta: np.ndarray, context: StageContext) -> StageOutcome:
        test = self.test if context.final else self.loose
        progress = context.progress

        def linearized_here(out):
            if progress is not None:
                progress.update(1)
                progress.set_postfix(
                    loss=f"{out[0]:.6g}", t_end=f"{context.t_end:.3g}s"
                )

        linearized, trial_loss = linearising_trials(
            context.linearized, context.trial_loss, linearized_here
        )
        return levenberg_marquardt(
            linearized,
            trial_loss,
            np.asarray(theta, dtype=float),
            context.max_iterations,
            test,
            [] if context.history is None else context.history,
            context.stop,
            self.max_step,
            context.noise_scale,
            context.saved,
            context.save,
        )


def linearising_trials(
    linearize: Callable,
    trial_loss: Callable,
    on_linearized: Callable | None = None,
) -> tuple[Callable, Callable]:
    """`(linearize, trial_loss)` for `levenberg_marquardt` that linearise a
    trial which follows an accepted one at once: where it is accepted too
    (every trial of the joint example is), the loop asks for that
    linearisation next and gets it without simulating the trial a second
    time. After a rejection, trials are simulated without tangents until
    one is accepted, so a run of rejections costs at most one Jacobian, and
    the loss-only program is compiled only once a trial is rejected.

    Args:
        linearize: `theta -> (loss, gradient, J^T J, ok, residuals)`.
        trial_loss: `theta -> (loss, ok)`.
        on_linearized: called with every linearisation the loop takes up
            (a progress bar's tick).
    """
    pending: dict = {}
    accepting = [True]

    def linearized(theta):
        key = np.asarray(theta).tobytes()
        out = pending.pop(key, None)
        pending.clear()
        if out is None:
            out = linearize(theta)
        accepting[0] = True
        if on_linearized is not None:
            on_linearized(out)
        return out

    def trial(theta):
        pending.clear()
        if accepting[0]:
            out = linearize(theta)
            pending[np.asarray(theta).tobytes()] = out
            # rejected unless linearized() takes it up next
            accepting[0] = False
            return out[0], out[3]
        return trial_loss(theta)

    return linearized, trial


#: Where no step lowers the loss (the loss is flat to the solver's
#: precision), the fit counts as converged if the predicted decrease is below
#: this multiple of the test's (0.1 chi-square, the minimum within 0.32
#: standard errors, at the default test).
STALL_FACTOR = 100.0


def levenberg_marquardt(
    linearize: Callable,
    trial_loss: Callable,
    theta: np.ndarray,
    max_iterations: int,
    test: ConvergenceTest,
    history: list,
    stop: Callable | None = None,
    max_step=None,
    noise_scale: Callable | None = None,
    saved: dict | None = None,
    save: Callable | None = None,
) -> StageOutcome:
    """Minimise `0.5*sum(r^2)` from `theta`.

    Args:
        linearize: `theta -> (loss, gradient, J^T J, ok, residuals)` (NumPy);
            `ok` False where the model failed or anything is not finite.
        trial_loss: `theta -> (loss, ok)`, the cheaper evaluation of a trial.
        theta: start.
        max_iterations: the most linearisations.
        test: converged when the last accepted step and the predicted
            decrease pass it (`identification.convergence`), checked at
            every iterate, or (with its `loss_rtol`) when an accepted step
            lowers the loss by less than that fraction. Where no damping
            lowers the loss, converged if the predicted decrease is below
            `STALL_FACTOR` times the test's.
        history: the loss after each accepted step is appended.
        stop: `theta -> reason or None`, asked after every accepted step; a
            reason ends the run there, unconverged, with that message.
        max_step: the largest change of each component of `theta` one trial
            may make (a number or an array like `theta`); a longer step is
            damped further before anything is simulated. Far outside the
            region where the linearisation holds, trial simulations can be
            very slow (the first iteration of a stick-slip fit spent 36 s on
            13 rejected trials that moved Vs by decades).
        noise_scale: `loss -> s^2` (`identification.convergence.noise_scale`);
            default 1 (residuals weighted by the true noise levels).
        saved: a state `save` was given, to continue from instead of
            `theta` (`identification.checkpoint`): the run goes on as it
            would have from that accepted iterate.
        save: called with the loop's state (a dict of arrays and numbers)
            after every accepted step.

    Returns:
        A `StageOutcome`.

    Raises:
        StartFailed: `linearize` fails at the start.
    """
    scale_of = (lambda loss: 1.0) if noise_scale is None else noise_scale
    step = None
    lowered = np.inf  # by the last step, the larger of actual and predicted

    def here():
        return distance(step, gradient, hessian, scale_of(value), lowered)

    def done(converged, message, where=None):
        where = here() if where is None else where
        if not converged:
            message = f"{message}; {where.text()}"
        return StageOutcome(
            np.asarray(theta),
            value,
            iterations,
            evaluations,
            hessian,
            r,
            converged,
            message,
            where,
        )

    if saved is None:
        value, gradient, hessian, ok, r = linearize(theta)
        if not ok:
            raise StartFailed("the simulation failed at the starting parameters")
        damping = 1e-3
        evaluations = 0
        iterations = 1
    else:
        theta, value, gradient, hessian, r = (
            np.asarray(saved["theta"]),
            float(saved["value"]),
            np.asarray(saved["gradient"]),
            np.asarray(saved["hessian"]),
            np.asarray(saved["residuals"]),
        )
        damping, evaluations = float(saved["damping"]), int(saved["evaluations"])
        iterations = int(saved["iterations"])
        step = None if saved["step"] is None else np.asarray(saved["step"])
        lowered = float(saved["lowered"])
    while True:
        where = here()
        if test.met(where):
            return done(
                True,
                f"converged: {where.text()}",
                where,
            )
        if iterations >= max_iterations:
            return done(False, "maximum iterations reached", where)
        diagonal = np.diag(hessian)
        scale = np.maximum(diagonal, 1e-12 * max(np.max(diagonal), 1e-300))
        accepted = False
        while damping < 1e12:
            try:
                trial_step = -np.linalg.solve(
                    hessian + damping * np.diag(scale), gradient
                )
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            if not np.all(np.isfinite(trial_step)) or (
                max_step is not None and np.any(np.abs(trial_step) > max_step)
            ):
                damping *= 10.0
                continue
            trial_value, trial_ok = trial_loss(theta + trial_step)
            evaluations += 1
            if trial_ok and np.isfinite(trial_value) and trial_value < value:
                # The loss went down; the step stands only if the Jacobian
                # there is finite too (a failed or overflowing sensitivity
                # solve rejects the step like a failed simulation does).
                trial = linearize(theta + trial_step)
                if trial[3]:
                    predicted = -(
                        gradient @ trial_step + 0.5 * trial_step @ hessian @ trial_step
                    )
                    ratio = (value - trial_value) / max(predicted, 1e-300)
                    damping *= max(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
                    accepted = True
                    break
            damping *= 4.0
        if not accepted:
            # No decrease at any damping: the loss is flat to solver precision.
            where = distance(None, gradient, hessian, scale_of(value))
            converged = where.decrease_chi2 <= STALL_FACTOR * test.decrease_chi2
            return done(converged, "no further decrease of the loss", where)
        change = (value - trial_value) / max(value, 1e-300)
        lowered = max(value - trial_value, predicted)
        theta = theta + trial_step
        step = trial_step
        value, gradient, hessian, _, r = trial
        iterations += 1
        history.append(value)
        if save is not None:
            save(
                dict(
                    theta=theta,
                    value=value,
                    gradient=gradient,
                    hessian=hessian,
                    residuals=r,
                    damping=damping,
                    evaluations=evaluations,
                    iterations=iterations,
                    step=step,
                    lowered=lowered,
                )
            )
        reason = None if stop is None else stop(theta)
        if reason:
            return done(False, reason)
        if test.loss_rtol is not None and change < test.loss_rtol:
            return done(True, "relative decrease of the loss below tolerance")
