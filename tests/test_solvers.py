"""The Rosenbrock solver path: order, accuracy, gradients, batching."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cached, drag_reference, linkage_reference

import frictionjax as fj
from frictionjax.solvers import Rodas5P
from frictionjax.solvers.rosenbrock import small_inverse

LAMBDA = -50.0


def _test_field(t, y, args):
    """Prothero-Robinson (stiff, non-autonomous) and a harmonic oscillator."""
    del args
    return jnp.stack([LAMBDA * (y[0] - jnp.sin(t)) + jnp.cos(t), y[2], -y[1]])


def _test_exact(t):
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(t), np.sin(t + 0.3), np.cos(t + 0.3)], axis=-1)


def _fixed_step_errors(num_steps):
    """(endpoint error, dense-output error at off-grid points) at fixed steps."""
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_test_field),
        Rodas5P(),
        0.0,
        2.0,
        2.0 / num_steps,
        jnp.asarray(_test_exact(0.0)),
        saveat=diffrax.SaveAt(t1=True, dense=True),
        stepsize_controller=diffrax.ConstantStepSize(),
        max_steps=512,
    )
    end = np.max(np.abs(np.asarray(sol.ys[-1]) - _test_exact(2.0)))
    mid = (2.0 / num_steps) * (np.arange(num_steps) + 0.37)
    dense = np.max(np.abs(np.asarray(jax.vmap(sol.evaluate)(mid)) - _test_exact(mid)))
    return end, dense


def test_order_five_and_dense_output():
    (e1, d1), (e2, d2) = _fixed_step_errors(80), _fixed_step_errors(160)
    assert np.log2(e1 / e2) > 4.5  # order 5
    assert np.log2(d1 / d2) > 3.5  # dense output at least order 4
    assert d2 < 1e-11


def test_small_inverse_matches_numpy():
    rng = np.random.default_rng(1)
    for n in (2, 3, 4):
        w = rng.normal(size=(n, n)) * np.logspace(0, 6, n)
        np.testing.assert_allclose(
            np.asarray(jax.jit(small_inverse)(jnp.asarray(w))),
            np.linalg.inv(w),
            rtol=1e-9,
        )


def test_unknown_linear_solver_names_the_field():
    with pytest.raises(ValueError, match="linear_solver"):
        Rodas5P(linear_solver="qr")


def test_default_is_rosenbrock_and_kvaerno_has_no_count():
    config = fj.SolverConfig()
    assert isinstance(config.solver, Rodas5P)
    kv = fj.SolverConfig(solver=diffrax.Kvaerno5())
    assert int(kv.rhs_evals(jnp.asarray(10))) == -1


class CountedLinkage(fj.AbstractSystem):
    """The linkage with a host callback that counts the evaluations of its
    vector field (the acceleration is computed once per evaluation)."""

    linkage: fj.Linkage
    counter: list = eqx.field(static=True)

    @property
    def friction(self):
        return self.linkage.friction

    def _count(self):
        self.counter.append(1)

    def acceleration(self, t, x, v, friction_force):
        jax.debug.callback(self._count)
        return self.linkage.acceleration(t, x, v, friction_force)

    def input_force(self, t, x=None):
        return self.linkage.input_force(t, x)

    def initial_position(self):
        return self.linkage.initial_position()

    def jump_ts(self):
        return self.linkage.jump_ts()

    @property
    def default_duration(self):
        return self.linkage.default_duration

    @property
    def position_scale(self):
        return self.linkage.position_scale


def test_rosenbrock_reports_the_vector_field_evaluations_it_makes():
    """`rhs_evals` against a count of the vector-field calls the solve makes
    (the Jacobian's tangents aside), over accepted and rejected steps."""
    counter = []
    system = CountedLinkage(
        fj.Linkage(
            friction=fj.LuGre.from_damping_ratio(0.5),
            forcing=fj.LinearRelease(0.1),
        ),
        counter,
    )
    traj = fj.simulate(system, 0.3, solver=fj.default_solver(1e-6))
    jax.effects_barrier()
    assert bool(traj.success)
    assert int(traj.rejected_steps) > 0
    assert len(counter) > 0
    assert int(traj.rhs_evals) == len(counter)
    assert int(traj.rhs_evals) == Rodas5P().evals_per_step * int(traj.steps)


# --- accuracy against SciPy Radau rtol 1e-10 (the acceptance bounds) ---------

LINKAGE_HORIZON = 2.0  # s; covers the release, stick-slip and settling


@pytest.fixture(scope="module")
def linkage_refs():
    refs = {}
    for model, tr in (("lugre", 0.1), ("lugre", 1.0), ("coulomb", 0.1)):
        refs[(model, tr)] = cached(
            linkage_reference,
            release_time=tr,
            model=model,
            zeta=0.5,
            duration=LINKAGE_HORIZON,
        )[1]
    return refs


def _linkage(model, tr):
    friction = (
        fj.LuGre.from_damping_ratio(0.5) if model == "lugre" else fj.CoulombSigmoid()
    )
    # release time as an array: one compile per model, not per case
    return fj.Linkage(
        friction=friction, forcing=fj.LinearRelease(release_time=jnp.asarray(tr))
    )


@pytest.mark.parametrize("rtol, bound", [(1e-8, 1e-6), (1e-6, 2e-5)])
def test_linkage_accuracy_against_radau(linkage_refs, rtol, bound):
    config = fj.default_solver(rtol)
    for (model, tr), ref in linkage_refs.items():
        traj = fj.simulate(_linkage(model, tr), LINKAGE_HORIZON, solver=config)
        assert bool(traj.success)
        err = np.max(np.abs(np.asarray(traj.x) - ref[:, 0]))
        assert err <= bound, (model, tr, rtol, err)


def test_drag_dahl_accuracy_against_radau():
    _, ref = cached(drag_reference, model="dahl")
    system = fj.DragSystem(friction=fj.Dahl())
    for rtol, bound in ((1e-8, 1e-6), (1e-6, 2e-5)):
        traj = fj.simulate(system, 20.0, solver=fj.default_solver(rtol))
        err = np.max(np.abs(np.asarray(traj.x) - ref[:, 0]))
        assert err <= bound, (rtol, err)


# Gradients through the solver (both modes, finite differences): test_gradients.py


# --- vmap gives the same as single runs --------------------------------------


def test_vmap_matches_single_runs():
    config = fj.default_solver(1e-6)
    template = fj.Linkage(
        friction=fj.LuGre(sigma1=jnp.asarray(316.2)),
        forcing=fj.LinearRelease(release_time=jnp.asarray(0.5)),
    )
    release_times = jnp.asarray([0.1, 0.3, 1.2])
    sigma1s = jnp.asarray([126.5, 316.2, 442.7])

    def run(tr, s1):
        system = eqx.tree_at(
            lambda s: (s.forcing.release_time, s.friction.sigma1), template, (tr, s1)
        )
        return fj.simulate(system, 1.0, solver=config)

    batch = jax.vmap(run)(release_times, sigma1s)
    # Batched arithmetic rounds differently, and stick-slip flips some
    # accept/reject decisions, so runs agree to the solver tolerance, not bits.
    for i in range(3):
        single = run(release_times[i], sigma1s[i])
        np.testing.assert_allclose(
            np.asarray(batch.x[i]), np.asarray(single.x), rtol=0, atol=1e-6
        )
        assert abs(int(batch.steps[i]) - int(single.steps)) <= 0.1 * int(single.steps)
