"""The flexible friction laws: the monotone-spline LuGre (symmetric and
asymmetric) and the grey-box LuGre with a network correction."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import linkage_angular_acceleration, release_force_np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

import frictionjax as fj
from frictionjax.models import (
    FRICTION_MODELS,
    default_parameters,
    friction_from_values,
    friction_parameters,
    parameter_values,
)

SPEEDS = jnp.linspace(-0.05, 0.05, 2001)  # m/s, beyond the last default knot


def _curve(law, v):
    return jax.vmap(law.stribeck)(v)


# --- Exact reduction at the initial parameters --------------------------------


def test_default_spline_passes_through_lugres_curve_at_every_knot():
    lugre, spline = fj.LuGre(), fj.SplineLuGre()
    knots = jnp.asarray(spline.knots)
    np.testing.assert_array_equal(_curve(spline, knots), lugre.stribeck(knots))
    np.testing.assert_array_equal(_curve(spline, -knots), lugre.stribeck(knots))
    asymmetric = fj.AsymmetricSplineLuGre()
    np.testing.assert_array_equal(_curve(asymmetric, -knots), lugre.stribeck(knots))
    # Between knots a cubic follows the Gaussian curve to a few mN.
    between = jnp.linspace(0.0, spline.knots[-1], 301)
    gap = np.max(np.abs(_curve(spline, between) - lugre.stribeck(between)))
    assert 0 < gap < 0.01 * float(lugre.Fs)


def test_from_lugre_reduces_at_the_knots_for_any_curve():
    lugre = fj.LuGre(Fc=2.0, Fs=3.5, Vs=0.004, delta=jnp.asarray(0.8))
    knots = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05)
    spline = fj.SplineLuGre.from_lugre(lugre, knots)
    values = _curve(spline, jnp.asarray(knots))
    np.testing.assert_allclose(values, lugre.stribeck(jnp.asarray(knots)), rtol=1e-14)


def test_greybox_is_lugre_exactly_at_its_initial_parameters():
    lugre, greybox = fj.LuGre(), fj.GreyBoxLuGre()
    v = jnp.linspace(-0.05, 0.05, 41)
    z = jnp.linspace(-1.4e-5, 1.4e-5, 41)[:, None]
    forces = jax.vmap(greybox.force)(v, z)
    np.testing.assert_array_equal(forces, jax.vmap(lugre.force)(v, z))
    system = fj.Linkage(forcing=fj.LinearRelease(0.1))
    a = fj.simulate(eqx.tree_at(lambda s: s.friction, system, lugre), duration=0.3)
    b = fj.simulate(eqx.tree_at(lambda s: s.friction, system, greybox), duration=0.3)
    # Two programs: XLA may fuse (and so round) their arithmetic differently.
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-15)  # m
    # The hidden layer is not zero: the output layer's gradient is not.
    grads = eqx.filter_grad(lambda law: law.force(0.003, jnp.array([1e-6])))(greybox)
    assert np.any(np.asarray(grads.correction.layers[-1].weight) != 0)


def test_zero_correction_is_equinoxs_network_with_a_zero_output_layer():
    # Built in one compiled program: the same numbers as equinox's own
    # initialisation op by op, its output layer replaced by zeros.
    from frictionjax.friction.greybox import zero_correction

    built = zero_correction(width=5, depth=2, seed=3)
    reference = eqx.nn.MLP(
        2, "scalar", 5, 2, activation=jnp.tanh, key=jax.random.PRNGKey(3)
    )
    for mine, theirs in zip(built.layers[:-1], reference.layers[:-1], strict=True):
        np.testing.assert_array_equal(mine.weight, theirs.weight)
        np.testing.assert_array_equal(mine.bias, theirs.bias)
    assert not np.any(built.layers[-1].weight) and not np.any(built.layers[-1].bias)
    assert built.layers[-1].weight.shape == reference.layers[-1].weight.shape
    assert built(jnp.array([0.3, -0.2])) == 0.0


@pytest.mark.parametrize(
    "name", ["spline_lugre", "spline_lugre_asymmetric", "greybox_lugre"]
)
def test_registry_round_trips_every_entry(name):
    values = default_parameters(name)
    moved = {n: v * 1.1 + 0.01 * i for i, (n, v) in enumerate(values.items())}
    law = friction_from_values(name, moved)
    assert type(law) is FRICTION_MODELS[name]
    assert tuple(parameter_values(law)) == friction_parameters(name)
    assert parameter_values(law) == pytest.approx(moved, rel=1e-15)


# --- Positivity and monotonicity by construction (hypothesis) -------------------


knot_steps = st.lists(st.floats(1e-4, 0.05), min_size=2, max_size=9)
raw = st.floats(-30.0, 30.0)


@settings(max_examples=40, deadline=None)
@given(steps=knot_steps, data=st.data(), floor=st.floats(1e-3, 100.0))
def test_spline_curve_is_positive_and_monotone_for_any_parameters(steps, data, floor):
    knots = tuple(np.concatenate([[0.0], np.cumsum(steps)]).tolist())
    count = len(knots) - 1
    increments = np.asarray(data.draw(st.lists(raw, min_size=count, max_size=count)))
    negative = np.asarray(data.draw(st.lists(raw, min_size=count, max_size=count)))
    speeds = jnp.linspace(0.0, 1.2 * knots[-1], 997)
    laws = [
        fj.SplineLuGre(Fc=floor, increments=increments, knots=knots),
        fj.AsymmetricSplineLuGre(
            Fc_pos=floor,
            Fc_neg=floor,
            increments_pos=increments,
            increments_neg=negative,
            knots=knots,
        ),
    ]
    for law in laws:
        for sign in (1.0, -1.0):
            # v = -0.0 is on the v >= 0 branch: the negative side starts after.
            g = np.asarray(law.stribeck(sign * speeds))[(sign < 0) :]
            # Rounding in the cubic scales with the curve's largest value.
            tolerance = 1e-12 * np.max(g)
            assert np.all(np.isfinite(g)) and np.all(g >= floor - tolerance)
            rise = np.diff(g)  # g must not increase with |v|
            assert np.all(rise <= tolerance), f"rises by {np.max(rise):.3g} N"


def test_spline_curve_stays_on_its_floor_near_a_close_last_knot():
    # A 5 N step onto a 1 mN floor just before a close last knot: the cubic's
    # rounding is relative to 5 N, never a dip below the floor beyond it.
    law = fj.AsymmetricSplineLuGre(
        Fc_pos=1e-3,
        Fc_neg=1e-3,
        increments_pos=np.zeros(2),
        increments_neg=np.array([0.0, 5.0]),
        knots=(0.0, 0.015625, 0.016625),
    )
    g = np.asarray(law.stribeck(-jnp.linspace(1e-9, 0.02, 997)))
    assert np.min(g) >= 1e-3 - 1e-15 * np.max(g)
    assert np.max(np.diff(g)) <= 1e-15 * np.max(g)


def test_spline_slopes_are_scipys_pchip_slopes_with_zero_ends():
    knots = (0.0, 0.002, 0.003, 0.007, 0.012, 0.03)
    increments = np.array([0.3, -2.0, 1.0, -0.5, 0.1])
    law = fj.SplineLuGre(Fc=0.7, increments=increments, knots=knots)
    values = np.asarray(law.knot_values())
    slopes = PchipInterpolator(knots, values).derivative()(knots)
    slopes[0] = slopes[-1] = 0.0
    reference = CubicHermiteSpline(knots, values, slopes)
    speeds = np.linspace(0.0, knots[-1], 513)
    np.testing.assert_allclose(
        _curve(law, jnp.asarray(speeds)), reference(speeds), rtol=1e-13
    )


# --- Accuracy against SciPy Radau on the linkage --------------------------------

LINKAGE = {"m": 1.0, "inertia": 0.01234, "l1": 0.25, "l2": 0.06, "k": 6600.0}
X0, RELEASE_TIME, DURATION = -0.04, 0.1, 0.3
KNOTS = (0.0, 0.003, 0.008, 0.015, 0.03)
SPLINE_VALUES = np.array([1.6, 1.3, 1.25, 0.9, 0.8])  # N: a two-level dip


def _spline_np():
    """The spline law's curve, from SciPy (pchip interior slopes, zero ends)."""
    slopes = PchipInterpolator(KNOTS, SPLINE_VALUES).derivative()(KNOTS)
    slopes[0] = slopes[-1] = 0.0
    curve = CubicHermiteSpline(KNOTS, SPLINE_VALUES, slopes)
    return lambda v: float(curve(min(abs(v), KNOTS[-1])))


