"""Practical identifiability from the profile likelihood.

The Gauss-Newton standard errors (`identification.uncertainty`) describe
the loss as a quadratic around the result. Where the data barely determine
a parameter, that picture can be wrong by orders of magnitude: on drag
records that never break loose (presliding only, displacements at one to
three noise levels) a fit reached Vs = 1.5e-6 m/s with a standard error of
40 %, while the truth, 0.015 m/s, explained the data within 10 chi-square
units. The test here is the likelihood ratio along each parameter's profile
(Raue et al., Bioinformatics 25, 2009): hold the parameter a factor
`PROFILE_FACTOR` away from its estimate, in each direction, refit the others,
and see how much chi-square rises. A parameter whose profile rises by less
than the simultaneous threshold `chi2_p(95 %)` (`profile_threshold`: the
95 % point of chi-square with as many degrees of freedom as fitted
parameters, the joint confidence region's boundary; 9.49 for four) in either
direction is not determined by the records within that factor: it is
reported unidentifiable, with an infinite standard error, rather than as a
value fitted to noise. On those presliding records the profile of Vs was
flat, 4.4 chi-square above the minimum, from 1.5e-5 to 0.15 m/s (the dip at
1.5e-6 is the noise's): above the pointwise 3.84, below the joint 9.49.

The refits reuse the fit's compiled linearisation (the held coordinate's row
and column are dropped from the normal equations), so they compile nothing.
Each is Levenberg-Marquardt to a loose test (a predicted decrease under 0.1
chi-square) within `PROFILE_EVALUATIONS` simulations; it stops early once
chi-square is below the threshold (decided: refitting only lowers it). A
refit that ends at its budget above the threshold counts the parameter as
identifiable in that direction: the profile's minimum there is not known
to be lower. On the presliding records the unidentifiable profiles decided
within 6 simulations; an identifiable one (sigma0, 13 % relative standard
error) ran to 90 without a budget, 170 s of simulations at stiffnesses ten
times the estimate's.

Profiles cost refits, and a refit at a held value can be far slower than
the fit's own simulations (a softer bristle breaks loose: on the presliding
records a held sigma0 took 10 s a linearisation against 0.15 s at the
estimate). So `fit` computes them only where the local analysis is not
already decisive, within a time budget shared equally by the parameters
(the fit's own iteration time, at least `PROFILE_MIN_BUDGET_S`; one slow
profile cannot starve the others); a parameter whose profile its share does
not finish is left undecided (`Profile.identifiable` is `None`), not called
identifiable. The ones profiled
(`needs_profile`) are those whose relative
standard error exceeds `PROFILED_RELATIVE_STDERR`, where the quadratic
picture spans a range over which the model can change character. A
parameter determined to a few percent is not profiled.
"""

import time
from dataclasses import dataclass

import numpy as np

from .convergence import ConvergenceTest
from .fitters.levenberg_marquardt import levenberg_marquardt
from .solution import json_number

#: How far each profile holds its parameter from the estimate: a factor 10
#: (in the coordinate's own scale: log for a positive parameter).
PROFILE_FACTOR = 10.0

#: The confidence level of the profile threshold (`profile_threshold`).
PROFILE_LEVEL = 0.95

#: The most simulations (linearisations and trials) of each refit.
PROFILE_EVALUATIONS = 8

#: The profiles' time budget: at least this (s), or the fit's own iteration
#: time where that is longer; parameters not reached are left undecided.
PROFILE_MIN_BUDGET_S = 10.0

#: Parameters with a larger relative standard error are profiled.
PROFILED_RELATIVE_STDERR = 0.2


@dataclass(frozen=True)
class Profile:
    """One parameter's profile at `PROFILE_FACTOR` from its estimate.

    Attributes:
        name: the parameter.
        rise_chi2: `(down, up)`: the rise of chi-square with the parameter
            held a factor below and above the estimate and the others
            refitted (an upper bound where the refit stopped early).
        threshold: the rise an identifiable parameter's profile reaches on
            both sides (`profile_threshold`).
        identifiable: both rises reach `threshold` (`None`: the time
            budget ran out first, undecided).
        iterations: linearisations of the two refits.
    """

    name: str
    rise_chi2: tuple
    threshold: float
    identifiable: bool | None
    iterations: int

    def to_json(self) -> dict:
        """The profile as `fit.json`'s identifiability block writes it."""
        return {
            "factor": PROFILE_FACTOR,
            "rise_chi2_down": json_number(self.rise_chi2[0]),
            "rise_chi2_up": json_number(self.rise_chi2[1]),
            "threshold_chi2": self.threshold,
            "identifiable": self.identifiable,
        }


def profile_threshold(parameters: int) -> float:
    """The rise of chi-square a determined parameter's profile must reach:
    the `PROFILE_LEVEL` point of chi-square with `parameters` degrees of
    freedom (the joint confidence region's boundary)."""
    from scipy.stats import chi2  # (a second to import: only where profiled)

    return float(chi2.ppf(PROFILE_LEVEL, max(int(parameters), 1)))


