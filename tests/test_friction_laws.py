"""The elasto-plastic and generalized Maxwell-slip laws and the generalized
Stribeck curve against their papers' properties and independent references
(docs/friction.md)."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import Parallel, linkage_angular_acceleration, release_force_np
from jaxtyping import Array, Float
from scipy.integrate import solve_ivp

import frictionjax as fj
from frictionjax import parameter

FC = 0.981
FS = 1.5 * FC


# --- A mass shaken by a force below breakaway ---------------------------------


class ShakenMass(fj.AbstractSystem):
    """A free mass pushed by `F(t) = bias + amplitude*sin(2*pi*frequency*t)`
    against friction: `m*dv/dt = F(t) - Ff`."""

    friction: fj.AbstractFriction
    mass: float | Float[Array, ""] = parameter(1.0)
    amplitude: float | Float[Array, ""] = parameter(0.5 * FS)
    bias: float | Float[Array, ""] = parameter(0.0)
    frequency: float | Float[Array, ""] = parameter(10.0)

    def input_force(self, t, x=None):
        del x
        return self.bias + self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t)

    def acceleration(self, t, x, v, friction_force):
        return (self.input_force(t) - friction_force) / self.mass

    def initial_position(self):
        return jnp.asarray(0.0)

    @property
    def default_duration(self) -> float:
        return 10.0

    @property
    def position_scale(self) -> float:
        return 1e-5


PERIODS = 100


def _period_means(friction, bias):
    """Mean position (m) over each of 100 periods of a 10 Hz force of
    amplitude 0.5 Fs about `bias` (N); and the largest |x| (m)."""
    system = ShakenMass(friction=friction, bias=jnp.asarray(bias))
    traj = fj.simulate(system, duration=PERIODS / 10.0, dt=1e-3)
    assert int(traj.result) == 0
    x = np.asarray(traj.x)
    return x[:-1].reshape(PERIODS, -1).mean(axis=1), np.max(np.abs(x))


def _drift_rate(means):
    """Least-squares slope of the period means over the last 90 periods, m/s."""
    t = np.arange(PERIODS)[10:] / 10.0
    return np.polyfit(t, means[10:], 1)[0]


@pytest.fixture(scope="module")
def shaken():
    """Period means under zero mean and under a bias of 0.1 Fs (peak force
    0.6 Fs), for LuGre and the elasto-plastic law (z_ba = 0.7 z_ss)."""
    return {
        (name, bias): _period_means(law, bias)
        for name, law in (("lugre", fj.LuGre()), ("elastoplastic", fj.ElastoPlastic()))
        for bias in (0.0, 0.1 * FS)
    }


def test_elastoplastic_does_not_drift_where_lugre_does(shaken):
    """Dupont et al. 2002, section II: under a force that oscillates below
    breakaway about a nonzero mean, LuGre creeps at a steady rate; the
    elasto-plastic law is a spring there and stays put. (About a zero mean
    neither drifts: by symmetry LuGre's creep cancels over a period; it only
    keeps the offset of the first quarter period.)"""
    lugre, _ = shaken[("lugre", 0.1 * FS)]
    elastic, elastic_peak = shaken[("elastoplastic", 0.1 * FS)]
    lugre_rate, elastic_rate = _drift_rate(lugre), _drift_rate(elastic)
    # LuGre creeps ~47 um/s, steadily: the last 50 periods as fast as the 40
    # before them.
    assert lugre_rate > 1e-5
    assert lugre[99] - lugre[50] == pytest.approx(
        (lugre[50] - lugre[10]) * 49 / 40, rel=0.05
    )
    assert abs(elastic_rate) < 1e-8
    # Bounded by the bristle spring: mean at bias/sigma0, within 10 um always.
    assert elastic[-1] == pytest.approx(0.1 * FS / 1e5, rel=1e-6)
    assert elastic_peak < 1e-5
    for name in ("lugre", "elastoplastic"):
        means, peak = shaken[(name, 0.0)]
        assert abs(_drift_rate(means)) < 1e-8 and peak < 2e-5


# --- State-only integration at a prescribed velocity --------------------------


@eqx.filter_jit
def _integrate_state(model, amplitudes, duration, z0):
    """z(t) at v(t) = a0 + a1*sin(6*pi*t) + a2*sin(34*pi*t), vmapped over rows
    of `amplitudes` and `z0`, at 201 times over `duration` s."""

    def one(a, z_init):
        def velocity(t):
            return (
                a[0] + a[1] * jnp.sin(6 * jnp.pi * t) + a[2] * jnp.sin(34 * jnp.pi * t)
            )

        term = diffrax.ODETerm(lambda t, z, args: model.state_rhs(velocity(t), z))
        sol = diffrax.diffeqsolve(
            term,
            fj.SolverConfig().solver,
            t0=0.0,
            t1=duration,
            dt0=1e-6,
            y0=z_init,
            saveat=diffrax.SaveAt(ts=jnp.linspace(0.0, duration, 201)),
            stepsize_controller=diffrax.PIDController(
                rtol=1e-10, atol=1e-6 * model.state_scale()
            ),
            max_steps=100_000,
        )
        return sol.ys

    return jax.vmap(one)(amplitudes, z0)


STEADY_VELOCITIES = np.array([-0.5, -0.02, -0.003, 0.003, 0.01, 0.3])


def _new_laws():
    return {
        "elastoplastic": fj.ElastoPlastic(delta=1.5),
        "gms": fj.GMS(delta=1.5),
    }


def _bounds(law):
    """The bristle bound of each state, m."""
    level = max(float(law.Fs), float(law.Fc))
    if isinstance(law, fj.GMS):
        return np.asarray(law.alpha) * level / np.asarray(law.k)
    return np.array([level / float(law.sigma0)])


@pytest.fixture(scope="module")
def relaxed():
    """Each law's state after 1 s at constant velocities, and over 1 s of an
    oscillating velocity started on, inside and at minus its bristle bound."""
    out = {}
    for name, law in _new_laws().items():
        bound = _bounds(law)
        n = len(STEADY_VELOCITIES)
        rows = np.zeros((n + 3, 3))
        rows[:n, 0] = STEADY_VELOCITIES
        rows[n:] = [0.0, 0.2, 0.05]
        z0 = np.zeros((n + 3, law.state_size))
        z0[n:] = [bound, 0.5 * bound, -bound]
        out[name] = (
            law,
            _integrate_state(law, jnp.asarray(rows), 1.0, jnp.asarray(z0)),
        )
    return out


@pytest.mark.parametrize("name", ["elastoplastic", "gms"])
def test_steady_state_is_the_static_curve(relaxed, name):
    """At constant v each law reaches the generalized Stribeck map
    `g(v)*sign(v) + sigma2*v` (GMS: its fractions sum to 1)."""
    law, zs = relaxed[name]
    vs = STEADY_VELOCITIES
    g = FC + (FS - FC) * np.exp(-(np.abs(vs / 0.01) ** 1.5))
    final = zs[: len(vs), -1]
    Ff = jax.vmap(law.force)(jnp.asarray(vs), final)
    np.testing.assert_allclose(Ff, g * np.sign(vs) + 0.04 * vs, rtol=1e-7)
    np.testing.assert_allclose(Ff, law.steady_state_force(jnp.asarray(vs)), rtol=1e-7)
    if name == "gms":
        # each element at its share of the curve
        expected = np.outer(g * np.sign(vs), np.asarray(law.alpha)) / np.asarray(law.k)
    else:
        expected = (g * np.sign(vs) / 1e5)[:, None]
    np.testing.assert_allclose(final, expected, rtol=1e-7)


@pytest.mark.parametrize("name", ["elastoplastic", "gms"])
def test_bristle_bound_holds_under_oscillating_velocity(relaxed, name):
    law, zs = relaxed[name]
    bound = _bounds(law)
    swept = np.asarray(zs[len(STEADY_VELOCITIES) :])
    assert np.all(np.abs(swept) <= bound * (1 + 1e-9))
    # the velocity reverses: each state sweeps across most of its band
    assert np.all(swept.min(axis=(0, 1)) < -0.5 * bound)
    assert np.all(swept.max(axis=(0, 1)) > 0.5 * bound)


def test_elastoplastic_is_a_spring_below_breakaway_and_lugre_at_slip():
    law = fj.ElastoPlastic()
    lugre = fj.LuGre()
    for v in (-0.002, 1e-4, 0.5):
        g = float(law.stribeck(jnp.asarray(v)))
        z_ss = g / 1e5
        for fraction in (0.0, 0.3, 0.69):
            z = jnp.asarray([np.sign(v) * fraction * z_ss])
            assert float(law.state_rhs(jnp.asarray(v), z)[0]) == v
            assert float(law.state_rhs(jnp.asarray(v), -z)[0]) == v
        for z in (g / 1e5 * np.sign(v), 1.2 * g / 1e5 * np.sign(v)):
            z = jnp.asarray([z])
            assert float(law.state_rhs(jnp.asarray(v), z)[0]) == pytest.approx(
                float(lugre.state_rhs(jnp.asarray(v), z)[0]), abs=1e-15
            )


# --- GMS presliding hysteresis -------------------------------------------------

#: Reversal points of the displacement (m): a large loop traced twice, a
#: smaller loop inside it traced twice, then on up to the large loop's top.
A1, A2 = 20e-6, 8e-6
REVERSALS = np.array([0.0, A1, -A1, A1, -A1, A2, -A2, A2, -A2, A2, A1])
SAMPLES = 101  # per segment


def _displacement_velocity(t, reversals):
    """Velocity (m/s) of a displacement moving between successive reversal
    points along half cosines, one per second (smooth, zero speed at each)."""
    start = jnp.clip(jnp.floor(t), 0.0, reversals.size - 2.0)
    index = start.astype(int)
    step = reversals[index + 1] - reversals[index]
    return 0.5 * jnp.pi * step * jnp.sin(jnp.pi * (t - start))


@eqx.filter_jit
def _presliding(law, reversals):
    segments = reversals.size - 1
    ts = jnp.linspace(0.0, segments, segments * (SAMPLES - 1) + 1)
    term = diffrax.ODETerm(
        lambda t, z, args: law.state_rhs(_displacement_velocity(t, reversals), z)
    )
    sol = diffrax.diffeqsolve(
        term,
        fj.SolverConfig().solver,
        t0=0.0,
        t1=float(segments),
        dt0=1e-4,
        y0=law.initial_state(),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(
            rtol=1e-10,
            atol=1e-8 * law.state_scale(),
            jump_ts=jnp.arange(1.0, segments),
        ),
        max_steps=100_000,
    )
    velocity = jax.vmap(lambda t: _displacement_velocity(t, reversals))(ts)
    return jax.vmap(law.force)(velocity, sol.ys)


def test_gms_presliding_loops_close_nest_and_wipe_out():
    """Maxwell-slip hysteresis (Al-Bender et al. 2005, section III): under a
    displacement cycling between shrinking bounds each loop closes, the inner
    loop lies inside the outer one, and once the motion leaves the inner loop
    past its top the force continues on the outer branch as if the inner loop
    had not been (wiping out)."""
    # no damping: the loops of the elements' spring forces, rate independent
    law = fj.GMS(sigma1=0.0, sigma2=0.0)
    force = np.asarray(_presliding(law, jnp.asarray(REVERSALS)))
    segments = force[:-1].reshape(-1, SAMPLES - 1)
    segments = np.concatenate([segments, np.r_[segments[1:, 0], force[-1]][:, None]], 1)
    at = segments[:, -1]  # force at each segment's end: REVERSALS[1:]
    scale = float(law.Fs)
    # Elements 1 and 2 slip at A1 (slip deflections 4.9 and 14.7 um), so the
    # loops are wide, not a line.
    assert at[0] - at[1] > 0.2 * scale
    # Each loop closes once traced: the second visit of -A1, and the third of
    # +-A2, repeat the one before. (The virgin curve's end, at[0], is below
    # at[2]: the smooth slip approaches its level over a few slip
    # deflections, where the paper's element is there at once.)
    assert at[3] == pytest.approx(at[1], abs=1e-5 * scale)
    assert at[8] == pytest.approx(at[6], abs=1e-6 * scale)
    assert at[7] == pytest.approx(at[5], abs=1e-6 * scale)
    # The inner loop lies inside the outer one: its reversal forces ...
    assert at[3] < at[5] < at[6] < at[2]
    # ... and its branches between the outer branches.
    shape = 0.5 * (1 - np.cos(np.pi * np.linspace(0, 1, SAMPLES)))
    x_outer_up, outer_up = -A1 + 2 * A1 * shape, segments[2]  # -A1 -> +A1
    x_outer_down, outer_down = A1 - 2 * A1 * shape, segments[3]  # +A1 -> -A1
    x_inner_down, inner_down = A2 - 2 * A2 * shape, segments[7]  # A2 -> -A2
    x_inner_up, inner_up = -A2 + 2 * A2 * shape, segments[8]  # -A2 -> A2
    below = np.interp(x_inner_down, x_outer_down[::-1], outer_down[::-1])
    above = np.interp(x_inner_up, x_outer_up, outer_up)
    assert np.all(inner_down > below) and np.all(inner_up < above)
    # Wiping out: from +A2 on up to +A1 the force is the outer ascending
    # branch's, as if the inner loop had not been.
    x_on = A2 + (A1 - A2) * shape
    np.testing.assert_allclose(
        segments[9], np.interp(x_on, x_outer_up, outer_up), atol=2e-3 * scale
    )


# --- The linkage against SciPy Radau -------------------------------------------

LINKAGE = {"m": 1.0, "inertia": 0.01234, "l1": 0.25, "l2": 0.06, "k": 6600.0}
X0, RELEASE_TIME, DURATION = -0.04, 0.1, 0.3
SIGMA0, SIGMA1, SIGMA2, VS, DELTA = 1e5, 2 * 0.5 * np.sqrt(1e5), 0.04, 0.01, 1.5


def _stribeck_np(v):
    return FC + (FS - FC) * np.exp(-(abs(v / VS) ** DELTA))


def _elastoplastic_np(v, z, z_ba_ratio=0.7):
    """Dupont et al. 2002, eq. 9-11, with z_ba = z_ba_ratio*z_ss(v): dz/dt, Ff."""
    (z,) = z
    z_ss = _stribeck_np(v) / SIGMA0
    z_ba = z_ba_ratio * z_ss
    if np.sign(v) != np.sign(z) or abs(z) <= z_ba:
        alpha = 0.0
    elif abs(z) < z_ss:
        alpha = 0.5 * np.sin(np.pi * (abs(z) - (z_ss + z_ba) / 2) / (z_ss - z_ba)) + 0.5
    else:
        alpha = 1.0
    dz = v * (1.0 - alpha * z / (np.sign(v) * z_ss)) if alpha else v
    return [dz], SIGMA0 * z + SIGMA1 * dz + SIGMA2 * v


GMS_K = np.array([6e4, 3e4, 1e4])
GMS_ALPHA = np.array([0.2, 0.3, 0.5])


def _gms_np(v, z, stick_ratio=0.95):
    """Maxwell-slip elements (Al-Bender et al. 2005), each a spring k_i until
    its force nears alpha_i*g(v), switched smoothly (docs/friction.md)."""
    g = _stribeck_np(v)
    dz = []
    for k, alpha, zi in zip(GMS_K, GMS_ALPHA, z):
        level = alpha * g  # the element's slip force, N
        load = k * abs(zi)
        if np.sign(v) != np.sign(zi) or load <= stick_ratio * level:
            w = 0.0
        elif load < level:
            middle = 0.5 * (1 + stick_ratio) * level
            w = 0.5 * np.sin(np.pi * (load - middle) / ((1 - stick_ratio) * level))
            w += 0.5
        else:
            w = 1.0
        dz.append(v * (1.0 - w * load / level))
    dz = np.asarray(dz)
    Ff = np.sum(GMS_K * z) + SIGMA1 / np.sum(GMS_K) * np.sum(GMS_K * dz) + SIGMA2 * v
    return list(dz), Ff


REFERENCE_LAWS = {
    "elastoplastic": (
        _elastoplastic_np,
        1,
        lambda: fj.ElastoPlastic(delta=DELTA),
    ),
    "gms": (_gms_np, 3, lambda: fj.GMS(delta=DELTA)),
}


def _linkage_radau(friction_np, state_size, dt=1e-3, rtol=1e-10):
    """The linkage in its lever angle (tests/helpers.py) with `friction_np`,
    by Radau in two pieces split at the release's kink: (ts, x)."""
    p = LINKAGE
    F0 = p["k"] * abs(X0) * p["l2"] / p["l1"]

    def rhs(t, y):
        theta, omega, z = y[0], y[1], y[2:]
        v = p["l2"] * np.cos(theta) * omega
        dz, Ff = friction_np(v, z)
        F = release_force_np(t, F0, "linear", RELEASE_TIME)
        domega = linkage_angular_acceleration(
            theta, omega, F, Ff, p["m"], p["inertia"], p["l1"], p["l2"], p["k"]
        )
        return [omega, domega, *dz]

    ts = np.linspace(0.0, DURATION, int(round(DURATION / dt)) + 1)
    atol = np.r_[1e-13 / p["l2"], 1e-13 / p["l2"], np.full(state_size, 1e-17)]
    y = np.r_[np.arcsin(X0 / p["l2"]), 0.0, np.zeros(state_size)]
    thetas = []
    for a, b in ((0.0, RELEASE_TIME), (RELEASE_TIME, DURATION)):
        mask = (ts >= a) & (ts < b) if b < DURATION else (ts >= a)
        sol = solve_ivp(
            rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol, t_eval=ts[mask]
        )
        assert sol.success, sol.message
        thetas.append(sol.y[0])
        y = solve_ivp(rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol).y[:, -1]
    return ts, p["l2"] * np.sin(np.concatenate(thetas))