def _radau_x(force_and_rate, rtol=1e-10):
    """The linkage in its lever angle (tests/helpers.py) with a one-state law
    `(v, z) -> (dz/dt, Ff)`, by Radau split at the release's kink: x (m)."""
    p = LINKAGE
    F0 = p["k"] * abs(X0) * p["l2"] / p["l1"]

    def rhs(t, y):
        theta, omega, z = y
        v = p["l2"] * np.cos(theta) * omega
        dz, Ff = force_and_rate(v, z)
        F = release_force_np(t, F0, "linear", RELEASE_TIME)
        domega = linkage_angular_acceleration(
            theta, omega, F, Ff, p["m"], p["inertia"], p["l1"], p["l2"], p["k"]
        )
        return [omega, domega, dz]

    ts = np.linspace(0.0, DURATION, 301)
    atol = [1e-13 / p["l2"], 1e-13 / p["l2"], 1e-17]
    y = np.array([np.arcsin(X0 / p["l2"]), 0.0, 0.0])
    thetas = []
    for a, b in ((0.0, RELEASE_TIME), (RELEASE_TIME, DURATION)):
        mask = (ts >= a) & (ts < b) if b < DURATION else (ts >= a)
        sol = solve_ivp(
            rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol, t_eval=ts[mask]
        )
        assert sol.success, sol.message
        thetas.append(sol.y[0])
        y = solve_ivp(rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol).y[:, -1]
    return p["l2"] * np.sin(np.concatenate(thetas))


