"""Identification: recovery from the Table 26.2 start, on data from this
project's simulator and from an independent SciPy Radau simulation; the loss
gradient against finite differences; fixed parameters stay fixed; the
uncertainty summary."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    assert_recovered,
    cached,
    drag_reference,
    finite_difference_grad,
    linkage_reference,
    problem_of,
    write_records,
)

import frictionjax as fj
from identification import (
    TABLE_26_2,
    fit,
    gauss_newton_uncertainty,
    load_experiments,
    load_problem,
    loss_function,
    read_record,
    record_csv,
    synthesize,
    truth_systems,
)
from identification.evaluate import loss, normal_equations
from identification.pipeline import fit_experiments
from identification.uncertainty import null_space_coordinates

TRUTH = {"sigma0": 1.4e5, "sigma1": 250.0, "Fs": 1.3, "Vs": 0.014}
FITTED = ("sigma0", "sigma1", "Fs", "Vs")
RELEASES = (0.1, 0.6)
SPEEDS = (0.01, 0.1)
DRAG_STIFFNESS = 50.0


def short_example_toml() -> str:
    """A short joint example: two 1 s linkage releases at 1 kHz (noise 1 um)
    and two 4 s drags at 200 Hz (noise 10 um), truth not Table 26.2."""
    text = ["[truth]"] + [f"{k} = {v!r}" for k, v in TRUTH.items()]
    text += ["[synth]", "seed = 3", "[solver]", "rtol = 1e-8"]
    for tr in RELEASES:
        text += [
            "[[experiment]]",
            f'name = "release_{tr}"',
            'system = "linkage"',
            f'data = "data/release_{tr}.csv"',
            f"release_time = {tr}",
            "noise_sd = 1e-6",
            "duration = 1.0",
            "sample_interval = 1e-3",
        ]
    for u in SPEEDS:
        text += [
            "[[experiment]]",
            f'name = "drag_{u}"',
            'system = "drag"',
            f'data = "data/drag_{u}.csv"',
            f"u = {u}",
            "noise_sd = 1e-5",
            "duration = 4.0",
            "sample_interval = 5e-3",
            "[experiment.known]",
            f"k = {DRAG_STIFFNESS}",
        ]
    return "\n".join(text) + "\n"


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    folder = tmp_path_factory.mktemp("short_example")
    path = folder / "EXPERIMENTS.toml"
    path.write_text(short_example_toml())
    spec = load_experiments(path)
    write_records(spec, synthesize(truth_systems(spec), seed=spec.seed))
    return spec


@pytest.fixture(scope="module")
def synthetic_fit(synthetic):
    return fit_experiments(synthetic, progress=False)


def test_recovers_truth_from_table_defaults(synthetic_fit):
    report = synthetic_fit
    assert report.result.converged, report.result.message
    assert report.result.initial == {n: TABLE_26_2[n] for n in FITTED}
    assert_recovered(report, TRUTH, FITTED)
    # A fit to the noise level: 0.5*sum(r^2) ~ n/2 with unit-weighted noise.
    n = report.n_residuals
    assert abs(2 * report.result.loss / n - 1.0) < 5 * np.sqrt(2.0 / n)
    content = report.to_json()
    for key in ("params", "stderr", "initial", "loss", "iterations", "wall_s"):
        assert key in content
    assert content["converged"] is True
    assert set(content["known"]) == {"sigma2", "Fc", "delta"}


def full_problem(spec):
    """Every experiment of `spec` with its whole record, fitting `FITTED`."""
    return problem_of(spec, FITTED)


WINDOW_END = 0.5  # s, a sample time of every record


def test_window_loss_is_the_loss_of_the_samples_up_to_its_end(synthetic):
    """The loss over the window t <= t_end equals 0.5*sum(((x - data)/sd)^2)
    over those samples only, with x from the SciPy Radau reference."""
    problem = full_problem(synthetic)
    theta = np.log([TABLE_26_2[n] for n in FITTED])
    short, _ = loss(problem, jnp.asarray(theta), jnp.asarray(WINDOW_END, dtype=float))
    expected = 0.0
    for experiment in synthetic.experiments:
        record = read_record(experiment.data)
        x = radau_positions(experiment, TABLE_26_2, duration=WINDOW_END)
        inside = record.t <= WINDOW_END + 1e-12
        assert inside.sum() == x.size
        residual = (x - record.x[inside]) / experiment.noise_sd[0]
        expected += 0.5 * float(np.sum(residual**2))
    # The solver (rtol 1e-8) and Radau agree to 1e-6 of this loss; the
    # samples at t_end alone carry 4 % of it.
    assert float(short) == pytest.approx(expected, rel=1e-5)


def test_loss_gradient_matches_central_differences(synthetic):
    problem = full_problem(synthetic)
    # Away from the minimum, over the first 0.3 s (the window end is traced:
    # no new compilation).
    theta = np.log([1.2e5, 280.0, 1.35, 0.012])
    t_end = jnp.asarray(0.3, dtype=float)
    _, gradient, _, ok, _ = normal_equations(problem, jnp.asarray(theta), t_end)
    assert bool(ok)

    def f(th):
        return float(loss(problem, jnp.asarray(th), t_end)[0])

    reference = finite_difference_grad(f, theta, relative_step=1e-5)
    # The finite differences move the adaptive step sequence; compare to the
    # gradient's size.
    scale = np.linalg.norm(reference)
    np.testing.assert_allclose(np.asarray(gradient), reference, atol=2e-3 * scale)
    assert np.linalg.norm(np.asarray(gradient) - reference) < 1e-3 * scale


# --- independent reference data: SciPy Radau (tests/helpers.py, docs/systems.md)


def radau_positions(experiment, p, duration=None):
    """x (m) of `experiment` with the friction parameters `p`, from the SciPy
    Radau reference at its sample interval, over `duration` (s; default the
    experiment's)."""
    common = dict(
        model="lugre",
        duration=float(experiment.duration if duration is None else duration),
        dt=float(experiment.sample_interval),
        sigma0=p["sigma0"],
        sigma1=p["sigma1"],
        Fs=p["Fs"],
        Vs=p["Vs"],
    )
    if experiment.kind == "linkage":
        _, ys = cached(
            linkage_reference, release_time=experiment.options["release_time"], **common
        )
    else:
        _, ys = cached(
            drag_reference, k=DRAG_STIFFNESS, u=experiment.options["u"], **common
        )
    return ys[:, 0]


@pytest.fixture(scope="module")
def radau_data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("radau_example")
    path = folder / "EXPERIMENTS.toml"
    path.write_text(short_example_toml())
    spec = load_experiments(path)
    rng = np.random.default_rng(11)
    for experiment in spec.experiments:
        ts = np.linspace(
            0.0,
            experiment.duration,
            1 + round(experiment.duration / experiment.sample_interval),
        )
        x = radau_positions(experiment, TRUTH)
        noisy = x + rng.normal(0.0, experiment.noise_sd[0], size=x.shape)
        experiment.data.parent.mkdir(parents=True, exist_ok=True)
        experiment.data.write_text(record_csv(ts, noisy))
    return spec


def test_recovers_truth_from_independent_radau_data(radau_data, synthetic_fit):
    # Same shapes as the synthetic fit: the compiled functions are reused.
    report = fit_experiments(radau_data, progress=False)
    assert report.result.converged, report.result.message
    assert_recovered(report, TRUTH, FITTED)
    # Standard errors agree with the synthetic fit's (same design, same noise).
    for name in FITTED:
        ratio = report.uncertainty.stderr[name] / synthetic_fit.uncertainty.stderr[name]
        assert 0.8 < ratio < 1.25


# --- fixed parameters -------------------------------------------------------


def short_drag_problem(spec, held=None):
    """One 1 s drag record of `spec`: a small problem fitting Fs and Vs only,
    the other parameters held at Table 26.2's values updated by `held`;
    returns (problem, start)."""
    from identification import Record

    experiment = spec.experiments[-1]
    record = read_record(experiment.data)
    keep = record.t <= 1.0
    short = Record(t=record.t[keep], x=record.x[keep])
    start = dict(TABLE_26_2, **(held or {}))
    problem = problem_of(spec, ("Fs", "Vs"), [short], start, [experiment])
    return problem, start


def test_a_shared_float_leaf_turned_into_an_array_is_still_shared(synthetic):
    # A static Stribeck exponent is one Python float shared by the batch;
    # transformations that turn leaves into arrays (optimistix's custom_jvp
    # arguments) hand it over as a 0-d array, which must not be mapped.
    problem, start = short_drag_problem(synthetic)
    (batch,) = problem.batches
    leaves = jax.tree.leaves(batch.systems)
    assert any(isinstance(leaf, float) for leaf in leaves)
    as_arrays = eqx.tree_at(
        lambda b: b.systems,
        batch,
        jax.tree.map(
            lambda a: jnp.asarray(a) if isinstance(a, float) else a, batch.systems
        ),
    )
    values = jnp.asarray([start["Fs"], start["Vs"]])
    adjoint = diffrax.RecursiveCheckpointAdjoint()
    expected, _ = batch.simulate(values, problem.solver, adjoint)
    got, ok = as_arrays.simulate(values, problem.solver, adjoint)
    assert bool(jnp.all(ok))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_fixed_parameters_keep_their_held_values_in_the_fit(synthetic):
    """sigma0 and sigma1, held at values other than the model's defaults, are
    the ones the fitted simulation used: its residuals are those of a
    simulation with the held values and the fitted Fs, Vs, not with the
    defaults."""
    held = {"sigma0": TRUTH["sigma0"], "sigma1": TRUTH["sigma1"]}
    problem, start = short_drag_problem(synthetic, held)
    result = fit(problem, stages=(1.0,), progress=False)
    assert set(result.params) == {"Fs", "Vs"}
    assert result.params["Fs"] != start["Fs"]
    assert result.hessian.shape == (2, 2)
    experiment = synthetic.experiments[-1]
    batch = problem.batches[0]
    data, ts = np.asarray(batch.x[0]), np.asarray(batch.ts[0])

    def residuals(**friction):
        values = dict(TABLE_26_2, **friction)
        system = fj.DragSystem(
            friction=fj.LuGre(**{n: jnp.asarray(values[n]) for n in TABLE_26_2}),
            stiffness=jnp.asarray(DRAG_STIFFNESS),
            speed=jnp.asarray(experiment.options["u"]),
        )
        traj = fj.simulate(system, float(ts[-1]), float(ts[1] - ts[0]), problem.solver)
        return (np.asarray(traj.x) - data) / experiment.noise_sd[0]

    fitted = np.asarray(result.residuals)
    with_held = residuals(**held, **result.params)
    with_defaults = residuals(**result.params)
    # Two solvers at rtol 1e-8 agree to 1e-10 m, 1e-5 of the noise.
    np.testing.assert_allclose(fitted, with_held, rtol=0, atol=1e-3)
    # The defaults move the bristle deflection (Fs/sigma0) by micrometres.
    assert np.max(np.abs(fitted - with_defaults)) > 1.0


def test_uncertainty_of_a_known_information_matrix():
    # Diagonal information in log coordinates: relative stderr = 1/sqrt(F_ii).
    information = np.diag([1e4, 1e6])
    u = gauss_newton_uncertainty(("a", "b"), {"a": 2.0, "b": 5.0}, information)
    assert u.stderr["a"] == pytest.approx(2.0 * 1e-2)
    assert u.stderr["b"] == pytest.approx(5.0 * 1e-3)
    assert u.worst_direction == {"a": 1.0, "b": 0.0}
    assert u.condition_number == pytest.approx(100.0)
    assert u.correlation["a"]["b"] == 0.0
    # A correlated pair: the covariance is the inverse of the information.
    information = np.array([[2.0, 1.0], [1.0, 2.0]])
    u = gauss_newton_uncertainty(("a", "b"), {"a": 1.0, "b": 1.0}, information)
    covariance = np.linalg.inv(information)
    assert u.stderr["a"] == pytest.approx(np.sqrt(covariance[0, 0]))
    assert u.correlation["a"]["b"] == pytest.approx(-0.5)
    worst = np.array([u.worst_direction["a"], u.worst_direction["b"]])
    np.testing.assert_allclose(np.abs(worst), [2**-0.5, 2**-0.5])


def test_a_null_direction_leaves_the_parameters_outside_it_determined():
    # c carries no information (its coupling to a is rounding): a and b are
    # determined as if c were known, c is not.
    information = np.array([[4.0, 1.0, 1e-12], [1.0, 3.0, 0.0], [1e-12, 0.0, 1e-18]])
    u = gauss_newton_uncertainty(tuple("abc"), dict.fromkeys("abc", 1.0), information)
    covariance = np.linalg.inv(information[:2, :2])
    assert u.stderr["a"] == pytest.approx(np.sqrt(covariance[0, 0]), rel=1e-12)
    assert u.stderr["b"] == pytest.approx(np.sqrt(covariance[1, 1]), rel=1e-12)
    assert u.stderr["c"] == float("inf")
    assert u.correlation["a"]["b"] == pytest.approx(-1 / 12**0.5, rel=1e-12)
    assert np.isnan(u.correlation["a"]["c"])
    assert u.condition_number == float("inf")
    np.testing.assert_array_equal(
        null_space_coordinates(information), [False, False, True]
    )
    # a true trade-off: a and b determined only in their sum, c alone
    information = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 4.0]])
    u = gauss_newton_uncertainty(tuple("abc"), dict.fromkeys("abc", 2.0), information)
    assert u.stderr["a"] == u.stderr["b"] == float("inf")
    assert u.stderr["c"] == pytest.approx(2.0 * 0.5)
    np.testing.assert_array_equal(
        null_space_coordinates(information), [True, True, False]
    )