@pytest.mark.parametrize("name", ["elastoplastic", "gms"])
def test_linkage_matches_radau(name):
    friction_np, state_size, make = REFERENCE_LAWS[name]
    ts, x_ref = _linkage_radau(friction_np, state_size)
    system = fj.Linkage(friction=make(), forcing=fj.LinearRelease(RELEASE_TIME), x0=X0)
    traj = fj.simulate(
        system, duration=DURATION, dt=1e-3, solver=fj.default_solver(1e-8)
    )
    assert int(traj.result) == 0
    np.testing.assert_allclose(traj.ts, ts, atol=1e-12)
    error = np.max(np.abs(np.asarray(traj.x) - x_ref))
    assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"
    assert np.ptp(x_ref) > 0.01  # the release moves the mass


# --- The generalized Stribeck curve ----------------------------------------------


def test_generalized_curve_with_delta_two_is_the_gaussian_curve():
    v = jnp.linspace(-0.05, 0.05, 1001)
    gaussian = FC + (FS - FC) * jnp.exp(-jnp.square(v / 0.01))
    np.testing.assert_allclose(fj.stribeck_curve(v, FC, FS, 0.01), gaussian, rtol=1e-15)
    for law in (fj.LuGre(), fj.ElastoPlastic(), fj.GMS()):
        np.testing.assert_allclose(law.stribeck(v), gaussian, rtol=1e-15)
    static = jax.vmap(lambda vi: fj.Stribeck().force(vi, jnp.zeros(0)))(v)
    np.testing.assert_allclose(static, gaussian * jnp.sign(v) + 0.04 * v, rtol=1e-15)


