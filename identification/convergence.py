"""When a least-squares fit has converged, in the units of its statistics.

A fit of residuals weighted by 1/noise has converged when going on could not
change its answer by anything its own standard errors could see. Two numbers
say so, both from the Gauss-Newton model `H = J^T J`, `g = J^T r` at the
current iterate (the tests MINPACK's `xtol`/`ftol` and Dennis and
Schnabel's stopping rules express in relative terms, here in statistical
ones):

- the last accepted step, in standard errors: `max_i |dtheta_i| / se_i`,
  `se_i = sqrt(s^2 (H^-1)_ii)`;
- the decrease of chi-square the Gauss-Newton step predicts from here,
  `g^T H^-1 g / s^2`: the square of the distance to the model's minimum in
  the metric of the covariance (a decrease d puts the minimum at most
  `sqrt(d)` standard errors away along the worst direction).

`s^2` is 1 where the residuals are weighted by the true noise levels, and the
reduced chi-square `2*loss/(n - p)` where they are not (the covariance's
own scale, `identification.uncertainty`). Directions the data do not
determine (a singular `H`) carry an infinite standard error: a step along
them counts as 0 standard errors and they predict no decrease, so an
unidentifiable parameter cannot hold a fit up.

The thresholds (`ConvergenceTest`): a last step of at most 0.01 standard
errors, or a predicted minimum that close (a predicted decrease of at most
1e-4: at the solver's noise floor the accepted steps jitter, on the drive
train's motor-angle records 0.03 standard errors a step with the minimum
0.002 away), and a predicted decrease of at most 1e-3 chi-square units (the
minimum within 0.032 standard errors) or a last step that lowered
chi-square by at most that much, actually and as predicted (MINPACK's `ftol`
test: in a curved valley the Gauss-Newton step overshoots, the damped steps
that are accepted crawl, and the full step's prediction stays high; on
presliding-only drag records the last stage crawled 50 iterations at 4e-4
standard errors a step while the Gauss-Newton step still predicted 0.09).
Both are far below anything a confidence interval shows and well above the
solver's own noise floor at the fits' default tolerances (rtol 1e-8).
"""

from dataclasses import dataclass

import numpy as np

from .uncertainty import information_eigen


@dataclass(frozen=True)
class Distance:
    """How far a fit's iterate is from converged.

    Attributes:
        step_se: the last accepted step, in standard errors (largest over
            the parameters; 0 before any step).
        decrease_chi2: the decrease of chi-square the Gauss-Newton step
            predicts from here (chi-square units; `inf` where the
            Gauss-Newton matrix is not finite).
        step_decrease_chi2: what the last accepted step lowered chi-square
            by, the larger of its actual and its predicted decrease (`inf`
            before any step).
    """

    step_se: float
    decrease_chi2: float
    step_decrease_chi2: float = np.inf

    @property
    def optimum_se(self) -> float:
        """The predicted minimum's distance, in standard errors along the
        worst direction: `sqrt(decrease_chi2)`."""
        return float(np.sqrt(max(self.decrease_chi2, 0.0)))

    def text(self) -> str:
        """The distance in words, for messages."""
        lowered = (
            f", lowering chi-square by {self.step_decrease_chi2:.3g}"
            if np.isfinite(self.step_decrease_chi2)
            else ""
        )
        return (
            f"last step {self.step_se:.3g} standard errors{lowered}; predicted "
            f"decrease {self.decrease_chi2:.3g} chi-square (minimum within "
            f"{self.optimum_se:.3g} standard errors)"
        )


@dataclass(frozen=True)
class ConvergenceTest:
    """A fit stage's convergence test (module docstring).

    Attributes:
        step_se: converged only where the last accepted step moved no
            parameter by more than this, in standard errors, or the
            Gauss-Newton step from here would not (its minimum within this
            many standard errors)...
        decrease_chi2: ...and either the Gauss-Newton step predicts at most
            this decrease of chi-square, or the last step lowered it by at
            most this (actually and as predicted: MINPACK's `ftol` test, for
            a curved valley where the Gauss-Newton step overshoots and the
            damped steps that are accepted have stopped making progress).
        loss_rtol: also converged where an accepted step lowers the loss by
            less than this fraction of it (`None`: no such test). The loose
            phases of multiple shooting and the EMPS carriage's fit (whose
            published figures are stated at a relative tolerance) use it.
    """

    step_se: float = 0.01
    decrease_chi2: float = 1e-3
    loss_rtol: float | None = None

    def met(self, distance: Distance) -> bool:
        """Whether `distance` passes the statistical test."""
        least = min(distance.decrease_chi2, distance.step_decrease_chi2)
        # the last step, or the Gauss-Newton step from here (Dennis and
        # Schnabel's gradient test): where the residuals' numerical noise
        # jitters the accepted steps, the model's minimum is the better judge
        near = min(distance.step_se, distance.optimum_se) <= self.step_se
        return near and least <= self.decrease_chi2


#: The final stage's test (module docstring).
FINAL = ConvergenceTest()

