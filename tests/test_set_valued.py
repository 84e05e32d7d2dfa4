"""Exact (set-valued) Coulomb friction with fixed steps (Kikuuwe et al. 2005),
checked against the drag system's closed-form stick-then-slide solution, the
linkage's energy balance and static equilibrium; and the smoothed Coulomb law
against the same closed form as its sharpness grows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import linkage_energy_residual

import frictionjax as fj

MASS, STIFFNESS, SPEED = 1.0, 5.0, 0.1  # Table 26.1
FC = 0.1 * 9.81


def _drag_exact(ts):
    """The drag system with `Ff in Fc*Sgn(v)`: the mass sticks until the
    spring pulls `Fc`, at `t_s = Fc/(k*u)`, then slides with
    `x = u*(t - t_s) - (u/w)*sin(w*(t - t_s))`, `w = sqrt(k/m)`, whose velocity
    `u*(1 - cos)` touches zero without reversing, so it never sticks again."""
    w = np.sqrt(STIFFNESS / MASS)
    s = np.clip(ts - FC / (STIFFNESS * SPEED), 0.0, None)
    return SPEED * s - (SPEED / w) * np.sin(w * s)


def _drag(friction):
    return fj.DragSystem(friction=friction, mass=MASS, stiffness=STIFFNESS, speed=SPEED)


def test_drag_follows_the_closed_form_at_first_order_and_sticks_exactly():
    system = _drag(fj.CoulombSigmoid(Fc=FC))
    errors = []
    for step in (1e-4, 5e-5):
        traj = fj.simulate_exact_coulomb(system, duration=10.0, dt=1e-3, step=step)
        ts = np.asarray(traj.ts)
        errors.append(np.max(np.abs(np.asarray(traj.x) - _drag_exact(ts))))
        stuck = ts < FC / (STIFFNESS * SPEED) - 1e-2
        assert np.all(np.asarray(traj.v)[stuck] == 0.0)
        assert np.all(np.asarray(traj.x)[stuck] == 0.0)
        # While stuck the friction is the spring's pull, exactly.
        np.testing.assert_allclose(
            np.asarray(traj.friction_force)[stuck],
            np.asarray(traj.input_force)[stuck],
            rtol=1e-12,
            atol=1e-15,
        )
    assert errors[0] < 2.5e-5, errors  # about 0.2 m/s * step
    assert 1.8 < errors[0] / errors[1] < 2.2, errors  # first order


def test_smoothed_coulomb_tends_to_the_set_valued_limit():
    """`CoulombSigmoid` through the stiff solver, against the closed form:
    the error falls about tenfold with each tenfold sharpness `n`."""
    ts = np.asarray(fj.sample_times(10.0, 1e-3))
    errors = []
    for n in (500.0, 5000.0, 50000.0):
        traj = fj.simulate(
            _drag(fj.CoulombSigmoid(Fc=FC, n=n)),
            duration=10.0,
            solver=fj.SolverConfig(rtol=1e-10, atol=1e-12),
        )
        assert bool(traj.success)
        errors.append(np.max(np.abs(np.asarray(traj.x) - _drag_exact(ts))))
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[0] / errors[1] > 5 and errors[1] / errors[2] > 5, errors
    assert errors[1] < 2e-3, errors  # n = 5000, the chapter's: about 0.8 mm


def _chapter_linkage(release_time):
    return fj.Linkage(
        friction=fj.CoulombSigmoid(), forcing=fj.LinearRelease(release_time)
    )


def test_linkage_keeps_its_energy_balance():
    """`d(T + k x^2/2)/dt = -v*(F*l1/l2 + Ff)` (tests/test_properties.py);
    the residual of the scheme falls with the step."""
    system = _chapter_linkage(0.5)
    residuals = []
    for step in (1e-5, 5e-6):
        dt = 1e-4
        traj = fj.simulate_exact_coulomb(system, duration=1.5, dt=dt, step=step)
        residuals.append(linkage_energy_residual(traj, system, dt))
    assert residuals[0] < 1e-4, residuals
    assert residuals[1] < 0.6 * residuals[0], residuals


def test_linkage_comes_to_rest_inside_the_coulomb_band():
    """Once released the linkage stops for good where the spring's pull is
    within `Fc` (|x| <= Fc/k = 0.149 mm): velocity exactly zero, position
    constant, the friction equal to `-k*x`. The smoothed law instead creeps on
    towards x = 0."""
    system = _chapter_linkage(0.5)
    traj = fj.simulate_exact_coulomb(system, step=1e-5)
    rest = np.asarray(traj.ts) > 6.0
    x, v = np.asarray(traj.x)[rest], np.asarray(traj.v)[rest]
    assert np.all(v == 0.0)
    assert np.ptp(x) == 0.0
    assert abs(x[-1]) <= FC / float(system.stiffness)
    np.testing.assert_allclose(
        np.asarray(traj.friction_force)[rest],
        -float(system.stiffness) * x,
        rtol=1e-12,
    )
    smooth = fj.simulate(system)
    assert abs(float(smooth.x[-1])) < 0.1 * abs(x[-1])


def test_vmapped_runs_equal_single_runs():
    release_times = jnp.asarray([0.2, 1.0])
    batch = jax.vmap(_chapter_linkage)(release_times)
    batched = jax.vmap(lambda s: fj.simulate_exact_coulomb(s, duration=1.0))(batch)
    for i, release_time in enumerate(release_times):
        single = fj.simulate_exact_coulomb(_chapter_linkage(release_time), duration=1.0)
        np.testing.assert_array_equal(np.asarray(batched.x[i]), np.asarray(single.x))


def test_viscous_part_is_implicit_and_dissipates():
    """With `Fv` the sliding law is `Fc*sign(v) + Fv*v`; the drag mass then
    reaches the steady slide `v = u` with the friction `Fc + Fv*u`."""
    system = _drag(fj.CoulombViscous(Fc=FC, Fv=2.0))
    traj = fj.simulate_exact_coulomb(system, duration=30.0, step=1e-4)
    assert float(traj.v[-1]) == pytest.approx(SPEED, rel=1e-3)
    assert float(traj.friction_force[-1]) == pytest.approx(FC + 2.0 * SPEED, rel=1e-3)


@pytest.mark.parametrize(
    ("system", "kwargs", "message"),
    [
        (fj.DragSystem(friction=fj.LuGre()), {}, "friction: .*LuGre"),
        (fj.DragSystem(), {"dt": 1e-3, "step": 3e-4}, "step must divide dt"),
        (fj.DragSystem(), {"step": 0.0}, "step must be > 0"),
    ],
)
def test_bad_input_names_the_field(system, kwargs, message):
    with pytest.raises(ValueError, match=message):
        fj.simulate_exact_coulomb(system, duration=1.0, **kwargs)