def _lugre_np(g, sigma0=1e5, sigma1=2 * 0.5 * np.sqrt(1e5), sigma2=0.04):
    def law(v, z):
        dz = v - sigma0 * abs(v) * z / g(v)
        return dz, sigma0 * z + sigma1 * dz + sigma2 * v

    return law


def _increments(values):
    drops = values[:-1] - values[1:]
    return drops + np.log(-np.expm1(-drops))  # softplus^-1, by hand


def _simulated_x(friction):
    system = fj.Linkage(friction=friction, forcing=fj.LinearRelease(RELEASE_TIME))
    traj = fj.simulate(
        system, duration=DURATION, dt=1e-3, solver=fj.default_solver(1e-8)
    )
    assert int(traj.result) == 0
    return np.asarray(traj.x)


def test_spline_law_on_the_linkage_matches_radau():
    law = fj.SplineLuGre(
        Fc=SPLINE_VALUES[-1], increments=_increments(SPLINE_VALUES), knots=KNOTS
    )
    x_ref = _radau_x(_lugre_np(_spline_np()))
    error = np.max(np.abs(_simulated_x(law) - x_ref))
    assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"
    assert np.ptp(x_ref) > 0.01


def test_greybox_law_on_the_linkage_matches_radau():
    key = jax.random.PRNGKey(3)
    network = eqx.nn.MLP(2, "scalar", 8, 1, activation=jnp.tanh, key=key)
    law = fj.GreyBoxLuGre(correction=network)
    (w1, b1), (w2, b2) = [
        (np.asarray(layer.weight), np.asarray(layer.bias)) for layer in network.layers
    ]
    stribeck = lambda v: 0.981 + (1.4715 - 0.981) * np.exp(-((v / 0.01) ** 2))  # noqa: E731
    lugre = _lugre_np(stribeck)

    def greybox(v, z):
        dz, Ff = lugre(v, z)
        hidden = np.tanh(w1 @ np.array([v / 0.01, z / (1.4715 / 1e5)]) + b1)
        correction = np.sum(w2.reshape(-1) * hidden) + np.sum(b2)
        return dz, Ff + 0.981 * float(correction)

    x_ref = _radau_x(greybox)
    error = np.max(np.abs(_simulated_x(law) - x_ref))
    assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"
    # The correction changes the motion well beyond that error.
    assert np.max(np.abs(_radau_x(lugre) - x_ref)) > 1e-4
