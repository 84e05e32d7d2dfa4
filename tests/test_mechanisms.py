"""Mechanisms of several degrees of freedom and contacts (the drive train and
the two-link arm, `frictionjax.systems.mechanism`): simulated as SciPy Radau
transcriptions of their equations say (tests/mechanism_references.py); the
arm's closed form is its Lagrangian's Euler-Lagrange equation (finite
differences); energy balances; each contact's bristle bound; reverse mode
equals forward mode; batches and sweeps; what a record may measure."""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cached
from mechanism_references import (
    ARM,
    ARM_ELBOW,
    ARM_SHOULDER,
    DRIVE_LOAD,
    DRIVE_MOTOR,
    arm_accelerations,
    arm_lagrangian,
    arm_reference,
    drive_train_reference,
)

import frictionjax as fj
from frictionjax.systems.mechanism import AbstractMechanism
from identification.observables import Observable, check_observable

DURATION = 2.0
TIGHT = fj.SolverConfig(rtol=1e-10, atol=1e-12, max_steps=1_000_000)


def _contact(values) -> fj.LuGre:
    sigma0, sigma1, sigma2, Fc, Fs, Vs = values
    return fj.LuGre(sigma0=sigma0, sigma1=sigma1, sigma2=sigma2, Fc=Fc, Fs=Fs, Vs=Vs)


def test_the_built_in_laws_are_the_references_laws():
    """The defaults the references transcribe are the systems' defaults."""
    drive, arm = fj.DriveTrain(), fj.TwoLinkArm()
    assert drive.motor_friction == _contact(DRIVE_MOTOR)
    assert drive.load_friction == _contact(DRIVE_LOAD)
    assert arm.shoulder_friction == _contact(ARM_SHOULDER)
    assert arm.elbow_friction == _contact(ARM_ELBOW)
    for name, value in ARM.items():
        field = "gravity" if name == "g" else name
        assert float(getattr(arm, field)) == value, name


@pytest.fixture(scope="module")
def drive_run():
    system = fj.DriveTrain()
    return system, fj.simulate(system, duration=DURATION, solver=TIGHT)


@pytest.fixture(scope="module")
def arm_run():
    system = fj.TwoLinkArm()
    return system, fj.simulate(system, duration=DURATION, solver=TIGHT)


def _assert_matches(trajectory, reference):
    ts, ys = reference
    np.testing.assert_allclose(np.asarray(trajectory.ts), ts, rtol=0, atol=1e-12)
    assert int(trajectory.result) == 0
    q = np.asarray(trajectory.q)
    scale = np.max(np.abs(ys[:, :2]))
    error = np.max(np.abs(q - ys[:, :2]))
    assert error < 1e-7 * scale, (error, scale)
    rates = np.max(np.abs(np.asarray(trajectory.qd) - ys[:, 2:4]))
    assert rates < 1e-6 * np.max(np.abs(ys[:, 2:4])), rates


def test_the_drive_train_matches_its_radau_transcription(drive_run):
    system, trajectory = drive_run
    # the motor torque drives both bodies through stick and slip
    assert np.ptp(np.asarray(trajectory.q), axis=0).min() > 0.05
    _assert_matches(trajectory, cached(drive_train_reference, duration=DURATION))


def test_the_arm_matches_its_radau_transcription(arm_run):
    system, trajectory = arm_run
    assert np.ptp(np.asarray(trajectory.q), axis=0).min() > 0.05
    _assert_matches(trajectory, cached(arm_reference, duration=DURATION))


def _euler_lagrange_accelerations(q, qd, tau, hv=0.5, hq=1e-5):
    """`q''` from `d/dt dL/dqd - dL/dq = tau` with every derivative of the
    Lagrangian by central differences: `A q'' = tau + dL/dq - B qd`, `A` and
    `B` the Hessian blocks d2L/dqd2 and d2L/dqd dq. L is quadratic in `qd`,
    so differences in `qd` are exact at any step (`hv`); those in `q` have
    the error of the step `hq`."""

    def L(q_, qd_):
        return arm_lagrangian(q_, qd_, **ARM)

    def grad_qd(q_, qd_):
        return np.array(
            [(L(q_, qd_ + hv * e) - L(q_, qd_ - hv * e)) / (2 * hv) for e in np.eye(2)]
        )

    A = np.stack(
        [
            (grad_qd(q, qd + hv * e) - grad_qd(q, qd - hv * e)) / (2 * hv)
            for e in np.eye(2)
        ],
        axis=1,
    )
    B = np.stack(
        [
            (grad_qd(q + hq * e, qd) - grad_qd(q - hq * e, qd)) / (2 * hq)
            for e in np.eye(2)
        ],
        axis=1,
    )
    dL_dq = np.array(
        [(L(q + hq * e, qd) - L(q - hq * e, qd)) / (2 * hq) for e in np.eye(2)]
    )
    return np.linalg.solve(A, tau + dL_dq - B @ qd)


