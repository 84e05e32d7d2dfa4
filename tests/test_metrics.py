"""Metrics (docs/metrics.md) on synthetic signals with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from frictionjax.metrics import trajectory_metrics

X0 = -0.04
BAND = 0.02 * abs(X0)
TS = np.linspace(0.0, 8.0, 8001)


def omega_ending_at_zero(k):
    """An angular frequency (rad/s) with cos(8*omega) = 0, so x(8 s) = 0 and
    the crossings of x - x_final are those of x."""
    return 2 * np.pi * (k + 0.25) / 8.0


def damped(t, decay=0.8, omega=omega_ending_at_zero(10)):
    """x(t) = x0*exp(-decay*t)*cos(omega*t), starting at x0."""
    return X0 * np.exp(-decay * t) * np.cos(omega * t)


@pytest.fixture(scope="module")
def metrics_fn():
    return jax.jit(trajectory_metrics)


def metrics_of(fn, x):
    return jax.tree.map(float, fn(jnp.asarray(TS), jnp.asarray(x), X0))


def test_damped_cosine_known_answers(metrics_fn):
    decay, omega = 0.8, omega_ending_at_zero(10)
    m = metrics_of(metrics_fn, damped(TS, decay, omega))
    assert m.band == pytest.approx(BAND)
    # Upward zeros of -cos(omega*t) at omega*t = pi/2 + 2*pi*k.
    assert m.t_zc == pytest.approx(0.5 * np.pi / omega, abs=1e-6)
    # Upward crossings of a damped cosine are exactly 2*pi/omega apart.
    assert m.period == pytest.approx(2 * np.pi / omega, rel=1e-5)
    # Settling: the last time |x(t) - x(8)| = band, found by root search on
    # the continuous signal near the last grid sample outside the band.
    x_final = damped(8.0, decay, omega)
    fine = np.linspace(0, 8, 800_001)
    outside = np.abs(damped(fine, decay, omega) - x_final) > BAND
    i = np.nonzero(outside)[0][-1]
    t_exact = brentq(
        lambda t: abs(damped(t, decay, omega) - x_final) - BAND, fine[i], fine[i + 1]
    )
    assert m.t_settle == pytest.approx(t_exact, abs=1e-3)
    assert m.t_settle <= t_exact
    assert m.settle_after_zc == pytest.approx(m.t_settle - m.t_zc)
    amplitude_t = np.linspace(0, 8, 8_000_001)
    assert m.max_amplitude == pytest.approx(
        damped(amplitude_t, decay, omega).max(), abs=1e-6
    )
    assert m.x_final == pytest.approx(x_final)


def test_hysteresis_ignores_small_ringing(metrics_fn):
    # Three real cycles, then micrometre ringing at a different frequency:
    # only the large crossings count.
    omega = 2 * np.pi * 2.0
    x = np.where(TS < 1.5, X0 * np.cos(omega * TS), 0.0)
    x = x + np.where(TS >= 1.5, 2e-6 * np.sin(2 * np.pi * 40 * TS), 0.0)
    m = metrics_of(metrics_fn, x)
    assert m.period == pytest.approx(0.5, rel=1e-4)


def test_signal_that_never_crosses_zero(metrics_fn):
    # Creeps towards 0 from below and stops at -0.5 um: no crossing, no period.
    x = X0 * np.exp(-3 * TS) - 5e-7
    m = metrics_of(metrics_fn, x)
    assert np.isnan(m.t_zc)
    assert np.isnan(m.settle_after_zc)
    assert np.isnan(m.period)
    t_exact = np.log(abs(X0) / (BAND + X0 * np.exp(-24.0))) / 3
    assert m.t_settle == pytest.approx(t_exact, abs=1e-3)
    assert m.max_amplitude == pytest.approx(x.max())


def test_tiny_overshoot_is_not_an_excursion(metrics_fn):
    # Rises to +0.5 um (below the 1 um threshold): no zero crossing.
    x = (X0 - 5e-7) * np.exp(-3 * TS) + 5e-7
    assert np.isnan(metrics_of(metrics_fn, x).t_zc)


def test_settled_signal_and_constant_signal(metrics_fn):
    m = metrics_of(metrics_fn, np.full_like(TS, X0))
    assert m.t_settle == 0.0
    assert np.isnan(m.period) and np.isnan(m.t_zc)


def test_failed_run_is_nan(metrics_fn):
    x = damped(TS)
    x[4000:] = np.nan
    m = metrics_of(metrics_fn, x)
    for name in (
        "x_final",
        "t_settle",
        "t_zc",
        "settle_after_zc",
        "period",
        "max_amplitude",
    ):
        assert np.isnan(getattr(m, name)), name


def test_vmaps_over_runs(metrics_fn):
    omegas = np.array([omega_ending_at_zero(k) for k in (8, 12, 20)])
    xs = np.stack([damped(TS, 0.5, w) for w in omegas])
    batched = jax.jit(jax.vmap(trajectory_metrics, in_axes=(None, 0, None)))(
        jnp.asarray(TS), jnp.asarray(xs), X0
    )
    assert batched.period.shape == (3,)
    np.testing.assert_allclose(
        np.asarray(batched.period), 2 * np.pi / omegas, rtol=1e-5
    )
    for k in range(3):
        single = metrics_of(metrics_fn, xs[k])
        assert float(batched.t_settle[k]) == single.t_settle