@pytest.mark.parametrize("delta", [0.5, 1.0, 2.0, 3.0])
def test_curve_derivatives_are_finite_at_zero_velocity(delta):
    def g(v, delta):
        return fj.stribeck_curve(v, FC, FS, 0.01, delta)

    d_delta = jax.grad(g, argnums=1)(jnp.asarray(0.0), jnp.asarray(delta))
    assert d_delta == 0.0  # |x|^delta*log|x| -> 0
    assert np.isfinite(jax.grad(g)(jnp.asarray(0.0), jnp.asarray(delta)))
    assert np.isfinite(jax.hessian(g, argnums=1)(jnp.asarray(0.0), jnp.asarray(delta)))
    # and equal to -(Fs - Fc)*exp(-x^delta)*x^delta*log(x) away from it
    x = 0.3
    expected = -(FS - FC) * np.exp(-(x**delta)) * x**delta * np.log(x)
    assert float(
        jax.grad(g, argnums=1)(jnp.asarray(0.003), jnp.asarray(delta))
    ) == pytest.approx(expected, rel=1e-12)
    for law in (fj.LuGre(delta=delta), fj.ElastoPlastic(delta=delta)):
        rhs = jax.jacfwd(lambda m: m.state_rhs(jnp.asarray(0.0), jnp.asarray([1e-6])))(
            law
        )
        assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(rhs))


