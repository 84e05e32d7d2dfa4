"""Fitting the flexible laws (`identification.learned`): exact reverse-mode
gradients for every array parameter, and a record that the exponential
Stribeck form cannot fit, fitted by the spline law to the noise level."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import Parallel

import frictionjax as fj
from identification import (
    INITIAL_VALUES,
    Experiment,
    Record,
    fit,
    fit_learned,
    learned_problem,
    open_loop_problem,
    roughness,
)
from identification.kinds import law_of, with_values
from identification.learned import learned_objective


def _linkage_experiment(name, record, friction=None):
    system = fj.Linkage(
        friction=fj.LuGre() if friction is None else friction,
        forcing=fj.LinearRelease(0.1),
    )
    return Experiment(name=name, system=system, record=record, noise_sd=1e-6)


def test_coordinates_round_trip_and_the_penalties():
    law = fj.GreyBoxLuGre()
    record = Record(t=np.linspace(0.0, 0.1, 11), x=np.zeros(11))
    problem = learned_problem(
        [_linkage_experiment("one", record)], law, ("Fc", "correction")
    )
    theta = problem.start()
    assert float(theta[0]) == pytest.approx(np.log(float(law.Fc)))
    assert theta.size == 1 + 33
    back = problem.systems_at(theta)["one"].friction
    assert eqx.tree_equal(
        eqx.filter(back, eqx.is_inexact_array), eqx.filter(law, eqx.is_inexact_array)
    )
    weights = sum(float(jnp.sum(layer.weight**2)) for layer in law.correction.layers)
    assert float(roughness(law)) == pytest.approx(weights)
    # Knot values on a straight line have no roughness; a kink has.
    straight = fj.SplineLuGre(Fc=1.0, increments=np.full(7, 0.2))
    assert float(roughness(straight)) == pytest.approx(0.0, abs=1e-28)
    assert float(roughness(fj.SplineLuGre())) > 0


def _release_experiments():
    truth = fj.simulate(
        fj.Linkage(friction=fj.LuGre(Fs=2.0), forcing=fj.LinearRelease(0.1)),
        duration=0.3,
        dt=0.02,
    )
    record = Record(t=np.asarray(truth.ts), x=np.asarray(truth.x))
    return [_linkage_experiment("release", record)]


def _reverse_and_forward(law, fields):
    """Gradients of the fit's objective (0.3 s of the linkage: the release
    and the first swing) with respect to `fields` of `law`, reverse mode (the
    fit's) and forward mode, flattened."""
    problem = learned_problem(
        _release_experiments(), law, fields, fj.default_solver(1e-8)
    )
    reverse, _ = learned_objective(problem, holdout=0.25, regularization=1e-3)
    forward = eqx.tree_at(
        lambda o: o.adjoint, reverse, diffrax.ForwardMode(), is_leaf=lambda x: x is None
    )
    u = jnp.asarray(problem.start())
    # Off the start, so that every weight of a network has a gradient.
    u = u + 0.1 * jnp.cos(jnp.arange(u.size, dtype=float))
    t_end = jnp.asarray(0.3)

    @eqx.filter_jit
    def gradient(objective, u, derivative):
        return derivative(lambda params: objective.loss(params, t_end))(u)

    return (
        np.asarray(gradient(reverse, u, jax.grad)),
        np.asarray(gradient(forward, u, jax.jacfwd)),
    )


def _assert_equal_modes(a, b):
    assert np.all(np.isfinite(a)) and np.count_nonzero(b) > 0.8 * b.size
    error = np.abs(a - b) / np.maximum(np.abs(b), 1e-9 * np.max(np.abs(b)))
    assert np.max(error) < 1e-8, f"worst relative difference {np.max(error):.3g}"


def test_reverse_mode_equals_forward_mode_for_the_network_weights():
    a, b = _reverse_and_forward(fj.GreyBoxLuGre(sigma0=5e4), ("correction",))
    assert a.size == 33
    _assert_equal_modes(a, b)


@pytest.mark.slow
def test_reverse_mode_equals_forward_mode_for_every_array_parameter():
    """The three flexible laws side by side: every entry of every array and
    network field, and the floors (about 11 min on a loaded 2-core CPU)."""
    laws = (
        fj.SplineLuGre(sigma0=5e4),
        fj.AsymmetricSplineLuGre(sigma0=5e4),
        fj.GreyBoxLuGre(sigma0=5e4),
    )
    a, b = _reverse_and_forward(Parallel(laws=laws), ("laws",))
    # 3 + 1 + 7 (spline), 3 + 2 + 14 (asymmetric), 6 + 33 (grey box)
    assert a.size == 69
    _assert_equal_modes(a, b)


# --- A curve the exponential form cannot represent -------------------------------

KNOWN = {"sigma0": 1e5, "sigma1": 316.0, "sigma2": 100.0}
SPEEDS = (0.002, 0.005, 0.01, 0.02, 0.04)  # m/s
NOISE, STIFFNESS = 1e-5, 500.0


def two_level_curve(v):
    """A Stribeck curve with two levels, N: no `Fc + (Fs - Fc)*exp(-|v/Vs|^d)`."""
    s = jnp.abs(v)
    return 1.0 + 0.4 * jnp.exp(-((s / 0.005) ** 2)) + 0.3 * jnp.exp(-((s / 0.03) ** 2))


class TwoLevelLuGre(fj.AbstractFriction):
    """LuGre (de Canudas Wit et al. 1995) around `two_level_curve`."""

    state_size = 1

    def state_rhs(self, v, z):
        return v - KNOWN["sigma0"] * jnp.abs(v) * z / two_level_curve(v)

    def force(self, v, z):
        dz = self.state_rhs(v, z)
        return KNOWN["sigma0"] * z[0] + KNOWN["sigma1"] * dz[0] + KNOWN["sigma2"] * v

    def state_scale(self):
        return jnp.array([1.7 / KNOWN["sigma0"]])


def _drag_records(duration, seed=0):
    """Drag records at `SPEEDS` (k = 500 N/m: the mass reaches steady sliding,
    whose spring force is the static curve plus sigma2*u), 20 ms samples."""
    rng = np.random.default_rng(seed)
    out = []
    for u in SPEEDS:
        system = fj.DragSystem(friction=TwoLevelLuGre(), stiffness=STIFFNESS, speed=u)
        traj = fj.simulate(
            system, duration=duration, dt=0.02, solver=fj.default_solver(1e-10)
        )
        assert int(traj.result) == 0
        x = np.asarray(traj.x) + NOISE * rng.standard_normal(np.size(traj.x))
        out.append(Record(t=np.asarray(traj.ts), x=x))
    return out


def _drag_experiments(model, records, init):
    law = law_of(model, init)
    out = []
    for i, (u, record) in enumerate(zip(SPEEDS, records)):
        system = fj.DragSystem(friction=law, stiffness=STIFFNESS, speed=u)
        system = with_values(system, init, "start", set(init))
        out.append(
            Experiment(name=f"u{i}", system=system, record=record, noise_sd=NOISE)
        )
    return out


@pytest.mark.slow
def test_spline_law_fits_a_two_level_dip_to_the_noise_where_lugre_cannot():
    """About 10 min on a 2-core CPU; identification/examples/learned/ runs the
    same study with the grey-box law too (notebook 05)."""
    records = _drag_records(2.0)
    init = dict(INITIAL_VALUES, **KNOWN, Fc=1.0, Fs=1.7, Vs=0.01)
    solver = fj.default_solver(1e-6)
    # LuGre, its best: Levenberg-Marquardt on Fc, Fs, Vs, first two thirds.
    keep = int(np.sum(records[0].t <= records[0].t[-1] * 2 / 3))
    short = [Record(t=r.t[:keep], x=r.x[:keep]) for r in records]
    result = fit(
        open_loop_problem(
            _drag_experiments("lugre", short, init), ("Fc", "Fs", "Vs"), solver=solver
        ),
        progress=False,
        strategy="continuation",
    )
    r = result.residuals
    lugre_rms = np.sqrt(np.mean(r**2))
    lugre_lag1 = np.sum(r[1:] * r[:-1]) / np.sum(r * r)
    assert lugre_rms > 3 and lugre_lag1 > 0.5, (lugre_rms, lugre_lag1)
    # The spline law from a wide exponential curve, by L-BFGS.
    knots = (0.0, 0.0025, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.045, 0.06)
    start = fj.SplineLuGre.from_lugre(
        fj.LuGre(**KNOWN, Fc=1.0, Fs=1.7, Vs=0.02, delta=jnp.asarray(1.0)), knots
    )
    learned = fit_learned(
        learned_problem(
            _drag_experiments("spline_lugre", records, init),
            start,
            ("Fc", "increments"),
            solver,
        ),
        stages=(0.5, 1.0),
        max_iterations=100,
        regularization=1e-4,
    )
    assert learned.train_rms < 1.2 and learned.holdout_rms < 1.3, learned
    # The learned curve is the true one where the records slide steadily.
    speeds = jnp.asarray(SPEEDS[1:])
    np.testing.assert_allclose(
        jax.vmap(learned.law.stribeck)(speeds), two_level_curve(speeds), rtol=5e-3
    )
