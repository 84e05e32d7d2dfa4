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
from frictionjax.solvers.fused import (
    FEW_KINKS,
    SAMPLES_PER_PASS,
    _next_kink,
    solve_batch,
)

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
    assert np.all(np.asarray(traj.rejected_steps) > 0)


def test_drag_batch_matches_radau_with_many_samples_per_step():
    # The Dahl drag system steps over tens of output samples at a time and has
    # no input kinks: the sample loop runs more than one pass per step
    # (`SAMPLES_PER_PASS` = 8). The second run drags twice as fast.
    _, ys_ref = cached(drag_reference, model="dahl")
    systems = jax.vmap(lambda u: fj.DragSystem(friction=fj.Dahl(), speed=u))(
        jnp.asarray([0.1, 0.2])
    )
    traj = fj.simulate_batch(systems, solver=fj.default_solver(1e-8))
    np.testing.assert_array_equal(np.asarray(traj.result), 0)
    assert float(traj.ts[0, -1]) == 20.0
    assert int(traj.accepted_steps[0]) < 20000 / SAMPLES_PER_PASS
    error = np.max(np.abs(np.asarray(traj.x[0]) - ys_ref[:, 0]))
    assert error <= 1e-6, f"max |x - Radau| = {error:.3e} m"
    faster = fj.simulate(
        fj.DragSystem(friction=fj.Dahl(), speed=0.2), solver=fj.default_solver(1e-8)
    )
    np.testing.assert_allclose(traj.x[1], faster.x, atol=1e-6)


def test_fused_and_vmapped_loops_agree():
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
    systems = _linkages(RELEASES)
    traj = fj.simulate_batch(
        systems, 2.0, solver=fj.SolverConfig(rtol=1e-8, atol=1e-10, dt0=None)
    )
    for run, ys_ref in enumerate(lugre_references):
        error = np.max(np.abs(np.asarray(traj.x[run]) - ys_ref[:, 0]))
        assert error <= 1e-7, f"run {run}: max |x - Radau| = {error:.3e} m"
    # The first step is the one diffrax's PID controller picks for each run.
    method = fj.SolverConfig().solver
    picks = set()
    for run in range(len(RELEASES)):
        system = jax.tree.map(lambda leaf, run=run: leaf[run], systems)
        atol = 1e-10 * system.state_scale() / system.position_scale
        t_next, _ = diffrax.PIDController(rtol=1e-8, atol=atol).init(
            diffrax.ODETerm(system.vector_field),
            0.0,
            2.0,
            system.initial_state(),
            None,
            None,
            method.func,
            method.error_order(None),
        )
        picks.add(float(t_next))
    assert len(picks) == 1
    given = fj.simulate_batch(
        systems, 2.0, solver=fj.SolverConfig(rtol=1e-8, atol=1e-10, dt0=picks.pop())
    )
    np.testing.assert_array_equal(np.asarray(traj.x), np.asarray(given.x))
    other = fj.simulate_batch(
        systems, 2.0, solver=fj.SolverConfig(rtol=1e-8, atol=1e-10, dt0=1e-6)
    )
    assert np.any(np.asarray(traj.x) != np.asarray(other.x))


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


@pytest.mark.parametrize("lanes", [1, 2, 9])
def test_queued_runs_equal_runs_stepped_at_once(lanes):
    # Runs of unequal cost, two pairs of equal ones (their lanes end in the
    # same iteration), queued over fewer lanes than runs, and more: each run's
    # solution is the one it gets with every run stepped at once.
    releases = (0.1, 1.5, 0.3, 0.3, 2.0, 0.6, 0.6)
    systems = _linkages(releases)

    def solver(lanes):
        return fj.SolverConfig(rtol=1e-6, atol=1e-9, batch_lanes=lanes)

    queued = fj.simulate_batch(systems, 2.0, solver=solver(lanes))
    at_once = fj.simulate_batch(systems, 2.0, solver=solver(None))
    np.testing.assert_array_equal(np.asarray(queued.steps), np.asarray(at_once.steps))
    np.testing.assert_allclose(queued.ys, at_once.ys, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(queued.result), 0)
    steps = np.asarray(queued.steps)
    assert steps[2] == steps[3] and steps[5] == steps[6]
    assert len(set(steps.tolist())) == 5


