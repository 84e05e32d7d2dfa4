"""The convergence test in statistical units (`identification.convergence`):
its two numbers against their closed forms on linear least squares, a
singular information matrix, and Levenberg-Marquardt on a nonlinear fit
against SciPy's `least_squares` at tight tolerances: converged at the
optimum, at an iteration cap that lands on it too, and unconverged with its
distance where the cap comes first."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from identification.convergence import (
    FINAL,
    ConvergenceTest,
    distance,
    noise_scale,
    remaining,
)
from identification.fitters.levenberg_marquardt import (
    levenberg_marquardt,
    linearising_trials,
)


def linear_problem(seed=0, n=200, p=3):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, p)) * np.array([1.0, 10.0, 0.1])[:p]
    truth = rng.standard_normal(p)
    y = a @ truth + rng.standard_normal(n)
    best = np.linalg.lstsq(a, y, rcond=None)[0]
    return a, y, best


def test_the_distance_of_a_linear_fit_is_its_closed_form():
    a, y, best = linear_problem()
    covariance = np.linalg.inv(a.T @ a)
    se = np.sqrt(np.diag(covariance))
    offset = np.array([0.3, -0.2, 0.05]) * se
    theta = best + offset
    gradient = a.T @ (a @ theta - y)
    step = np.array([0.01, -0.5, 2.0]) * se
    d = distance(step, gradient, a.T @ a)
    # chi-square is quadratic: the decrease to the minimum is offset^T H offset
    assert d.decrease_chi2 == pytest.approx(offset @ (a.T @ a) @ offset, rel=1e-10)
    assert d.step_se == pytest.approx(2.0, rel=1e-10)
    assert d.optimum_se == pytest.approx(np.sqrt(d.decrease_chi2))
    # at the minimum nothing is left
    at_best = distance(None, a.T @ (a @ best - y), a.T @ a)
    assert at_best.step_se == 0.0 and at_best.decrease_chi2 < 1e-20


def test_an_unknown_noise_level_scales_both_numbers_by_the_reduced_chi_square():
    a, y, best = linear_problem(seed=1)
    weight = 1.0 / 0.01  # residuals ten times the unit noise
    theta = best + 0.01
    r = weight * (a @ theta - y)
    gradient, hessian = weight * a.T @ r, weight**2 * a.T @ a
    loss = 0.5 * float(r @ r)
    s2 = noise_scale(loss, len(y), a.shape[1], noise_known=False)
    assert s2 == pytest.approx(2 * loss / (len(y) - 3))
    assert noise_scale(loss, len(y), 3, noise_known=True) == 1.0
    raw = distance(np.ones(3), gradient, hessian, 1.0)
    scaled = distance(np.ones(3), gradient, hessian, s2)
    assert scaled.decrease_chi2 == pytest.approx(raw.decrease_chi2 / s2, rel=1e-12)
    assert scaled.step_se == pytest.approx(raw.step_se / np.sqrt(s2), rel=1e-12)


def test_an_undetermined_direction_neither_holds_up_nor_counts():
    a, y, best = linear_problem(seed=2, p=2)
    # a third parameter the data do not see at all
    hessian = np.zeros((3, 3))
    hessian[:2, :2] = a.T @ a
    gradient = np.zeros(3)
    gradient[:2] = a.T @ (a @ best - y)
    d = distance(np.array([0.0, 0.0, 1e6]), gradient, hessian)
    assert d.step_se == 0.0
    assert d.decrease_chi2 < 1e-20
    assert FINAL.met(d)
    bad = distance(None, gradient, np.full((3, 3), np.nan))
    assert not FINAL.met(bad)


def decay(theta, t):
    amplitude, rate = np.exp(theta)
    return amplitude * np.exp(-rate * t)


def decay_fit(sigma=0.01, seed=3):
    """A nonlinear weighted least-squares fit in log-parameters, with its
    linearisation (residuals weighted by 1/sigma)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 5.0, 400)
    y = decay(np.log([2.0, 0.7]), t) + sigma * rng.standard_normal(t.size)

    def residuals(theta):
        return (decay(theta, t) - y) / sigma

    def jacobian(theta):
        model = decay(theta, t)
        return np.stack([model, -np.exp(theta[1]) * t * model], axis=1) / sigma

    def linearize(theta):
        r, j = residuals(theta), jacobian(theta)
        return 0.5 * r @ r, j.T @ r, j.T @ j, True, r

    def trial(theta):
        r = residuals(theta)
        return 0.5 * r @ r, True

    reference = least_squares(
        residuals,
        np.log([1.0, 1.5]),
        jac=jacobian,
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        method="lm",
    ).x
    se = np.sqrt(np.diag(np.linalg.inv(jacobian(reference).T @ jacobian(reference))))
    return linearize, trial, reference, se


