"""Both systems against independent SciPy Radau references, physics checks and
gradients through `simulate` (issue acceptance of the foundation)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    cached,
    drag_reference,
    linkage_angular_acceleration,
    linkage_lagrangian,
    linkage_reference,
)

import frictionjax as fj


def _linkage(release_time, model):
    friction = (
        fj.LuGre.from_damping_ratio(jnp.asarray(0.5))
        if model == "lugre"
        else fj.CoulombSigmoid()
    )
    return fj.Linkage(friction=friction, forcing=fj.LinearRelease(release_time))


CASES = [(0.1, "lugre"), (1.0, "lugre"), (0.1, "coulomb"), (1.0, "coulomb")]


@pytest.fixture(scope="module")
def linkage_references():
    return {
        (tr, model): cached(linkage_reference, release_time=tr, model=model)
        for tr, model in CASES
    }


@pytest.mark.parametrize("rtol, bound", [(1e-8, 1e-6), (1e-6, 2e-5)])
@pytest.mark.parametrize("release_time, model", CASES)
def test_linkage_matches_radau(linkage_references, release_time, model, rtol, bound):
    ts_ref, ys_ref = linkage_references[(release_time, model)]
    traj = fj.simulate(_linkage(release_time, model), solver=fj.default_solver(rtol))
    assert int(traj.result) == 0
    np.testing.assert_allclose(traj.ts, ts_ref, atol=1e-12)
    error = np.max(np.abs(np.asarray(traj.x) - ys_ref[:, 0]))
    assert error <= bound, f"max |x - Radau| = {error:.3e} m"
    # The release must move the mass well beyond the tolerance for this to mean
    # anything.
    assert np.ptp(ys_ref[:, 0]) > 0.01


@pytest.mark.parametrize("rtol, bound", [(1e-8, 1e-6), (1e-6, 2e-5)])
def test_drag_dahl_matches_radau(rtol, bound):
    ts_ref, ys_ref = cached(drag_reference, model="dahl")
    system = fj.DragSystem(friction=fj.Dahl())
    traj = fj.simulate(system, solver=fj.default_solver(rtol))
    assert int(traj.result) == 0
    assert traj.ts[-1] == 20.0
    error = np.max(np.abs(np.asarray(traj.x) - ys_ref[:, 0]))
    assert error <= bound, f"max |x - Radau| = {error:.3e} m"


def test_drag_coulomb_matches_radau():
    ts_ref, ys_ref = cached(drag_reference, model="coulomb")
    traj = fj.simulate(fj.DragSystem(), solver=fj.default_solver(1e-8))
    error = np.max(np.abs(np.asarray(traj.x) - ys_ref[:, 0]))
    assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"


def test_linkage_starts_in_equilibrium():
    system = fj.Linkage(forcing=fj.LinearRelease(1.0))
    y0 = system.initial_state()
    np.testing.assert_allclose(system.vector_field(0.0, y0), 0.0, atol=1e-12)
    assert float(system.hold_force) == pytest.approx(63.36)
    assert float(system.natural_frequency) == pytest.approx(38.6, abs=0.05)


def test_linkage_restoring_spring_and_natural_frequency():
    """Corrected sign (docs/corrections.md, correction 1): a frictionless
    linkage released instantly oscillates at sqrt(k/(m + I/l2^2)) with small
    amplitude and bounded energy."""
    system = fj.Linkage(
        friction=fj.Viscous(0.0),
        forcing=fj.LinearRelease(1e-4),
        x0=-1e-3,
    )
    traj = fj.simulate(system, duration=1.0, solver=fj.default_solver(1e-10))
    x = np.asarray(traj.x)
    assert np.max(np.abs(x)) <= 1e-3 * 1.01
    upward = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    period = np.mean(np.diff(upward)) * 1e-3
    np.testing.assert_allclose(2 * np.pi / period, system.natural_frequency, rtol=5e-3)


def test_coulomb_damped_oscillator_loses_4Fc_over_k_per_cycle():
    """A spring-mass with Coulomb friction (drag system with the wall at rest)
    loses 4*Fc/k of amplitude per cycle."""
    Fc, k = 0.981, 5.0
    system = fj.DragSystem(friction=fj.CoulombSigmoid(Fc=Fc), speed=0.0, x0=3.0)
    traj = fj.simulate(system, duration=12.0, solver=fj.default_solver(1e-9))
    x = np.asarray(traj.x)
    # Successive maxima (every full cycle, period 2*pi/sqrt(k/m)).
    peaks = [i for i in range(1, len(x) - 1) if x[i] > x[i - 1] and x[i] >= x[i + 1]]
    peak_values = x[peaks]
    assert len(peak_values) >= 3
    np.testing.assert_allclose(-np.diff(peak_values), 4 * Fc / k, rtol=2e-3)


def test_energy_does_not_grow_without_forcing():
    system = fj.Linkage(
        friction=fj.LuGre.from_damping_ratio(0.5),
        forcing=fj.LinearRelease(1e-3),
        x0=-0.02,
    )
    traj = fj.simulate(system, duration=2.0, solver=fj.default_solver(1e-8))
    x, v = np.asarray(traj.x), np.asarray(traj.v)
    l2, inertia = 0.06, 0.01234
    c = np.sqrt(l2**2 - x**2)
    # Pedal angular velocity is v*x/(l2*c)... kinetic energy of the lever: the
    # lever angle theta = asin(x/l2), so theta' = v/c and T = 1/2*I*(v/c)^2.
    kinetic = 0.5 * 1.0 * v**2 + 0.5 * inertia * (v / c) ** 2
    z = np.asarray(traj.z)
    energy = kinetic + 0.5 * 6600.0 * x**2 + 0.5 * 1e5 * z**2
    after = traj.ts > 1e-3
    e = energy[np.asarray(after)]
    assert np.all(np.diff(e) <= 1e-9 * e[0])


def test_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="x0"):
        fj.Linkage(x0=-0.07)
    with pytest.raises(ValueError, match="cable_arm"):
        fj.Linkage(cable_arm=-0.06)
    with pytest.raises(ValueError, match="mass"):
        fj.DragSystem(mass=0.0)
    with pytest.raises(ValueError, match="stiffness"):
        fj.DragSystem(stiffness=float("nan"))
    with pytest.raises(ValueError, match="release_time"):
        fj.LinearRelease(-1.0)
    with pytest.raises(ValueError, match="increasing"):
        fj.TabulatedForce([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])


def test_forcing_profiles_and_kinks():
    hold = 63.36
    linear = fj.LinearRelease(0.5)
    smooth = fj.SmoothRelease(0.5)
    expo = fj.ExponentialRelease(0.2)
    table = fj.TabulatedForce([0.0, 0.2, 0.5], [hold, 10.0, 0.0])
    for profile in (linear, smooth, table):
        assert float(profile(0.0, hold)) == pytest.approx(hold)
        assert float(profile(0.6, hold)) == pytest.approx(0.0)
    assert float(linear(0.25, hold)) == pytest.approx(hold / 2)
    assert float(smooth(0.25, hold)) == pytest.approx(hold / 2)
    assert float(expo(0.2, hold)) == pytest.approx(hold / np.e)
    assert float(table(0.1, hold)) == pytest.approx((hold + 10.0) / 2)
    np.testing.assert_allclose(linear.jump_ts(), [0.5])
    np.testing.assert_allclose(table.jump_ts(), [0.0, 0.2, 0.5])
    assert expo.jump_ts() is None
    slope = jax.grad(lambda t: smooth(t, hold))
    assert abs(float(slope(0.5 - 1e-9))) < 1e-5


PROFILE_CASES = {
    # profile: (the project's forcing, the reference's profile arguments)
    "smooth": (fj.SmoothRelease(0.3), dict(profile="smooth", release_time=0.3)),
    "tabulated": (
        fj.TabulatedForce([0.0, 0.1, 0.3], [63.36, 30.0, 0.0]),
        dict(
            profile="tabulated",
            release_time=0.3,
            table=((0.0, 0.1, 0.3), (63.36, 30.0, 0.0)),
        ),
    ),
    "exponential": (
        fj.ExponentialRelease(0.06),
        dict(profile="exponential", release_time=0.06),
    ),
}


@pytest.mark.parametrize("profile", list(PROFILE_CASES))
def test_other_profiles_match_radau(profile):
    """Smooth-step, tabulated and exponential releases against Radau (rtol
    1e-10) over 1 s at rtol 1e-6."""
    forcing, reference_args = PROFILE_CASES[profile]
    _, ys_ref = cached(linkage_reference, model="lugre", duration=1.0, **reference_args)
    traj = fj.simulate(
        fj.Linkage(forcing=forcing), duration=1.0, solver=fj.default_solver(1e-6)
    )
    assert int(traj.result) == 0
    # Over 1 s the errors measured are 1e-8 to 4e-8 m (smooth, tabulated,
    # exponential); the bound leaves a factor of ten.
    error = np.max(np.abs(np.asarray(traj.x) - ys_ref[:, 0]))
    assert error <= 5e-7, f"max |x - Radau| = {error:.3e} m"
    # The release moves the mass far beyond that bound.
    assert np.ptp(ys_ref[:, 0]) > 0.01


def test_reference_linkage_equation_follows_from_its_lagrangian():
    """The hand-derived lever equation of tests/helpers.py against the
    Euler-Lagrange equation of its Lagrangian, by central differences:
    d/dt(dL/domega) - dL/dtheta = Q, with Q the virtual work of the pedal force
    (along the cable at arm l1) and of the friction on the cable mass."""
    m, inertia, l1, l2, k = 1.0, 0.01234, 0.25, 0.06, 6600.0
    rng = np.random.default_rng(5)
    h = 1e-3

    def lagrangian(theta, omega):
        return linkage_lagrangian(theta, omega, m, inertia, l2, k)

    for theta, omega, F, Ff in zip(
        rng.uniform(-1.2, 1.2, 20),
        rng.uniform(-20.0, 20.0, 20),
        rng.uniform(0.0, 70.0, 20),
        rng.uniform(-2.0, 2.0, 20),
    ):
        d_theta = (lagrangian(theta + h, omega) - lagrangian(theta - h, omega)) / (
            2 * h
        )
        d_omega2 = (
            lagrangian(theta, omega + h)
            - 2 * lagrangian(theta, omega)
            + lagrangian(theta, omega - h)
        ) / h**2
        d_omega_theta = (
            lagrangian(theta + h, omega + h)
            - lagrangian(theta + h, omega - h)
            - lagrangian(theta - h, omega + h)
            + lagrangian(theta - h, omega - h)
        ) / (4 * h * h)

        # Points of application along the cable: pedal l1*sin, cable mass l2*sin.
        def along(arm):
            return (arm * np.sin(theta + h) - arm * np.sin(theta - h)) / (2 * h)

        generalized_force = -F * along(l1) - Ff * along(l2)
        acceleration = linkage_angular_acceleration(
            theta, omega, F, Ff, m, inertia, l1, l2, k
        )
        residual = (
            d_omega2 * acceleration
            + d_omega_theta * omega
            - d_theta
            - generalized_force
        )
        scale = abs(d_theta) + abs(generalized_force) + abs(d_omega_theta * omega)
        assert abs(residual) <= 1e-5 * scale, (theta, omega, residual, scale)


def test_failed_run_is_flagged_not_raised():
    solver = fj.SolverConfig(rtol=1e-8, atol=1e-10, max_steps=50)
    traj = fj.simulate(_linkage(0.1, "lugre"), solver=solver)
    assert int(traj.result) != 0
    assert not bool(traj.success)
    assert bool(jnp.all(jnp.isnan(traj.x)))


def test_trajectory_columns():
    traj = fj.simulate(
        _linkage(0.5, "lugre"), duration=1.0, solver=fj.default_solver(1e-6)
    )
    assert traj.ts.shape == (1001,) and traj.ys.shape == (1001, 3)
    assert float(traj.input_force[0]) == pytest.approx(63.36)
    assert float(traj.input_force[-1]) == 0.0
    friction = fj.LuGre.from_damping_ratio(0.5)
    expected = jax.vmap(friction.force)(traj.v, traj.ys[:, 2:])
    np.testing.assert_allclose(traj.friction_force, expected, rtol=1e-12)
    assert int(traj.steps) == int(traj.accepted_steps) + int(traj.rejected_steps)


PARAMS = ["sigma0", "sigma1", "Fs", "Vs"]
GRADIENT_RELEASE_TIME = 0.3
GRADIENT_SOLVER = fj.SolverConfig(rtol=1e-10, atol=1e-12, max_steps=20_000)
# The default adjoint with its default checkpoints (the reverse pass
# recomputes steps; `SolverConfig.step_mantissa_bits` makes it take the same).
REVERSE_ADJOINT = diffrax.RecursiveCheckpointAdjoint()


def _positions(log_params, adjoint=diffrax.RecursiveCheckpointAdjoint()):
    values = jnp.exp(log_params)
    friction = fj.LuGre(sigma0=values[0], sigma1=values[1], Fs=values[2], Vs=values[3])
    forcing = fj.LinearRelease(jnp.asarray(GRADIENT_RELEASE_TIME))
    system = fj.Linkage(friction=friction, forcing=forcing)
    traj = fj.simulate(system, duration=1.0, solver=GRADIENT_SOLVER, adjoint=adjoint)
    return traj.x


@pytest.fixture(scope="module")
def gradient_problem():
    """Data from the Table 26.2 LuGre; the loss evaluated away from it."""
    truth = fj.LuGre.from_damping_ratio(0.5)
    base = np.log([float(getattr(truth, p)) for p in PARAMS])
    data = _positions(jnp.asarray(base))
    start = base + np.array([0.2, -0.3, 0.1, 0.2])
    positions = jax.jit(_positions)
    # Central differences of every sample, step 1e-3 in log space (the solution
    # is smooth in the parameters at this scale; checked against 1e-4 and 1e-2).
    h = 1e-3
    sensitivities = []
    for i in range(len(PARAMS)):
        step = np.zeros(len(PARAMS))
        step[i] = h
        up = positions(jnp.asarray(start + step))
        down = positions(jnp.asarray(start - step))
        sensitivities.append((np.asarray(up) - np.asarray(down)) / (2 * h))
    return start, data, np.stack(sensitivities, axis=1)


def _loss(log_params, data, adjoint=diffrax.RecursiveCheckpointAdjoint()):
    return jnp.sum((_positions(log_params, adjoint) - data) ** 2) / 1e-12


def test_forward_mode_sensitivities_match_finite_differences(gradient_problem):
    start, _, fd = gradient_problem
    jac = jax.jit(jax.jacfwd(lambda p: _positions(p, diffrax.ForwardMode())))(
        jnp.asarray(start)
    )
    scale = np.max(np.abs(fd), axis=0)
    np.testing.assert_array_less(
        np.max(np.abs(np.asarray(jac) - fd), axis=0), 1e-4 * scale
    )


def test_reverse_mode_gradient_matches_finite_differences(gradient_problem):
    start, data, fd = gradient_problem
    residual = np.asarray(_positions(jnp.asarray(start))) - np.asarray(data)
    fd_grad = 2 * residual @ fd / 1e-12
    grad = jax.jit(jax.grad(lambda p: _loss(p, data, REVERSE_ADJOINT)))(
        jnp.asarray(start)
    )
    np.testing.assert_allclose(np.asarray(grad), fd_grad, rtol=1e-4)
    assert np.all(np.abs(fd_grad) > 0)