# --- Gradients through the solver ----------------------------------------------


def _loss(log_scales, friction, reference, adjoint):
    params, static = eqx.partition(friction, eqx.is_inexact_array)
    params = jax.tree.map(lambda p, s: p * jnp.exp(s), params, log_scales)
    system = fj.Linkage(
        friction=eqx.combine(params, static), forcing=fj.LinearRelease(RELEASE_TIME)
    )
    traj = fj.simulate(system, duration=0.3, dt=0.01, adjoint=adjoint)
    return jnp.sum(jnp.square(traj.x - reference)) / 1e-12


@pytest.mark.slow
def test_reverse_mode_equals_forward_mode():
    """Both new laws side by side on the linkage (0.3 s, through the release
    and the first swing), every parameter 5 % off the truth."""
    friction = Parallel(
        laws=(
            fj.ElastoPlastic(Fc=0.5, Fs=0.75, delta=1.5),
            fj.GMS(Fc=0.5, Fs=0.75, delta=1.5),
        )
    )
    system = fj.Linkage(friction=friction, forcing=fj.LinearRelease(RELEASE_TIME))
    reference = fj.simulate(system, duration=0.3, dt=0.01).x
    params, _ = eqx.partition(friction, eqx.is_inexact_array)
    start = jax.tree.map(lambda p: jnp.full_like(p, 0.05), params)
    reverse = eqx.filter_jit(jax.grad(_loss))(
        start, friction, reference, diffrax.RecursiveCheckpointAdjoint()
    )
    forward = eqx.filter_jit(jax.jacfwd(_loss))(
        start, friction, reference, diffrax.ForwardMode()
    )
    reverse = np.concatenate([np.ravel(leaf) for leaf in jax.tree.leaves(reverse)])
    forward = np.concatenate([np.ravel(leaf) for leaf in jax.tree.leaves(forward)])
    assert reverse.shape == (8 + 13,)  # elasto-plastic 8, GMS 3 + 3 + 7
    assert np.all(np.isfinite(reverse)) and np.all(np.isfinite(forward))
    level = 1e-9 * np.max(np.abs(forward))
    error = np.abs(reverse - forward) / np.maximum(np.abs(forward), level)
    assert np.max(error) < 1e-8, f"worst relative difference {np.max(error):.3g}"
