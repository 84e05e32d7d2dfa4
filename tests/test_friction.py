"""Friction models against the analytic properties listed in docs/friction.md."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import frictionjax as fj

FC = 0.981


@eqx.filter_jit
def _integrate_state(model, amplitudes, duration, z0, atol=1e-14):
    """Integrate dz/dt at v(t) = a0 + a1*sin(6*pi*t) + a2*sin(34*pi*t), vmapped
    over rows of `amplitudes` (and of `z0`)."""

    def one(a, z_init):
        def velocity(t):
            return (
                a[0] + a[1] * jnp.sin(6 * jnp.pi * t) + a[2] * jnp.sin(34 * jnp.pi * t)
            )

        term = diffrax.ODETerm(lambda t, z, args: model.state_rhs(velocity(t), z))
        sol = diffrax.diffeqsolve(
            term,
            diffrax.Kvaerno5(),
            t0=0.0,
            t1=duration,
            dt0=1e-6,
            y0=z_init,
            saveat=diffrax.SaveAt(ts=jnp.linspace(0.0, duration, 401)),
            stepsize_controller=diffrax.PIDController(rtol=1e-9, atol=atol),
            max_steps=400_000,
        )
        return sol.ys

    return jax.vmap(one)(amplitudes, z0)


def _constant(vs):
    vs = jnp.asarray(vs, dtype=float)
    return jnp.stack([vs, jnp.zeros_like(vs), jnp.zeros_like(vs)], axis=1)


def test_lugre_steady_state_is_stribeck_map():
    model = fj.LuGre()
    vs = np.array([-0.5, -0.02, -0.003, 0.001, 0.01, 0.3])
    g = FC + (1.5 * FC - FC) * np.exp(-((vs / 0.01) ** 2))
    z_ss = g * np.sign(vs) / model.sigma0
    # Slowest relaxation rate sigma0*|v|/g is 68/s (v = 1 mm/s): 0.5 s is 34 time
    # constants.
    zs = _integrate_state(model, _constant(vs), 0.5, jnp.zeros((len(vs), 1)))
    np.testing.assert_allclose(zs[:, -1, 0], z_ss, rtol=1e-8)
    Ff = jax.vmap(model.force)(jnp.asarray(vs), zs[:, -1])
    np.testing.assert_allclose(Ff, g * np.sign(vs) + 0.04 * vs, rtol=1e-7)
    np.testing.assert_allclose(Ff, model.steady_state_force(vs), rtol=1e-7)


def test_lugre_steady_state_is_fixed_point_exactly():
    model = fj.LuGre()
    v = jnp.linspace(-1.0, 1.0, 201)
    v = v[v != 0]
    z_ss = model.stribeck(v) * jnp.sign(v) / model.sigma0
    rates = jax.vmap(lambda vi, zi: model.state_rhs(vi, zi[None]))(v, z_ss)
    np.testing.assert_allclose(rates, 0.0, atol=1e-15)


def test_lugre_bristle_bound_under_oscillating_velocity():
    model = fj.LuGre(Fs=2.0 * FC, Vs=0.05)
    bound = model.Fs / model.sigma0
    z0 = jnp.array([[0.0], [bound], [-bound], [0.5 * bound]])
    amplitudes = jnp.tile(jnp.array([[0.0, 0.2, 0.05]]), (4, 1))
    zs = _integrate_state(model, amplitudes, 1.0, z0, atol=1e-12)
    assert np.max(np.abs(zs)) <= bound * (1 + 1e-9)
    # The velocity reverses: z must have swept across most of the band.
    assert np.min(zs) < -0.5 * bound and np.max(zs) > 0.5 * bound


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    v=st.floats(-10.0, 10.0, allow_nan=False),
    frac=st.floats(-1.0, 1.0),
)
def test_lugre_rate_relaxes_to_steady_state_and_points_inward_at_bound(v, frac):
    """Inside the band, at z = frac*Fs/sigma0, the rate is the relaxation
    sigma0*|v|/g(v)*(z_ss - z) towards z_ss = g(v)*sign(v)/sigma0 (eq. 26.4
    rearranged, g the Stribeck curve); on |z| = Fs/sigma0 it never points
    outward: the band is invariant."""
    model = fj.LuGre()
    sigma0, Fc, Fs, Vs = (
        float(getattr(model, n)) for n in ("sigma0", "Fc", "Fs", "Vs")
    )
    bound = Fs / sigma0
    g = Fc + (Fs - Fc) * np.exp(-((v / Vs) ** 2))
    z_ss = g * np.sign(v) / sigma0
    z = frac * bound
    rate = float(model.state_rhs(jnp.asarray(v), jnp.asarray([z]))[0])
    expected = sigma0 * abs(v) / g * (z_ss - z)
    assert rate == pytest.approx(expected, rel=1e-12, abs=1e-13 * max(abs(v), 1.0))
    assert rate * (z_ss - z) >= -1e-13 * max(abs(v), 1.0) * abs(z_ss - z)
    for z in (bound, -bound):
        rate = float(model.state_rhs(jnp.asarray(v), jnp.asarray([z]))[0])
        assert rate * np.sign(z) <= 1e-12 * max(abs(v), 1.0)


def test_dahl_constant_velocity_limit():
    model = fj.Dahl()
    vs = np.array([-0.1, 0.05])
    zs = _integrate_state(model, _constant(vs), 0.1, jnp.zeros((2, 1)))
    np.testing.assert_allclose(zs[:, -1, 0], FC * np.sign(vs) / model.sigma0, rtol=1e-8)
    Ff = jax.vmap(model.force)(jnp.asarray(vs), zs[:, -1])
    np.testing.assert_allclose(Ff, FC * np.sign(vs), rtol=1e-8)


def test_sigmoid_tends_to_sign():
    v = jnp.array([-1.0, -0.1, -0.01, -1e-4, 1e-5, 1e-3, 0.1, 1.0])
    errors = []
    for n in [50.0, 500.0, 5000.0, 50000.0]:
        model = fj.CoulombSigmoid(Fc=FC, n=n)
        Ff = jax.vmap(lambda vi: model.force(vi, jnp.zeros(0)))(v)
        errors.append(float(jnp.max(jnp.abs(Ff - FC * jnp.sign(v)))))
    assert all(b < a for a, b in zip(errors, errors[1:]))
    # Figure 26.3: at n = 5000 the sigmoid is within 1e-10 N of sign for |v| >= 0.01.
    fine = jnp.array([-1.0, -0.01, 0.01, 1.0])
    model = fj.CoulombSigmoid(Fc=FC, n=5000.0)
    Ff = jax.vmap(lambda vi: model.force(vi, jnp.zeros(0)))(fine)
    assert float(jnp.max(jnp.abs(Ff - FC * jnp.sign(fine)))) < 1e-10


def test_sigmoid_matches_logistic_form_and_is_stable():
    model = fj.CoulombSigmoid(Fc=FC, n=5000.0)
    v = jnp.linspace(-1e-3, 1e-3, 101)
    logistic = FC * (2.0 / (1.0 + jnp.exp(-5000.0 * v)) - 1.0)
    Ff = jax.vmap(lambda vi: model.force(vi, jnp.zeros(0)))(v)
    np.testing.assert_allclose(Ff, logistic, atol=1e-14)
    # Where exp(-n*v) overflows the logistic form is inf/nan; tanh is exact.
    big = jax.vmap(lambda vi: model.force(vi, jnp.zeros(0)))(jnp.array([-1e6, 1e6]))
    np.testing.assert_allclose(big, [-FC, FC])
    slope = jax.grad(lambda vi: model.force(vi, jnp.zeros(0)))(jnp.asarray(-1e6))
    assert np.isfinite(slope)


def test_stribeck_map_limits():
    model = fj.Stribeck()
    assert float(model.force(jnp.asarray(1e-9), jnp.zeros(0))) == pytest.approx(
        float(model.Fs), rel=1e-9
    )
    assert float(model.force(jnp.asarray(1.0), jnp.zeros(0))) == pytest.approx(
        float(model.Fc + model.sigma2), rel=1e-9
    )
    assert float(fj.Viscous(0.5).force(jnp.asarray(2.0), jnp.zeros(0))) == 1.0


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: fj.LuGre(sigma0=-1.0), "sigma0"),
        (lambda: fj.LuGre(Vs=0.0), "Vs"),
        (lambda: fj.LuGre(Fs=float("nan")), "Fs"),
        (lambda: fj.Dahl(Fc=0.0), "Fc"),
        (lambda: fj.CoulombSigmoid(n=float("inf")), "n"),
        (lambda: fj.Viscous(sigma2=-0.1), "sigma2"),
    ],
)
def test_bad_parameters_name_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_models_are_pytrees_of_parameters():
    model = fj.LuGre.from_damping_ratio(0.3)
    assert model.sigma1 == pytest.approx(2 * 0.3 * np.sqrt(1e5))
    leaves = jax.tree_util.tree_leaves(model)
    assert len(leaves) == 7  # sigma0, sigma1, sigma2, Fc, Fs, Vs, delta