def test_the_arms_equations_are_its_lagrangians():
    """At random states, the closed form the reference integrates and the
    project's accelerations both solve the Euler-Lagrange equation of the
    Lagrangian written from the links' centre-of-mass motion."""
    rng = np.random.default_rng(3)
    arm = fj.TwoLinkArm()
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, 2)
        qd = rng.uniform(-3.0, 3.0, 2)
        tau = rng.uniform(-1.0, 1.0, 2)
        friction = rng.uniform(-0.2, 0.2, 2)
        expected = _euler_lagrange_accelerations(q, qd, tau - friction)
        closed_form = arm_accelerations(q, qd, tau - friction, **ARM)
        np.testing.assert_allclose(closed_form, expected, rtol=1e-8, atol=1e-8)
        driven = eqx.tree_at(
            lambda a: (a.shoulder_forcing, a.elbow_forcing),
            arm,
            (fj.TabulatedForce([0.0, 1.0], [tau[0]] * 2),)
            + (fj.TabulatedForce([0.0, 1.0], [tau[1]] * 2),),
        )
        ours = driven.accelerations(0.5, jnp.asarray(q), jnp.asarray(qd), friction)
        np.testing.assert_allclose(np.asarray(ours), expected, rtol=1e-8, atol=1e-8)


def test_the_drive_trains_own_accelerations_are_the_bases_solve():
    """The drive train's diagonal shortcut equals the base's
    `M qdd = Q - W^T F` from its mass matrix, forces and contact map."""
    system = fj.DriveTrain()
    q, qd = jnp.asarray([0.3, -0.1]), jnp.asarray([1.2, -0.4])
    forces = jnp.asarray([0.04, -0.1])
    ours = system.accelerations(0.7, q, qd, forces)
    general = AbstractMechanism.accelerations(system, 0.7, q, qd, forces)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(general), rtol=1e-14)
    np.testing.assert_array_equal(
        np.asarray(system.contact_directions(0.7, q, qd)), np.eye(2)
    )


def _work(power, dt):
    return np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * dt)])


def test_the_drive_trains_energy_balances(drive_run):
    """E = Jm wm^2/2 + Jl wl^2/2 + k (qm - ql)^2/2 changes by the motor's
    work less the shaft damper's and the contacts' dissipation."""
    system, trajectory = drive_run
    q, w = np.asarray(trajectory.q), np.asarray(trajectory.qd)
    F = np.asarray(trajectory.friction_force)
    tau = np.asarray(trajectory.input_force)
    energy = (
        0.5 * float(system.motor_inertia) * w[:, 0] ** 2
        + 0.5 * float(system.load_inertia) * w[:, 1] ** 2
        + 0.5 * float(system.shaft_stiffness) * (q[:, 0] - q[:, 1]) ** 2
    )
    power = (
        tau * w[:, 0]
        - float(system.shaft_damping) * (w[:, 0] - w[:, 1]) ** 2
        - np.sum(F * w, axis=1)
    )
    residual = energy - energy[0] - _work(power, 1e-3)
    assert np.max(np.abs(residual)) < 1e-3 * np.max(energy), (
        np.max(np.abs(residual)),
        np.max(energy),
    )


