"""The fused batched Rosenbrock loop (`simulate_batch`, `solvers.fused`)
against independent SciPy Radau references, and its failure and fallback
behaviour."""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cached, drag_reference, linkage_reference

import frictionjax as fj
from frictionjax.simulate import sample_times
from frictionjax.solvers.fused import solve_batch

RELEASES = (0.1, 1.0)


def _linkages(releases, friction=None):
    base = fj.Linkage(
        friction=fj.LuGre.from_damping_ratio(jnp.asarray(0.5))
        if friction is None
        else friction,
        forcing=fj.LinearRelease(jnp.asarray(1.0)),
    )
    return jax.vmap(lambda tr: eqx.tree_at(lambda s: s.forcing.release_time, base, tr))(
        jnp.asarray(releases)
    )


@pytest.fixture(scope="module")
def lugre_references():
    return [
        cached(linkage_reference, release_time=tr, model="lugre", duration=2.0)[1]
        for tr in RELEASES
    ]


@pytest.mark.parametrize("rtol, bound", [(1e-8, 1e-7), (1e-6, 2e-5)])
def test_lugre_batch_matches_radau(lugre_references, rtol, bound):
    traj = fj.simulate_batch(_linkages(RELEASES), 2.0, solver=fj.default_solver(rtol))
    assert traj.ys.shape == (2, 2001, 3) and traj.ts.shape == (2, 2001)
    np.testing.assert_array_equal(np.asarray(traj.result), 0)
    for run, ys_ref in enumerate(lugre_references):
        error = np.max(np.abs(np.asarray(traj.x[run]) - ys_ref[:, 0]))
        assert error <= bound, f"run {run}: max |x - Radau| = {error:.3e} m"
        z_error = np.max(np.abs(np.asarray(traj.z[run]) - ys_ref[:, 2]))
        assert z_error <= bound * 1e-2, f"run {run}: max |z - Radau| = {z_error:.3e}"
    np.testing.assert_array_equal(
        np.asarray(traj.steps),
        np.asarray(traj.accepted_steps + traj.rejected_steps),
    )


def test_drag_batch_matches_radau_with_many_samples_per_step():
    # The Dahl drag system steps over tens of output samples at a time and has
    # no input kinks: the sample loop runs more than one pass per step.
    _, ys_ref = cached(drag_reference, model="dahl")
    systems = jax.vmap(lambda u: fj.DragSystem(friction=fj.Dahl(), speed=u))(
        jnp.asarray([0.1, 0.1])
    )
    traj = fj.simulate_batch(systems, solver=fj.default_solver(1e-8))
    np.testing.assert_array_equal(np.asarray(traj.result), 0)
    assert float(traj.ts[0, -1]) == 20.0
    assert int(traj.steps[0]) < 20000 / 4, "steps shorter than 4 samples each"
    for run in range(2):
        error = np.max(np.abs(np.asarray(traj.x[run]) - ys_ref[:, 0]))
        assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"


def test_fused_and_vmapped_loops_agree(lugre_references):
    solver = fj.default_solver(1e-8)
    systems = _linkages(RELEASES)
    fused = fj.simulate_batch(systems, 2.0, solver=solver)
    vmapped = fj.simulate_batch(
        systems, 2.0, solver=dataclasses.replace(solver, batch_loop="vmap")
    )
    # Two discretisations, each within 1e-7 m of the reference.
    np.testing.assert_allclose(fused.x, vmapped.x, atol=2e-7)
    np.testing.assert_allclose(fused.friction_force, vmapped.friction_force, atol=1e-3)
    ratio = np.asarray(fused.steps) / np.asarray(vmapped.steps)
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio


def test_a_failed_run_leaves_the_others_alone():
    # At rtol 1e-6 the 0.1 s release needs about 6000 steps and the 1 s
    # release about 1500.
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-9, max_steps=3000)
    traj = fj.simulate_batch(_linkages(RELEASES), solver=solver)
    result = np.asarray(traj.result)
    assert result[0] == int(diffrax.RESULTS.max_steps_reached._value)
    assert np.all(np.isnan(np.asarray(traj.ys[0])))
    assert result[1] == 0 and np.all(np.isfinite(np.asarray(traj.ys[1])))
    alone = fj.simulate_batch(_linkages(RELEASES[1:]), solver=solver)
    np.testing.assert_allclose(traj.ys[1], alone.ys[0], rtol=0, atol=1e-12)
    assert int(traj.steps[1]) == int(alone.steps[0])


def test_first_step_chosen_by_the_controller(lugre_references):
    solver = fj.SolverConfig(rtol=1e-8, atol=1e-10, dt0=None)
    traj = fj.simulate_batch(_linkages(RELEASES), 2.0, solver=solver)
    for run, ys_ref in enumerate(lugre_references):
        error = np.max(np.abs(np.asarray(traj.x[run]) - ys_ref[:, 0]))
        assert error <= 1e-7, f"run {run}: max |x - Radau| = {error:.3e} m"


def test_other_solvers_fall_back_to_vmap():
    solver = fj.SolverConfig(solver=diffrax.Kvaerno5(), rtol=1e-6, atol=1e-9)
    assert not solver.fuses_batches
    systems = _linkages((0.5,), friction=fj.CoulombSigmoid())
    batch = fj.simulate_batch(systems, 1.0, solver=solver)
    one = fj.simulate(jax.tree.map(lambda leaf: leaf[0], systems), 1.0, solver=solver)
    # One program against another: equal to the last few digits.
    np.testing.assert_allclose(batch.ys[0], one.ys, rtol=1e-12, atol=1e-16)
    with pytest.raises(ValueError, match="solver"):
        solve_batch(
            lambda base, release: base,
            systems,
            jnp.zeros(1),
            sample_times(1.0, 1e-3),
            solver,
        )


def test_bad_batch_loop_is_named():
    with pytest.raises(ValueError, match="batch_loop"):
        fj.SolverConfig(batch_loop="scan")


def test_queued_runs_equal_runs_stepped_at_once():
    # Five runs of unequal cost over two lanes: each lane takes the next run
    # when its own ends; every run's solution is the one it gets alone.
    releases = (0.1, 1.5, 0.3, 2.0, 0.6)
    systems = _linkages(releases)
    queued = fj.simulate_batch(
        systems, 2.0, solver=fj.SolverConfig(rtol=1e-6, atol=1e-9, batch_lanes=2)
    )
    at_once = fj.simulate_batch(
        systems, 2.0, solver=fj.SolverConfig(rtol=1e-6, atol=1e-9, batch_lanes=None)
    )
    np.testing.assert_array_equal(np.asarray(queued.steps), np.asarray(at_once.steps))
    np.testing.assert_allclose(queued.ys, at_once.ys, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(queued.result), 0)
    assert len(set(np.asarray(queued.steps).tolist())) == len(releases)
