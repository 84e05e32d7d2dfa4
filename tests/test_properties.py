"""Property tests over wide parameter ranges: every run finishes with finite
states that keep the LuGre bristle bound, the linkage's energy balance and the
drag system's momentum balance; successes and failures are counted, and no
example is expected to fail. None hangs: `max_steps` bounds every solve."""

from collections import Counter

import jax.numpy as jnp
import numpy as np
from helpers import linkage_energy_residual, lugre_force_np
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


def _drag_momentum_residual(traj, system):
    """max |m*(v(t) - v(0)) - integral of (k*(u*t - x) - Ff)| relative to the
    impulse Fs*t_end that friction alone could deliver; Ff from the sampled
    v and z by the LuGre law (docs/friction.md), integrated by trapezoids."""
    f = system.friction
    ts, x, v = np.asarray(traj.ts), np.asarray(traj.x), np.asarray(traj.v)
    friction = lugre_force_np(
        v,
        np.asarray(traj.z),
        *(
            float(getattr(f, n))
            for n in ("sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs")
        ),
    )
    net = float(system.stiffness) * (float(system.speed) * ts - x) - friction
    impulse = np.concatenate([[0.0], np.cumsum(0.5 * (net[1:] + net[:-1]) * DT)])
    momentum = float(system.mass) * (v - v[0])
    return np.max(np.abs(momentum - impulse)) / (float(f.Fs) * ts[-1])


def _tally(outcomes):
    return ", ".join(f"{n} {name}" for name, n in sorted(outcomes.items()))


def _simulate_counted(system, outcomes: Counter):
    """Simulate within the step budget and count the outcome; the trajectory
    of a run that succeeded (finite states), or `None` for one flagged as
    failed (every sample NaN, so nothing can pass for a result)."""
    traj = fj.simulate(system, duration=DURATION, dt=DT, solver=SOLVER)
    assert int(traj.steps) <= SOLVER.max_steps
    if not bool(traj.success):
        assert np.all(np.isnan(np.asarray(traj.x)))
        outcomes["failed"] += 1
        return None
    outcomes["succeeded"] += 1
    assert np.all(np.isfinite(np.asarray(traj.ys)))
    return traj


def test_linkage_lugre_is_finite_bounded_and_balanced():
    """Every example finishes within the step budget and keeps the bristle
    bound and the energy balance. None is expected to fail: the hardest takes
    about 2 600 of the 20 000 steps; a run flagged as failed is counted and
    fails the test."""
    outcomes = Counter()

    @PROPERTY_SETTINGS
    @given(
        sigma0=_log_uniform(1e3, 1e7),
        Vs=_log_uniform(1e-4, 1.0),
        zeta=st.floats(0.05, 2.0),
        release_time=_log_uniform(0.01, 5.0),
    )
    def example(sigma0, Vs, zeta, release_time):
        friction = _lugre(sigma0, Vs, zeta)
        system = fj.Linkage(
            friction=friction, forcing=fj.LinearRelease(jnp.asarray(release_time))
        )
        traj = _simulate_counted(system, outcomes)
        if traj is None:
            return
        assert np.max(np.abs(np.asarray(traj.x))) < float(system.cable_arm)
        _check_bristle_bound(traj, friction)
        # Trapezoid quadrature on the sample grid limits how well the balance
        # closes where the bristle force rings faster than the grid; 2% of E(0)
        # is far below any sign or factor error in the equation of motion.
        assert linkage_energy_residual(traj, system, DT) < 2e-2

    example()
    assert outcomes["succeeded"] == PROPERTY_SETTINGS.max_examples, _tally(outcomes)
    assert outcomes["failed"] == 0, _tally(outcomes)


def test_drag_lugre_is_finite_bounded_and_keeps_its_momentum_balance():
    """Every example finishes within the step budget, keeps the bristle bound
    and Newton's law for the mass: m*dv/dt = k*(u*t - x) - Ff, integrated over
    the samples. None is expected to fail (the hardest takes about 100 of the
    20 000 steps); a run flagged as failed is counted and fails the test."""
    outcomes = Counter()

    @PROPERTY_SETTINGS
    @given(
        sigma0=_log_uniform(1e3, 1e7),
        Vs=_log_uniform(1e-4, 1.0),
        zeta=st.floats(0.05, 2.0),
        speed=_log_uniform(1e-4, 1.0),
    )
    def example(sigma0, Vs, zeta, speed):
        friction = _lugre(sigma0, Vs, zeta)
        system = fj.DragSystem(friction=friction, speed=jnp.asarray(speed))
        traj = _simulate_counted(system, outcomes)
        if traj is None:
            return
        _check_bristle_bound(traj, friction)
        # Measured: at most 2e-7 of Fs*t_end; a lost term or a wrong sign in the
        # equation of motion gives order one.
        assert _drag_momentum_residual(traj, system) < 1e-5

    example()
    assert outcomes["succeeded"] == PROPERTY_SETTINGS.max_examples, _tally(outcomes)
    assert outcomes["failed"] == 0, _tally(outcomes)