def test_the_arms_energy_balances(arm_run):
    """Kinetic plus gravity's potential energy changes by the joint torques'
    work less the joints' friction."""
    system, trajectory = arm_run
    q, qd = np.asarray(trajectory.q), np.asarray(trajectory.qd)
    energy = np.array(
        [
            float(system.kinetic_energy(jnp.asarray(a), jnp.asarray(b)))
            + float(system.potential_energy(jnp.asarray(a)))
            for a, b in zip(q, qd)
        ]
    )
    # the arm's own energy functions against the Lagrangian of the reference
    for i in (0, 700, 1500):
        L = arm_lagrangian(q[i], qd[i], **ARM)
        kinetic = float(system.kinetic_energy(jnp.asarray(q[i]), jnp.asarray(qd[i])))
        potential = float(system.potential_energy(jnp.asarray(q[i])))
        g_zero = ARM["g"] * (
            -ARM["m1"] * ARM["lc1"] - ARM["m2"] * (ARM["l1"] + ARM["lc2"])
        )
        assert kinetic - potential == pytest.approx(L + g_zero, rel=1e-12, abs=1e-14)
    power = np.sum(
        (np.asarray(trajectory.input_force) - np.asarray(trajectory.friction_force))
        * qd,
        axis=1,
    )
    residual = energy - energy[0] - _work(power, 1e-3)
    assert np.max(np.abs(residual)) < 1e-3 * np.max(energy), np.max(np.abs(residual))


@pytest.mark.parametrize("run", ["drive_run", "arm_run"])
def test_every_contacts_bristles_stay_within_their_bound(run, request):
    """LuGre's `|z| <= Fs/sigma0`, for each contact of the mechanism."""
    system, trajectory = request.getfixturevalue(run)
    ys = np.asarray(trajectory.ys)
    for i, law in enumerate(system.contacts):
        bound = float(law.Fs) / float(law.sigma0)
        z = ys[:, 4 + i]
        assert np.max(np.abs(z)) <= bound * (1 + 1e-9)
        # and the contact loads its bristles beyond half of it
        assert np.max(np.abs(z)) > 0.5 * bound


def _loss(system, adjoint):
    trajectory = fj.simulate(
        system,
        duration=0.5,
        dt=1e-2,
        solver=fj.default_solver(rtol=1e-10),
        adjoint=adjoint,
    )
    return jnp.sum(trajectory.q**2)


@pytest.mark.parametrize(
    "system, where",
    [
        # the drive train's own accelerations are the one-body arithmetic
        # twice; the arm's go through the base's Cholesky solve (lineax)
        pytest.param(
            fj.DriveTrain(torque_amplitude=0.3),
            lambda s: (s.motor_friction.Fs, s.load_friction.sigma0, s.shaft_stiffness),
            marks=pytest.mark.slow,
        ),
        (
            fj.TwoLinkArm(),
            lambda s: (s.shoulder_friction.Fs, s.elbow_friction.sigma1, s.m2),
        ),
    ],
    ids=["drive_train", "two_link_arm"],
)
def test_reverse_mode_equals_forward_mode(system, where):
    """jax.grad through the checkpointed solve equals jacfwd through
    forward mode to 1e-8, and both agree with central differences."""
    theta0 = jnp.asarray([float(v) for v in where(system)])

    def loss(theta, adjoint):
        return _loss(eqx.tree_at(where, system, tuple(theta)), adjoint)

    reverse = jax.jit(
        jax.grad(lambda th: loss(th, diffrax.RecursiveCheckpointAdjoint()))
    )(theta0)
    forward = jax.jit(jax.jacfwd(lambda th: loss(th, diffrax.ForwardMode())))(theta0)
    np.testing.assert_allclose(np.asarray(reverse), np.asarray(forward), rtol=1e-8)
    value = jax.jit(lambda th: loss(th, diffrax.RecursiveCheckpointAdjoint()))
    for i in range(theta0.shape[0]):
        h = 1e-3 * abs(float(theta0[i]))
        step = jnp.zeros_like(theta0).at[i].set(h)
        central = (float(value(theta0 + step)) - float(value(theta0 - step))) / (2 * h)
        assert float(reverse[i]) == pytest.approx(central, rel=1e-4, abs=1e-8)