def test_levenberg_marquardt_stops_at_scipys_optimum_within_the_test():
    linearize, trial, reference, se = decay_fit()
    out = levenberg_marquardt(
        linearize, trial, np.log([1.0, 1.5]), 50, FINAL, [], max_step=2.0
    )
    assert out.converged, out.message
    assert out.message.startswith("converged: last step")
    assert np.all(np.abs(out.theta - reference) / se < 0.032)
    assert min(out.distance.step_se, out.distance.optimum_se) <= FINAL.step_se
    assert out.distance.decrease_chi2 <= FINAL.decrease_chi2
    # the test's numbers, recomputed from the result
    _, g, h, _, _ = linearize(out.theta)
    assert distance(None, g, h).decrease_chi2 == pytest.approx(
        out.distance.decrease_chi2, rel=1e-9, abs=1e-30
    )


def test_a_cap_that_lands_on_the_optimum_is_converged_and_one_short_of_it_is_not():
    linearize, trial, reference, se = decay_fit()
    start = np.log([1.0, 1.5])
    needed = levenberg_marquardt(linearize, trial, start, 50, FINAL, []).iterations
    at_cap = levenberg_marquardt(linearize, trial, start, needed, FINAL, [])
    assert at_cap.converged, at_cap.message
    short = levenberg_marquardt(linearize, trial, start, needed - 2, FINAL, [])
    assert not short.converged
    assert short.message.startswith("maximum iterations reached; last step")
    assert "standard errors" in short.message and "chi-square" in short.message
    assert not FINAL.met(short.distance)


def test_a_looser_test_stops_sooner_and_a_relative_loss_test_stops_too():
    linearize, trial, _, _ = decay_fit()
    start = np.log([1.0, 1.5])
    tight = levenberg_marquardt(linearize, trial, start, 50, FINAL, [])
    loose = levenberg_marquardt(
        linearize,
        trial,
        start,
        50,
        ConvergenceTest(step_se=np.inf, decrease_chi2=1.0),
        [],
    )
    assert loose.converged and loose.iterations < tight.iterations
    assert loose.distance.decrease_chi2 <= 1.0
    relative = levenberg_marquardt(
        linearize,
        trial,
        start,
        50,
        ConvergenceTest(step_se=0.0, decrease_chi2=0.0, loss_rtol=1e-3),
        [],
    )
    assert relative.converged
    assert relative.message == "relative decrease of the loss below tolerance"


def test_a_solver_that_ran_its_own_loop_is_judged_by_the_step_that_remains():
    linearize, _, reference, se = decay_fit()
    _, g, h, _, _ = linearize(reference + 0.1 * se)
    d = remaining(g, h, 0.0)
    # the Gauss-Newton step back is about 0.1 standard errors per parameter
    assert 0.05 < d.step_se < 0.2
    assert not FINAL.met(d)
    _, g, h, _, _ = linearize(reference)
    assert FINAL.met(remaining(g, h, 0.0))


def test_a_jittering_step_at_the_models_minimum_is_converged():
    """Steps of 0.03 standard errors lowering chi-square by the residuals'
    numerical noise (3e-3), the Gauss-Newton minimum 0.002 standard errors
    away: converged (the drive train's motor-angle fit); the same steps with
    the minimum 0.03 away are not."""
    from identification.convergence import Distance

    assert FINAL.met(Distance(0.028, 5.2e-6, 3.1e-3))
    assert not FINAL.met(Distance(0.028, 9e-4, 3.1e-3))
    assert not FINAL.met(Distance(0.028, 2e-3, 5e-4))


def test_trials_after_an_accepted_step_are_linearised_once_and_taken_up():
    # The same iterates and result as the plain loop, with each accepted
    # trial's linearisation reused: fewer linearisations plus loss-only
    # trials in all, and loss-only trials only after a rejection.
    linearize, trial, _, _ = decay_fit()
    start = np.log([1.0, 1.5])
    plain = levenberg_marquardt(linearize, trial, start, 50, FINAL, [])
    calls, ticks = [], []

    def counted_linearize(theta):
        calls.append("J")
        return linearize(theta)

    def counted_trial(theta):
        calls.append("loss")
        return trial(theta)

    wrapped = linearising_trials(counted_linearize, counted_trial, ticks.append)
    reused = levenberg_marquardt(*wrapped, start, 50, FINAL, [])
    np.testing.assert_array_equal(reused.theta, plain.theta)
    assert reused.iterations == plain.iterations
    assert reused.evaluations == plain.evaluations
    # every linearisation the loop used was reported once
    assert len(ticks) == plain.iterations
    assert calls.count("J") + calls.count("loss") < plain.iterations + plain.evaluations
    # a loss-only trial comes only after a trial's linearisation was dropped
    assert "loss" in calls
    for k, call in enumerate(calls):
        if call == "loss":
            assert "J" in calls[:k]