#: An intermediate stage of a continuation only brings the next stage near
#: its minimum: within one standard error (a predicted decrease of 1
#: chi-square unit), or a step that lowers the loss by less than 1e-4.
LOOSE = ConvergenceTest(step_se=np.inf, decrease_chi2=1.0, loss_rtol=1e-4)


def noise_scale(loss: float, samples: int, parameters: int, noise_known: bool) -> float:
    """`s^2`: 1 where the residuals are weighted by the true noise levels,
    else the reduced chi-square `2*loss/(samples - parameters)`."""
    if noise_known:
        return 1.0
    return 2.0 * float(loss) / max(int(samples) - int(parameters), 1)


class _Eigenbasis:
    """`H`'s pseudo-inverse in its eigenbasis: `H^+ = V diag(inverse) V^T`
    with the directions the information leaves undetermined dropped
    (`identification.uncertainty.information_eigen`), `kept` the others.

    Everything the test needs is taken in this basis rather than by forming
    `H^+` and the projection `V diag(kept) V^T`: on multiple shooting's
    matrices (a thousand unknowns) those two n x n products cost 40 % of
    the eigendecomposition again (n = 964: 211 ms a test against 275 ms)."""

    def __init__(self, hessian: np.ndarray):
        _, eigenvalues, self.vectors, floor = information_eigen(hessian)
        kept = eigenvalues > floor
        inverse = np.zeros_like(eigenvalues)
        with np.errstate(over="ignore"):  # an H of denormal numbers: dropped
            inverse[kept] = 1.0 / eigenvalues[kept]
        self.kept = kept & np.isfinite(inverse)
        self.inverse = np.where(self.kept, inverse, 0.0)

    def quadratic(self, g: np.ndarray) -> float:
        """`g^T H^+ g`."""
        coordinates = self.vectors.T @ g
        return float(np.sum(self.inverse * np.square(coordinates)))

    def solve(self, g: np.ndarray) -> np.ndarray:
        """`H^+ g`."""
        return self.vectors @ (self.inverse * (self.vectors.T @ g))

    def project(self, v: np.ndarray) -> np.ndarray:
        """`v`'s part along the directions kept."""
        return self.vectors @ (self.kept * (self.vectors.T @ v))

    def diagonal(self) -> np.ndarray:
        """`diag(H^+)`."""
        return np.square(self.vectors) @ self.inverse


def _eigenbasis(hessian: np.ndarray) -> _Eigenbasis | None:
    """`_Eigenbasis` of `hessian`; `None` where it is not finite."""
    hessian = np.asarray(hessian, dtype=float)
    if not np.all(np.isfinite(hessian)):
        return None
    return _Eigenbasis(hessian)


def distance(
    step: np.ndarray | None,
    gradient: np.ndarray,
    hessian: np.ndarray,
    scale: float = 1.0,
    step_decrease: float = np.inf,
) -> Distance:
    """The `Distance` of an iterate from converged.

    Args:
        step: the last accepted step in the fit's coordinates (`None`
            before any).
        gradient: `J^T r` at the iterate.
        hessian: `J^T J` at the iterate.
        scale: `s^2` (`noise_scale`).
        step_decrease: what the last step lowered the loss `0.5*sum(r^2)`
            by, the larger of actual and predicted (`inf` before any).
    """
    basis = _eigenbasis(hessian)
    gradient = np.asarray(gradient, dtype=float)
    if basis is None or not np.all(np.isfinite(gradient)):
        return Distance(np.inf, np.inf)
    return _distance(step, gradient, basis, scale, step_decrease)


def _distance(step, gradient, basis: _Eigenbasis, scale, step_decrease) -> Distance:
    """`distance` from `H`'s `_Eigenbasis`."""
    scale = max(float(scale), 1e-300)
    decrease = max(basis.quadratic(gradient), 0.0) / scale
    if step is None:
        return Distance(0.0, decrease)
    lowered = 2.0 * float(step_decrease) / scale
    # Only the part of the step along directions the data determine counts:
    # along the others the standard error is infinite.
    step = np.abs(basis.project(np.asarray(step, dtype=float)))
    se = np.sqrt(np.maximum(basis.diagonal(), 0.0) * scale)
    ratios = np.where(se > 0, step / np.maximum(se, 1e-300), 0.0)
    return Distance(float(np.max(ratios, initial=0.0)), decrease, lowered)


def remaining(gradient, hessian, loss: float, noise_scale=None) -> Distance:
    """The `Distance` of an iterate whose last step is not known (a solver
    that ran its own loop): the step counted is the Gauss-Newton step that
    remains from it, `-H^-1 g`.

    Args:
        gradient, hessian: `J^T r` and `J^T J` at the iterate.
        loss: `0.5*sum(r^2)` there.
        noise_scale: `loss -> s^2` (default 1).
    """
    scale = 1.0 if noise_scale is None else noise_scale(loss)
    basis = _eigenbasis(hessian)
    gradient = np.asarray(gradient, dtype=float)
    if basis is None or not np.all(np.isfinite(gradient)):
        return Distance(np.inf, np.inf)
    return _distance(-basis.solve(gradient), gradient, basis, scale, np.inf)
