"""A problem's independent parts (`AbstractResidualProblem.parts`): an
open-loop problem's batches of records, each compiled and run as a program
of its own, give the whole problem's residuals, loss and normal equations."""

import jax.numpy as jnp
import numpy as np
import pytest

import frictionjax as fj
from identification import Experiment, Record, open_loop_problem
from identification.clock import Clock, program_key
from identification.evaluate import (
    checked_loss,
    checked_normal_equations,
    normal_equations,
)


def _experiment(name, system, duration, samples, offset):
    """A record of `system`'s simulated position plus a smooth offset (m),
    so that every residual is non-zero."""
    t = np.linspace(0.0, duration, samples)
    solution = fj.simulate(system, duration=duration, dt=duration / (samples - 1))
    assert np.asarray(solution.ts).shape == (samples,)
    x = np.asarray(solution.ys[:, 0])
    x = x + offset * np.sin(7.0 * t)
    return Experiment(name=name, system=system, record=Record(t=t, x=x), noise_sd=1e-5)


@pytest.fixture(scope="module")
def two_batches():
    experiments = [
        _experiment(
            "release",
            fj.Linkage(friction=fj.LuGre(), forcing=fj.LinearRelease(0.05)),
            0.3,
            61,
            2e-5,
        ),
        _experiment("drag", fj.DragSystem(friction=fj.LuGre()), 1.0, 51, 3e-5),
    ]
    problem = open_loop_problem(
        experiments, ("sigma0", "Fs"), solver=fj.SolverConfig(rtol=1e-11, atol=1e-13)
    )
    return problem, jnp.asarray(problem.start()) + jnp.asarray([0.05, -0.03])


def test_the_parts_concatenate_to_the_whole(two_batches):
    problem, theta = two_batches
    parts = problem.parts()
    assert len(parts) == len(problem.batches) == 2
    assert all(part.names == problem.names for part in parts)
    whole, ok = problem.residuals(theta, 0.8)
    pieces = [part.residuals(theta, 0.8)[0] for part in parts]
    assert bool(ok)
    np.testing.assert_array_equal(np.concatenate(pieces), np.asarray(whole))
    assert sum(part.size for part in parts) == problem.size


def test_normal_equations_by_parts_are_the_whole_problems(two_batches):
    problem, theta = two_batches
    clock = Clock()
    value, gradient, hessian, ok, r = checked_normal_equations(
        problem, theta, 0.8, clock
    )
    assert ok and clock.calls == {"normal_equations": 1}
    # the whole problem as one program
    one = normal_equations(problem, theta, jnp.asarray(0.8))
    np.testing.assert_allclose(value, float(one[0]), rtol=1e-12)
    np.testing.assert_allclose(gradient, np.asarray(one[1]), rtol=1e-10, atol=0)
    np.testing.assert_allclose(hessian, np.asarray(one[2]), rtol=1e-10, atol=0)
    # (two programs of the same arithmetic, compiled apart: XLA may round
    # a residual differently in the last bit)
    np.testing.assert_allclose(r, np.asarray(one[4]), rtol=1e-14, atol=1e-15)
    # the gradient against central differences of the loss by parts
    loss_value, loss_ok = checked_loss(problem, theta, 0.8, clock)
    assert loss_ok and loss_value == pytest.approx(value, rel=1e-12)
    step = 1e-4
    for i in range(theta.size):
        e = jnp.zeros_like(theta).at[i].set(step)
        up = checked_loss(problem, theta + e, 0.8, clock)[0]
        down = checked_loss(problem, theta - e, 0.8, clock)[0]
        assert (up - down) / (2 * step) == pytest.approx(gradient[i], rel=1e-3)


def test_program_keys_tell_apart_what_compiles_differently():
    drag = fj.DragSystem(friction=fj.LuGre(), speed=0.1)
    x = jnp.zeros(4)
    key = program_key((drag, x))
    # New values of the same shapes: the same program.
    other = fj.DragSystem(friction=fj.LuGre(Fs=1.7), speed=0.3)
    assert program_key((other, jnp.ones(4))) == key
    # Another shape, dtype, structure or law: another program.
    assert program_key((drag, jnp.zeros(5))) != key
    assert program_key((drag, jnp.zeros(4, jnp.int32))) != key
    assert program_key((drag, (x,))) != key
    assert program_key((fj.DragSystem(friction=fj.Dahl(), speed=0.1), x)) != key
    # Python numbers are part of the program: their values, types and signs.
    assert program_key((drag, 1.0)) != program_key((drag, 2.0))
    assert program_key((drag, 1)) != program_key((drag, 1.0))
    assert program_key((drag, -0.0)) != program_key((drag, 0.0))
    hash(key)
    # A leaf that cannot be hashed is keyed by its repr.
    assert program_key(([1, 2], x)) == program_key(([1, 2], x))
