"""Identification from stick-slip drag records alone (no linkage releases):
multiple shooting from the Table 26.2 start, on data from this project's
simulator and from an independent SciPy Radau simulation; its Gauss-Newton
matrix, assembled from per-window blocks, against the dense Jacobian; the
decorrelation test that makes `auto` switch; bad strategies rejected."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    assert_recovered,
    cached,
    drag_reference,
    problem_of,
    write_records,
)

import frictionjax as fj
from identification import (
    DataError,
    Record,
    decorrelation,
    fit,
    load_experiments,
    read_record,
    synthesize,
    truth_systems,
)
from identification.clock import Clock
from identification.pipeline import fit_experiments, solver_from
from identification.problems import ResidualLayout
from identification.problems.shooting import (
    MIN_WINDOW_STEPS,
    ShootingProblem,
    loss_by_parts,
    normal_equations_by_parts,
    shooting_batch,
    shooting_normal_equations,
    window_solver,
)

TRUTH = {"sigma0": 1.4e5, "sigma1": 250.0, "Fs": 1.3, "Vs": 0.014}
FITTED = ("sigma0", "sigma1", "Fs", "Vs")
SPEEDS = (0.05, 0.1)  # m/s; both slip within the record at Table 26.1's k
DURATION = 10.0  # s
INTERVAL = 1e-2  # s (100 Hz)
NOISE = 1e-5  # m


def stick_slip_toml(extra: str = "") -> str:
    """Two 10 s drags at 100 Hz through Table 26.1's 5 N/m spring (noise
    10 um); no releases."""
    text = ["[truth]"] + [f"{k} = {v!r}" for k, v in TRUTH.items()]
    text += ["[synth]", "seed = 5", "[solver]", "rtol = 1e-8", extra]
    for u in SPEEDS:
        text += [
            "[[experiment]]",
            f'name = "drag_{u}"',
            'system = "drag"',
            f'data = "data/drag_{u}.csv"',
            f"u = {u}",
            f"noise_sd = {NOISE}",
            f"duration = {DURATION}",
            f"sample_interval = {INTERVAL}",
        ]
    return "\n".join(text) + "\n"


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("stick_slip") / "EXPERIMENTS.toml"
    path.write_text(stick_slip_toml())
    spec = load_experiments(path)
    write_records(spec, synthesize(truth_systems(spec), seed=spec.seed))
    return spec


@pytest.fixture(scope="module")
def radau(tmp_path_factory):
    path = tmp_path_factory.mktemp("stick_slip_radau") / "EXPERIMENTS.toml"
    path.write_text(stick_slip_toml())
    spec = load_experiments(path)
    rng = np.random.default_rng(17)
    records = {}
    for e in spec.experiments:
        ts, ys = cached(
            drag_reference,
            model="lugre",
            duration=DURATION,
            dt=INTERVAL,
            u=e.options["u"],
            **TRUTH,
        )
        records[e.name] = Record(t=ts, x=ys[:, 0] + rng.normal(0, NOISE, ts.size))
    write_records(spec, records)
    return spec


@pytest.fixture(scope="module")
def shooting_fit(synthetic):
    return fit_experiments(
        synthetic, progress=False, strategy="multiple-shooting", window_samples=100
    )


def test_multiple_shooting_recovers_truth_from_table_defaults(shooting_fit):
    report = shooting_fit
    result = report.result
    assert result.converged, result.message
    assert result.strategy == "multiple-shooting"
    assert_recovered(report, TRUTH, FITTED)
    # A fit to the noise level: 0.5*sum(r^2) ~ n/2 with unit-weighted noise.
    n = report.n_residuals
    assert abs(2 * result.loss / n - 1.0) < 5 * np.sqrt(2.0 / n)
    kinds = [s.kind.split(" (")[0] for s in result.stages]
    assert kinds == [
        "window states",
        "multiple shooting",
        "output error, windows joined",
    ]
    content = report.to_json()
    assert content["strategy"] == "multiple-shooting"
    assert content["stages"][-1]["kind"] == "output error, windows joined"


def test_multiple_shooting_recovers_truth_from_independent_radau_data(
    radau, shooting_fit
):
    # Same shapes as the synthetic fit: the compiled functions are reused.
    report = fit_experiments(
        radau, progress=False, strategy="multiple-shooting", window_samples=100
    )
    assert report.result.converged, report.result.message
    assert_recovered(report, TRUTH, FITTED)
    for name in FITTED:
        ratio = report.uncertainty.stderr[name] / shooting_fit.uncertainty.stderr[name]
        assert 0.7 < ratio < 1.4, name


def test_plain_output_error_decorrelates_on_these_records(synthetic):
    # What multiple shooting is for: from the Table 26.2 start the full-record
    # output error ends far above the noise, with smooth residuals, and the
    # decorrelation test that makes `auto` switch says so.
    spec = synthetic
    problem = problem_of(spec, FITTED)
    result = fit(
        problem,
        stages=(1.0,),
        progress=False,
        strategy="continuation",
        max_iterations=8,
    )
    chi2, rho = decorrelation(problem, result.residuals, DURATION)
    assert chi2 > 4.0 and rho > 0.5, (chi2, rho)


def test_decorrelation_of_white_and_of_shifted_residuals():
    # White noise: chi-square ~ 1, lag-1 autocorrelation ~ 0. A staircase
    # against the same staircase shifted: large and smooth.
    rng = np.random.default_rng(0)
    ts = jnp.asarray(np.tile(np.linspace(0.0, 10.0, 1001), (2, 1)))
    layout = ResidualLayout(
        times=np.asarray(ts).ravel(),
        series=np.repeat([0, 1], 1001),
        experiments=("a", "b"),
    )
    problem = type("P", (), {"names": ("a", "b"), "layout": lambda self: layout})()
    white = rng.normal(size=ts.size)
    chi2, rho = decorrelation(problem, white, 10.0)
    assert abs(chi2 - 1.0) < 0.1 and abs(rho) < 0.1
    stairs = np.floor(np.asarray(ts) / 2.0)
    shifted = np.floor((np.asarray(ts) - 0.3) / 2.0)
    chi2, rho = decorrelation(problem, 10.0 * (stairs - shifted).ravel(), 10.0)
    assert chi2 > 4.0 and rho > 0.5
    # Only the samples up to the window end count.
    late = np.where(np.asarray(ts).ravel() > 5.0, 100.0, 0.0) + white
    assert decorrelation(problem, late, 5.0)[0] < 1.2


def test_window_gauss_newton_matrix_equals_dense_jacobian(synthetic):
    # The per-window block assembly against J^T J of the dense forward-mode
    # Jacobian of every residual, on 1.5 s and 1 s of the records (3 and 2
    # windows): two batches, assembled in one program and by parts.
    spec = synthetic
    records = []
    for e, n in zip(spec.experiments, (151, 101)):
        r = read_record(e.data)
        records.append(Record(t=r.t[:n], x=r.x[:n]))
    problem = problem_of(spec, FITTED, records)
    assert len(problem.batches) == 2
    shooting = ShootingProblem(
        batches=[shooting_batch(b, 50) for b in problem.batches],
        parameters=problem.parameters,
        solver=solver_from(spec),
    )
    theta = problem.start()
    u = jnp.asarray(shooting.start(theta)) * 1.01  # off the start's structure
    value, gradient, hessian, ok, r = shooting_normal_equations(shooting, u)
    assert bool(ok)
    jacobian = jax.jacfwd(lambda w: shooting.residuals(w, diffrax.ForwardMode())[0])(u)
    dense_r = shooting.residuals(u)[0]
    np.testing.assert_allclose(r, dense_r, rtol=1e-9, atol=1e-9)
    scale = float(jnp.max(jnp.abs(jacobian.T @ jacobian)))
    np.testing.assert_allclose(hessian, jacobian.T @ jacobian, atol=1e-12 * scale)
    np.testing.assert_allclose(
        gradient, jacobian.T @ r, atol=1e-12 * float(jnp.max(jnp.abs(jacobian.T @ r)))
    )
    assert float(value) == pytest.approx(0.5 * float(jnp.sum(r**2)), rel=1e-12)
    # (3 + 2) windows x 3 states after the 4 parameters.
    assert hessian.shape == (4 + 5 * 3,) * 2
    # one program per batch (`Clock.timed_parts`), the blocks placed on the
    # host
    clock = Clock()
    by_parts = normal_equations_by_parts(shooting, np.asarray(u), clock)
    assert by_parts[3] and clock.calls == {"shooting_normal_equations": 1}
    np.testing.assert_allclose(by_parts[4], dense_r, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(by_parts[2], jacobian.T @ jacobian, atol=1e-12 * scale)
    np.testing.assert_allclose(by_parts[1], gradient, rtol=1e-10, atol=1e-300)
    assert by_parts[0] == pytest.approx(float(value), rel=1e-12)
    assert loss_by_parts(shooting, np.asarray(u), clock)[0] == pytest.approx(
        float(value), rel=1e-12
    )


def test_window_starts_come_from_the_record(synthetic):
    # Position and velocity at each window start from a local quadratic fit
    # of the record: within a few noise levels of the noise-free truth.
    spec = synthetic
    quiet = [dataclasses.replace(e, noise_sd=1e-300) for e in truth_systems(spec)]
    clean = synthesize(quiet, seed=0)
    (batch,) = problem_of(spec, FITTED).batches
    windows = shooting_batch(batch, 100)
    start = np.asarray(windows.start * windows.state_unit)
    firsts = np.asarray(windows.ts[:, 0])
    for i, e in enumerate(spec.experiments):
        t, x = clean[e.name].t, clean[e.name].x
        mine = np.arange(i * 10, (i + 1) * 10)
        x_true = np.interp(firsts[mine], t, x)
        # The ends of a window's local fit are one-sided; allow for that.
        assert np.all(np.abs(start[mine, 0] - x_true) < 5 * NOISE)


def test_unknown_strategy_is_a_data_error(tmp_path):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(stick_slip_toml('[fit]\nstrategy = "shooting"'))
    with pytest.raises(DataError, match=r"\[fit\]: strategy must be one of"):
        load_experiments(path)
    path.write_text(stick_slip_toml("[fit]\nwindow_samples = 1"))
    with pytest.raises(DataError, match=r"\[fit\]: window_samples"):
        load_experiments(path)


def test_a_window_gets_its_share_of_the_records_step_budget():
    """A window may take its share of the record's `max_steps` (in
    proportion to its length), at least `MIN_WINDOW_STEPS` and at most the
    record's; the other settings are the record's."""
    record = fj.SolverConfig(rtol=1e-8, atol=1e-10, max_steps=1_000_000)
    window = window_solver(record, 100, 4001)  # 4,000 intervals
    assert window.max_steps == 25_000
    assert (window.rtol, window.atol) == (1e-8, 1e-10)
    # every window of a batch is one vmap: the stages written out
    assert window.solver == record.solver.for_wide_batches()
    assert window.solver.stages == "unrolled"
    assert window_solver(record, 2, 4001).max_steps == MIN_WINDOW_STEPS
    small = fj.SolverConfig(max_steps=500)
    assert window_solver(small, 100, 4001).max_steps == 500
    assert window_solver(record, 5000, 4001).max_steps == 1_000_000
