"""Reverse mode (the default adjoint, default checkpoints) equals forward mode
through `simulate` for every friction law on both systems, and both equal
central finite differences at a fixed step sequence.

Every law that can be integrated is exercised at once: the friction of the
test systems is `ParallelContacts`, several contacts in parallel whose forces
add (each keeps its own state), so one compiled program per system and mode
checks the derivative with respect to every parameter of every law. Records
of 1, 3 and 8 s are the same 8 s solve with the loss summed up to each
horizon, so a cotangent also has to pass back through the whole run.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import Array, Float

import frictionjax as fj

HORIZONS = (1.0, 3.0, 8.0)
SAMPLE_DT = 0.01


class ParallelContacts(fj.AbstractFriction):
    """The sum of several friction laws acting on one mass; the state is the
    concatenation of theirs."""

    laws: tuple

    @property
    def state_size(self) -> int:
        return sum(law.state_size for law in self.laws)

    def _slices(self):
        start = 0
        for law in self.laws:
            yield law, slice(start, start + law.state_size)
            start += law.state_size

    def force(self, v, z) -> Float[Array, ""]:
        return sum(law.force(v, z[part]) for law, part in self._slices())

    def state_rhs(self, v, z) -> Float[Array, " 2"]:
        return jnp.concatenate(
            [law.state_rhs(v, z[part]) for law, part in self._slices()]
        )

    def state_scale(self) -> Float[Array, " 2"]:
        return jnp.concatenate([law.state_scale() for law in self.laws])


def all_laws() -> ParallelContacts:
    """Every integrable law of `frictionjax.friction`, levels chosen so their
    sum is about the chapter's friction (Fc = 0.98 N). `Stribeck` (a
    discontinuous static map, not meant for ODE integration) is left out."""
    return ParallelContacts(
        laws=(
            # delta as an array: the fittable exponent (a Python 2 is static).
            fj.LuGre(Fc=0.3, Fs=0.45, delta=jnp.asarray(2.0)),
            fj.Dahl(sigma0=5e4, Fc=0.2),
            fj.CoulombSigmoid(Fc=0.15),
            fj.CoulombViscous(Fc=0.1, Fv=0.02),
            fj.Viscous(sigma2=0.01),
            fj.AsymmetricCoulombViscous(
                Fc_pos=0.1, Fc_neg=0.15, Fv_pos=0.02, Fv_neg=0.03
            ),
        )
    )


def make_system(kind: str, friction) -> fj.AbstractSystem:
    if kind == "linkage":
        return fj.Linkage(friction=friction, forcing=fj.LinearRelease(0.3))
    return fj.DragSystem(friction=friction)


def scaled(friction, log_scales):
    """`friction` with every parameter multiplied by `exp(log_scale)`."""
    params, static = eqx.partition(friction, eqx.is_inexact_array)
    params = jax.tree.map(lambda p, s: p * jnp.exp(s), params, log_scales)
    return eqx.combine(params, static)


def horizon_losses(
    log_scales, kind, friction, reference, solver, adjoint, duration=HORIZONS[-1]
):
    """Sum of squared position errors (in um^2) over the first 1, 3 and 8 s
    (of those within `duration`, s)."""
    system = make_system(kind, scaled(friction, log_scales))
    traj = fj.simulate(
        system, duration=duration, dt=SAMPLE_DT, solver=solver, adjoint=adjoint
    )
    squared = jnp.square(traj.x - reference) / 1e-12
    return jnp.stack([jnp.sum(jnp.where(traj.ts <= h, squared, 0.0)) for h in HORIZONS])


def _setup(kind, solver, duration=HORIZONS[-1]):
    friction = all_laws()
    params, _ = eqx.partition(friction, eqx.is_inexact_array)
    zeros = jax.tree.map(jnp.zeros_like, params)
    truth = make_system(kind, friction)
    reference = fj.simulate(truth, duration=duration, dt=SAMPLE_DT, solver=solver).x
    # Evaluate away from the truth: every parameter 5 % up, so no gradient is 0.
    start = jax.tree.map(lambda z: z + 0.05, zeros)
    return friction, reference, start


def _flat(tree):
    return np.stack([np.asarray(leaf) for leaf in jax.tree.leaves(tree)], axis=-1)


def _assert_close(actual, expected, rtol, floor=1e-9):
    """Elementwise relative agreement; each row's entries below `floor` times
    its largest are compared against that level instead (a parameter with
    almost no effect on a horizon)."""
    actual, expected = np.atleast_2d(actual), np.atleast_2d(expected)
    assert np.all(np.isfinite(actual)) and np.all(np.isfinite(expected))
    level = floor * np.max(np.abs(expected), axis=-1, keepdims=True)
    error = np.abs(actual - expected) / np.maximum(np.abs(expected), level)
    assert np.max(error) < rtol, f"worst relative difference {np.max(error):.3g}"


@pytest.mark.parametrize("kind", ["linkage", "drag"])
def test_reverse_mode_equals_forward_mode(kind):
    solver = fj.SolverConfig()  # the defaults users get: Rodas5P, rtol 1e-8
    friction, reference, start = _setup(kind, solver)
    reverse = eqx.filter_jit(jax.jacrev(horizon_losses))(
        start, kind, friction, reference, solver, diffrax.RecursiveCheckpointAdjoint()
    )
    forward = eqx.filter_jit(jax.jacfwd(horizon_losses))(
        start, kind, friction, reference, solver, diffrax.ForwardMode()
    )
    reverse, forward = _flat(reverse), _flat(forward)
    assert reverse.shape == (len(HORIZONS), 20)  # 3 horizons, 20 parameters
    _assert_close(reverse, forward, rtol=1e-8)


def test_reverse_mode_under_vmap_equals_forward_mode():
    """A batch of two parameter sets: `vmap` of `grad` against `vmap` of
    `jacfwd`, LuGre on the linkage (the chapter's model)."""
    solver = fj.SolverConfig()
    friction = fj.LuGre.from_damping_ratio(0.5)
    params, _ = eqx.partition(friction, eqx.is_inexact_array)
    reference = fj.simulate(
        make_system("linkage", friction), duration=HORIZONS[-1], dt=SAMPLE_DT
    ).x
    batch = jax.tree.map(lambda p: jnp.array([0.05, -0.08]) + 0.0 * p, params)

    def loss(log_scales, adjoint):
        return horizon_losses(
            log_scales, "linkage", friction, reference, solver, adjoint
        )[-1]

    reverse = jax.jit(
        jax.vmap(jax.grad(lambda s: loss(s, diffrax.RecursiveCheckpointAdjoint())))
    )(batch)
    forward = jax.jit(jax.vmap(jax.jacfwd(lambda s: loss(s, diffrax.ForwardMode()))))(
        batch
    )
    _assert_close(_flat(reverse), _flat(forward), rtol=1e-8)


@pytest.mark.parametrize("kind", ["linkage", "drag"])
def test_reverse_mode_matches_finite_differences_at_fixed_steps(kind):
    """At a fixed step sequence the discrete solution is a smooth function of
    the parameters, so central differences are meaningful: 1 s records,
    constant steps of 0.2 ms (0.3 s, the linkage's kink, is on that grid)."""
    solver = fj.SolverConfig(fixed_step=2e-4, max_steps=20_000)
    friction, reference, start = _setup(kind, solver, duration=HORIZONS[0])

    def loss(log_scales, adjoint=diffrax.RecursiveCheckpointAdjoint()):
        losses = horizon_losses(
            log_scales, kind, friction, reference, solver, adjoint, HORIZONS[0]
        )
        return losses[0]

    # (reverse against forward mode is the test above; here both would
    # cost one more compilation each)
    reverse = _flat(eqx.filter_jit(jax.grad(loss))(start))

    leaves, treedef = jax.tree.flatten(start)
    values = jax.jit(loss)

    def shifted(i, step):
        moved = [leaf + (step if j == i else 0.0) for j, leaf in enumerate(leaves)]
        return float(values(jax.tree.unflatten(treedef, moved)))

    # In log space, five-point central differences (truncation O(h^4)). The
    # loss carries rounding noise that stiff stick-slip amplifies by 1/h:
    # three points were 1e-5 off at their best step, h = 3e-4 (two ways of
    # summing the same stages moved them by 5e-6); five points at h = 1e-3
    # are within 6e-6 on the drag and 1.2e-7 on the linkage (2e-5 at 2e-3,
    # truncation).
    h = 1e-3
    central = [
        (
            -shifted(i, 2 * h)
            + 8 * shifted(i, h)
            - 8 * shifted(i, -h)
            + shifted(i, -2 * h)
        )
        / (12 * h)
        for i in range(len(leaves))
    ]
    # The differences' rounding error is about 1e-9 of the largest derivative
    # here, so derivatives smaller than 1e-6 of it are compared at that level.
    _assert_close(reverse, np.asarray(central), rtol=1e-5, floor=1e-6)
