"""The linkage design's pieces: the blended release profile and the soft
settling time, against closed forms (the optimisation itself runs in
benchmarks/linkage_design.py: minutes of compilation)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import frictionjax as fj
from identification.design.linkage import friction_draws, soft_settling_time


def test_blended_release_spans_the_linear_ramp_and_the_smooth_step():
    ts = np.linspace(0.0, 0.8, 33)
    hold = 63.36
    for shape, reference in (
        (0.0, fj.LinearRelease(0.5)),
        (1.0, fj.SmoothRelease(0.5)),
    ):
        blended = fj.BlendedRelease(0.5, shape)
        np.testing.assert_allclose(
            [blended(t, hold) for t in ts], [reference(t, hold) for t in ts], atol=1e-12
        )
    half = fj.BlendedRelease(0.5, 0.25)
    s = 0.3 / 0.5
    expected = hold * (0.75 * (1 - s) + 0.25 * (1 - 3 * s**2 + 2 * s**3))
    assert float(half(0.3, hold)) == pytest.approx(expected, rel=1e-12)
    assert float(half(0.0, hold)) == pytest.approx(hold)
    assert float(half(0.5, hold)) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(half.jump_ts(), [0.5])
    with pytest.raises(ValueError, match="shape"):
        fj.BlendedRelease(0.5, 1.5)


def test_soft_settling_time_of_a_step_out_of_the_band():
    # Outside the band with a soft indicator of exactly 1 until T, inside
    # (at the final value) after: the surrogate is T.
    x0, softness, T = -0.04, 0.1, 0.6
    band = 0.02 * abs(x0)
    excess = np.log(np.expm1(np.e - 1.0))  # log1p(softplus(excess)) = 1
    deviation = band * np.sqrt(1.0 + softness * excess)
    ts = np.linspace(0.0, 4.0, 4001)
    x = np.where(ts < T, 0.01 + deviation, 0.01)
    value = soft_settling_time(jnp.asarray(ts), jnp.asarray(x), x0, softness)
    assert float(value) == pytest.approx(T, rel=0.01)
    # Inside the band all along: nearly nothing; later excursions cost more.
    inside = soft_settling_time(jnp.asarray(ts), jnp.full(ts.size, 0.01), x0)
    assert float(inside) < 0.05
    later = np.where((ts > 1.0) & (ts < 1.0 + T), 0.01 + deviation, 0.01)
    assert float(soft_settling_time(jnp.asarray(ts), jnp.asarray(later), x0)) > T
    grad = jax.grad(lambda x: soft_settling_time(jnp.asarray(ts), x, x0))(
        jnp.asarray(x)
    )
    assert np.all(np.isfinite(np.asarray(grad)))


def test_friction_draws_follow_the_covariance():
    params = {"Fs": 1.3, "Vs": 0.014}
    covariance = np.array([[1e-4, 5e-5], [5e-5, 4e-4]])
    draws = friction_draws(params, covariance, ("Fs", "Vs"), 20000, seed=3)
    assert draws["Fs"][0] == pytest.approx(1.3) and draws["Vs"][0] == pytest.approx(
        0.014
    )
    logs = np.log(np.stack([draws["Fs"], draws["Vs"]]))
    np.testing.assert_allclose(np.cov(logs), covariance, rtol=0.05)