def test_a_failed_run_in_the_queue_leaves_the_others_alone():
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-9, max_steps=3000, batch_lanes=1)
    traj = fj.simulate_batch(_linkages((1.0, 0.1, 1.5)), solver=solver)
    result = np.asarray(traj.result)
    assert result[1] == int(diffrax.RESULTS.max_steps_reached._value)
    assert result[0] == 0 and result[2] == 0
    assert np.all(np.isnan(np.asarray(traj.ys[1])))
    assert np.all(np.isfinite(np.asarray(traj.ys)[[0, 2]]))


def test_a_tabulated_force_has_its_kinks_found_by_binary_search():
    # More kinks than FEW_KINKS: each step's next kink comes from a binary
    # search of the table's sorted times (a table has a kink at every sample).
    times = np.linspace(0.0, 0.3, FEW_KINKS + 5)
    forces = 63.36 * (1.0 - times / 0.3) + 4.0 * np.sin(40.0 * times)
    forces[-1] = 0.0
    table = (tuple(times.tolist()), tuple(forces.tolist()))
    _, ys_ref = cached(
        linkage_reference,
        model="lugre",
        duration=0.5,
        profile="tabulated",
        release_time=0.3,
        table=table,
    )
    forcing = fj.TabulatedForce(times, forces)
    zetas = jnp.asarray([0.5, 0.3])
    systems = jax.vmap(
        lambda zeta: fj.Linkage(
            friction=fj.LuGre.from_damping_ratio(zeta), forcing=forcing
        )
    )(zetas)
    solver = fj.default_solver(1e-6)
    traj = fj.simulate_batch(systems, 0.5, solver=solver)
    np.testing.assert_array_equal(np.asarray(traj.result), 0)
    error = np.max(np.abs(np.asarray(traj.x[0]) - ys_ref[:, 0]))
    assert error <= 5e-7, f"max |x - Radau| = {error:.3e} m"
    alone = fj.simulate(
        fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.3), forcing=forcing),
        0.5,
        solver=solver,
    )
    np.testing.assert_allclose(traj.x[1], alone.x, atol=5e-7)
    # The binary search finds what comparing every kink finds.
    t = jnp.asarray([-1.0, 0.0, 0.05, float(times[3]), 0.29, 0.3, 0.4])
    kinks = jnp.tile(jnp.asarray(times[::-1].copy()), (t.shape[0], 1))
    expected = [np.min(times[times > tt], initial=np.inf) for tt in np.asarray(t)]
    np.testing.assert_array_equal(_next_kink(jnp.sort(kinks, axis=1), t), expected)


def test_sampling_some_components_samples_those_of_the_whole_state():
    # The dense output of a component does not depend on the others, so a
    # loop that samples fewer writes the same values (to rounding of the
    # smaller program) and takes the same steps.
    systems = _linkages((0.1, 1.5))
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-9)
    ts = sample_times(2.0, 1e-3)

    def solve(components):
        return jax.jit(
            lambda s: solve_batch(
                lambda base, run: jax.tree.map(lambda leaf: leaf[run], base),
                s,
                jnp.arange(2),
                ts,
                solver,
                components=components,
            )
        )(systems)

    whole = solve(None)
    assert whole.ys.shape[-1] == 3
    for components in [(0,), (1, 2), (2, 0)]:
        part = solve(components)
        np.testing.assert_array_equal(np.asarray(part.steps), np.asarray(whole.steps))
        np.testing.assert_allclose(
            part.ys, whole.ys[..., list(components)], rtol=1e-13, atol=1e-18
        )
    with pytest.raises(ValueError, match="components"):
        solve((3,))


@pytest.mark.parametrize("loop", ["fused", "vmap"])
def test_a_sweep_of_first_positions_matches_the_whole_trajectories(loop):
    # What the sweep computes its metrics from: the first position alone.
    from frictionjax.simulate import simulate_runs, simulate_runs_position

    systems = _linkages((0.2, 1.0))
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-9, batch_loop=loop)

    def run_of(base, run):
        return jax.tree.map(lambda leaf: leaf[run], base)

    def both(s):
        runs = jnp.arange(2)
        return (
            simulate_runs_position(run_of, s, runs, 2.0, 1e-3, solver),
            simulate_runs(run_of, s, runs, 2.0, 1e-3, solver),
        )

    sampled, whole = jax.jit(both)(systems)
    np.testing.assert_allclose(sampled.x, whole.x, rtol=1e-13, atol=1e-18)
    np.testing.assert_array_equal(np.asarray(sampled.ts), np.asarray(whole.ts[0]))
    for name in ("steps", "accepted_steps", "rejected_steps", "rhs_evals", "result"):
        np.testing.assert_array_equal(
            np.asarray(getattr(sampled, name)), np.asarray(getattr(whole, name))
        )