def test_a_batch_and_a_sweep_of_drive_trains():
    """`simulate_batch` (the fused loop) gives each run's `simulate`, and
    `sweep` over the shaft and the load runs every point, fused and by
    `vmap` alike."""
    stiffness = np.array([10.0, 20.0, 40.0])
    systems = jax.vmap(
        lambda k: eqx.tree_at(lambda s: s.shaft_stiffness, fj.DriveTrain(), k)
    )(jnp.asarray(stiffness))
    solver = fj.default_solver(rtol=1e-8)
    batch = fj.simulate_batch(systems, duration=1.0, solver=solver)
    assert batch.q.shape == (3, 1001, 2) and batch.friction_force.shape == (3, 1001, 2)
    for i, k in enumerate(stiffness):
        one = fj.simulate(fj.DriveTrain(shaft_stiffness=k), duration=1.0, solver=solver)
        np.testing.assert_allclose(
            np.asarray(batch.ys[i]), np.asarray(one.ys), rtol=1e-6, atol=1e-9
        )
    points = fj.grid(shaft_stiffness=[10.0, 40.0], load_inertia=[5e-3, 2e-2])
    fused, vmapped = (
        fj.sweep(
            fj.DriveTrain(),
            points,
            solver=dataclasses.replace(solver, batch_loop=loop),
            duration=1.0,
            progress=False,
        )
        for loop in ("fused", "vmap")
    )
    for result in (fused, vmapped):
        assert result.size == 4
        assert np.all(result.stats["result"] == 0)
        assert np.all(np.isfinite(result.metrics["max_amplitude"]))
    np.testing.assert_allclose(
        fused.metrics["max_amplitude"], vmapped.metrics["max_amplitude"], rtol=1e-6
    )


def test_what_a_record_may_measure():
    """`x` is the first position and `v` its velocity; `q2`, `qd2` and the
    systems' own sensors name the others; anything else is refused naming
    what is available."""
    system = fj.DriveTrain()
    ys = jnp.arange(12.0).reshape(2, 6)
    ts = jnp.zeros(2)
    for column, index in [("x", 0), ("q2", 1), ("v", 2), ("qd2", 3), ("load_angle", 1)]:
        np.testing.assert_array_equal(
            np.asarray(Observable(column)(system, ts, ys)), np.asarray(ys[:, index])
        )
    with pytest.raises(ValueError, match=r"q1\.\.q2"):
        check_observable(system, "q3")


def test_a_users_mechanism_with_three_contacts():
    """tests/two_carts.py (the how-to's example): the mass-matrix route
    with a contact between the bodies, against a Radau transcription of its
    equations; the relative contact's force acts on both carts."""
    from scipy.integrate import solve_ivp
    from two_carts import TwoCarts

    system = TwoCarts()
    np.testing.assert_array_equal(
        np.asarray(system.contact_directions(0.0, jnp.zeros(2), jnp.ones(2))),
        [[1.0, 0.0], [0.0, 1.0], [-1.0, 1.0]],
    )
    law = dict(sigma0=1e5, sigma1=316.2, sigma2=0.04, Fc=0.981, Fs=1.4715, Vs=0.01)
    law = {k: float(getattr(system.floor1, k)) for k in law}

    def rhs(t, y):
        x1, x2, v1, v2, z1, z2 = y
        F1, dz1 = _lugre(v1, z1)
        F2, dz2 = _lugre(v2, z2)
        F3 = 0.3 * np.tanh(0.5 * 500.0 * (v2 - v1)) + 0.5 * (v2 - v1)
        spring = 200.0 * (x1 - x2)
        push = 4.0 * np.sin(2 * np.pi * t)
        return [v1, v2, push - spring - F1 + F3, (spring - F2 - F3) / 2.0, dz1, dz2]

    def _lugre(v, z):
        from helpers import lugre_force_np, lugre_rhs_np

        values = (law["sigma0"], law["Fc"], law["Fs"], law["Vs"])
        dz = lugre_rhs_np(v, z, *values)
        force = lugre_force_np(
            v, z, law["sigma0"], law["sigma1"], law["sigma2"], *values[1:]
        )
        return force, dz

    ts = np.linspace(0.0, 2.0, 401)
    reference = solve_ivp(
        rhs,
        (0.0, 2.0),
        np.zeros(6),
        method="Radau",
        t_eval=ts,
        rtol=1e-10,
        atol=np.array([1e-13] * 4 + [1e-17] * 2),
    )
    trajectory = fj.simulate(system, duration=2.0, dt=5e-3, solver=TIGHT)
    assert int(trajectory.result) == 0
    q = np.asarray(trajectory.q)
    scale = np.max(np.abs(reference.y[:2]))
    assert scale > 0.01
    np.testing.assert_allclose(q, reference.y[:2].T, rtol=0, atol=1e-7 * scale)
    assert np.asarray(trajectory.friction_force).shape == (401, 3)
