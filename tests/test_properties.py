"""Property tests over wide parameter ranges: every run either returns finite
states that keep the LuGre bristle bound and the linkage's energy balance, or
is flagged as failed. None hangs: `max_steps` bounds every solve."""

import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import frictionjax as fj

SOLVER = fj.SolverConfig(rtol=1e-6, atol=1e-9, max_steps=20_000)
PROPERTY_SETTINGS = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
DT = 2e-4
DURATION = 1.5


def _log_uniform(low, high):
    return st.floats(np.log10(low), np.log10(high)).map(lambda e: float(10**e))


def _lugre(sigma0, Vs, zeta, mass=1.0):
    return fj.LuGre(
        sigma0=jnp.asarray(sigma0),
        sigma1=jnp.asarray(2 * zeta * np.sqrt(sigma0 * mass)),
        Vs=jnp.asarray(Vs),
    )


def _check_bristle_bound(traj, friction):
    bound = float(friction.Fs) / float(friction.sigma0)
    # The exact solution never leaves the band; the numerical one may overshoot
    # it by its local error, a few rtol of z plus the absolute tolerance on z.
    slack = 10 * SOLVER.rtol * bound + SOLVER.atol * bound / 0.04
    assert np.max(np.abs(np.asarray(traj.z))) <= bound * (1 + 1e-6) + slack


def _linkage_energy_residual(traj, system):
    """|E(t) - E(0) + work of friction and pedal| relative to E(0).

    With T = m v^2/2 + I (v/c)^2/2 and c = sqrt(l2^2 - x^2), eq. 26.11 gives
    d(T + k x^2/2)/dt = -v*(F*l1/l2 + Ff) exactly.
    """
    x, v = np.asarray(traj.x), np.asarray(traj.v)
    l2, inertia = float(system.cable_arm), float(system.inertia)
    c = np.sqrt(l2**2 - x**2)
    energy = (
        0.5 * float(system.mass) * v**2
        + 0.5 * inertia * (v / c) ** 2
        + 0.5 * float(system.stiffness) * x**2
    )
    power = -v * (
        np.asarray(traj.input_force) * float(system.pedal_arm) / l2
        + np.asarray(traj.friction_force)
    )
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * DT)])
    return np.max(np.abs(energy - energy[0] - work)) / energy[0]


@PROPERTY_SETTINGS
@given(
    sigma0=_log_uniform(1e3, 1e7),
    Vs=_log_uniform(1e-4, 1.0),
    zeta=st.floats(0.05, 2.0),
    release_time=_log_uniform(0.01, 5.0),
)
def test_linkage_lugre_is_finite_bounded_and_balanced_or_flagged(
    sigma0, Vs, zeta, release_time
):
    friction = _lugre(sigma0, Vs, zeta)
    system = fj.Linkage(
        friction=friction, forcing=fj.LinearRelease(jnp.asarray(release_time))
    )
    traj = fj.simulate(system, duration=DURATION, dt=DT, solver=SOLVER)
    assert int(traj.steps) <= SOLVER.max_steps
    if not bool(traj.success):
        # Flagged: every sample is NaN, so nothing can pass for a result.
        assert np.all(np.isnan(np.asarray(traj.x)))
        return
    assert np.all(np.isfinite(np.asarray(traj.ys)))
    assert np.max(np.abs(np.asarray(traj.x))) < float(system.cable_arm)
    _check_bristle_bound(traj, friction)
    # Trapezoid quadrature on the sample grid limits how well the balance closes
    # where the bristle force rings faster than the grid; 2% of E(0) is far
    # below any sign or factor error in the equation of motion.
    assert _linkage_energy_residual(traj, system) < 2e-2


@PROPERTY_SETTINGS
@given(
    sigma0=_log_uniform(1e3, 1e7),
    Vs=_log_uniform(1e-4, 1.0),
    zeta=st.floats(0.05, 2.0),
    speed=_log_uniform(1e-4, 1.0),
)
def test_drag_lugre_is_finite_and_bounded_or_flagged(sigma0, Vs, zeta, speed):
    friction = _lugre(sigma0, Vs, zeta)
    system = fj.DragSystem(friction=friction, speed=jnp.asarray(speed))
    traj = fj.simulate(system, duration=DURATION, dt=DT, solver=SOLVER)
    assert int(traj.steps) <= SOLVER.max_steps
    if not bool(traj.success):
        assert np.all(np.isnan(np.asarray(traj.x)))
        return
    assert np.all(np.isfinite(np.asarray(traj.ys)))
    _check_bristle_bound(traj, friction)
    # The spring can never pull the mass ahead of the wall by more than the
    # force it takes to overcome friction would allow: x <= u*t + Fs/k.
    wall = speed * np.asarray(traj.ts)
    assert np.all(np.asarray(traj.x) <= wall + float(friction.Fs) / 5.0 + 1e-9)