def test_trial_step_with_non_finite_jacobian_is_rejected(synthetic, monkeypatch):
    """A step whose loss is lower but whose sensitivities are not finite is
    rejected like a failed simulation; the fit goes on to the same minimum."""
    import identification.evaluate as fit_module

    problem, start = short_drag_problem(synthetic)
    clean = fit(problem, stages=(1.0,), progress=False)

    real = fit_module.normal_equations
    seen = []

    def poisoned(problem, theta, t_end=None):
        value, gradient, hessian, ok, r = real(problem, theta, t_end)
        key = tuple(np.round(np.asarray(theta), 12))
        if key not in seen:
            seen.append(key)
        if seen.index(key) == 1:  # the first trial point the fit linearizes
            hessian = hessian * jnp.nan
        return value, gradient, hessian, ok, r

    monkeypatch.setattr(fit_module, "normal_equations", poisoned)
    result = fit(problem, stages=(1.0,), progress=False)
    assert len(seen) >= 3, "the poisoned point was not left"
    assert np.all(np.isfinite(result.hessian))
    assert result.loss <= clean.loss * (1 + 1e-6)
    for name in ("Fs", "Vs"):
        assert result.params[name] == pytest.approx(clean.params[name], rel=1e-3)


def test_optax_lbfgs_recovers_truth_from_table_defaults(synthetic):
    # The same short joint example as the Levenberg-Marquardt fit above, by
    # optax L-BFGS on reverse-mode gradients, from the Table 26.2 start.
    report = fit_experiments(
        synthetic, progress=False, optimizer="lbfgs", max_iterations=200
    )
    assert report.result.converged, report.result.message
    assert report.to_json()["optimizer"] == "lbfgs"
    assert_recovered(report, TRUTH, FITTED)


def test_public_loss_is_pure_and_its_modes_agree(synthetic):
    problem, start = load_problem(synthetic.path)
    assert set(start) == set(FITTED)
    point = {n: start[n] + 0.05 for n in FITTED}  # away from the minimum
    reverse = jax.jit(jax.grad(loss_function(problem, t_end=0.3)))(point)
    forward = jax.jit(
        jax.jacfwd(loss_function(problem, diffrax.ForwardMode(), t_end=0.3))
    )(point)
    for name in FITTED:
        assert abs(float(reverse[name]) / float(forward[name]) - 1) < 1e-8, name
    # The same number as the fit's own loss, and batched under vmap.
    value = loss_function(problem, t_end=0.3)
    theta = jnp.stack([point[n] for n in FITTED])
    own, _ = loss(problem, theta, jnp.asarray(0.3, dtype=float))
    batch = {n: jnp.stack([point[n], start[n]]) for n in FITTED}
    values = jax.jit(jax.vmap(value))(batch)
    # (a batched program rounds differently)
    np.testing.assert_allclose(float(values[0]), float(own), rtol=1e-10)
    assert float(values[1]) != float(values[0])