def needs_profile(relative_stderr: dict) -> tuple[str, ...]:
    """The parameters whose relative standard error exceeds
    `PROFILED_RELATIVE_STDERR` (or is not finite), most uncertain first."""
    chosen = [
        name
        for name, value in relative_stderr.items()
        if not np.isfinite(value) or value > PROFILED_RELATIVE_STDERR
    ]
    return tuple(sorted(chosen, key=lambda n: -relative_stderr[n]))


def profiles(
    linearize,
    theta: np.ndarray,
    loss: float,
    names: tuple,
    chosen: tuple,
    relative: np.ndarray,
    stderr_theta: np.ndarray,
    scale: float = 1.0,
    budget_s: float = np.inf,
    undetermined: np.ndarray | None = None,
) -> dict[str, Profile]:
    """The `Profile` of each parameter of `chosen`.

    Args:
        linearize: `theta -> (loss, gradient, J^T J, ok, residuals)` of the
            full records (the fit's own).
        theta: the estimate.
        loss: `0.5*sum(r^2)` there.
        names: the coordinates' names, in `theta` order.
        chosen: the names to profile.
        relative: whether each coordinate is a log (`ParameterSet.relative`);
            a coordinate that is not is held `PROFILE_FACTOR` standard errors
            away instead (`stderr_theta`, in the coordinate).
        stderr_theta: standard errors in the coordinates.
        scale: `s^2` (1 where the residuals are weighted by the true noise).
        budget_s: the time the profiles may take, s, shared equally by the
            parameters (a slow one cannot use another's); a profile not
            finished within its share is undecided.
        undetermined: whether each coordinate lies along the null space of
            the Gauss-Newton matrix (`null_space_coordinates`). One of them
            that its profile names unidentifiable is held at the estimate in
            the later profiles' refits: the loss does not depend on it there,
            so a Levenberg-Marquardt step would move it by the damping
            alone, into regions where the model may not even simulate.
    """
    out = {}
    fixed = np.zeros(theta.size, dtype=bool)
    threshold = profile_threshold(len(names))
    share = budget_s / max(len(chosen), 1)
    for name in chosen:
        deadline = time.monotonic() + share
        i = names.index(name)
        if relative[i]:
            offset = np.log(PROFILE_FACTOR)
        elif np.isfinite(stderr_theta[i]) and stderr_theta[i] > 0:
            offset = PROFILE_FACTOR * stderr_theta[i]
        else:
            out[name] = Profile(name, (0.0, 0.0), threshold, False, 0)
            continue
        rises, iterations = [], 0
        free = ~fixed
        free[i] = False
        for sign in (-1.0, 1.0):
            rise, used = _held_refit(
                linearize,
                theta,
                loss,
                i,
                sign * offset,
                scale,
                threshold,
                deadline,
                free,
            )
            rises.append(rise)
            iterations += used
        decided = [r for r in rises if r is not None]
        if decided and min(decided) < threshold:
            identifiable = False
        elif len(decided) == 2:
            identifiable = True
        else:
            identifiable = None
        rises = tuple(np.nan if r is None else r for r in rises)
        out[name] = Profile(name, rises, threshold, identifiable, iterations)
        if identifiable is False and undetermined is not None and undetermined[i]:
            fixed[i] = True
    return out


class _Decided(Exception):
    """A profile refit that has already answered its question."""


def _held_refit(
    linearize, theta, loss, index, offset, scale, threshold, deadline, others
):
    """The rise of chi-square with coordinate `index` held at
    `theta[index] + offset` and the coordinates where `others` is true
    refitted (the rest held at `theta`) (`None` where the deadline came first
    and the rise is not known to be below `threshold`); and the
    linearisations used."""
    held = theta.copy()
    held[index] += offset
    used = [0]
    lowest = [np.inf]

    def full(sub):
        point = held.copy()
        point[others] = sub
        return point

    def rise_of(value):
        return 2.0 * (value - loss) / scale

    def evaluate(sub):
        if used[0] >= PROFILE_EVALUATIONS:
            raise _Decided(lowest[0])
        if time.monotonic() > deadline:
            raise _Decided(None)
        out = linearize(full(sub))
        used[0] += 1
        if out[3]:
            lowest[0] = min(lowest[0], rise_of(out[0]))
            if lowest[0] < threshold:
                raise _Decided(lowest[0])
        return out

    def partial(sub):
        value, gradient, hessian, ok, r = evaluate(sub)
        return value, gradient[others], hessian[np.ix_(others, others)], ok, r

    def trial(sub):
        value, _, _, ok, _ = evaluate(sub)
        return value, ok

    try:
        outcome = levenberg_marquardt(
            partial,
            trial,
            theta[others].copy(),
            PROFILE_EVALUATIONS,
            ConvergenceTest(step_se=np.inf, decrease_chi2=0.1),
            [],
        )
    except _Decided as decided:
        rise = decided.args[0]
        return (None if rise is None else float(rise)), used[0]
    except Exception:  # the model cannot be simulated there at all
        return float("inf"), used[0]
    return rise_of(outcome.loss), used[0]
