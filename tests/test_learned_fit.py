"""Fitting the flexible laws (`identification.learned`): exact reverse-mode
gradients for every array parameter, and a record that the exponential
Stribeck form cannot fit, fitted by the spline law to the noise level."""

from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import frictionjax as fj
from identification.experiments import INITIAL_VALUES, Experiment, Record
from identification.learned import (
    LearnedObjective,
    constrained,
    roughness,
    unconstrained,
)
from identification.model import make_batches


class Parallel(fj.AbstractFriction):
    """Friction laws acting side by side; the state is theirs, concatenated."""

    laws: tuple

    @property
    def state_size(self) -> int:
        return sum(law.state_size for law in self.laws)

    def _parts(self):
        start = 0
        for law in self.laws:
            yield law, slice(start, start + law.state_size)
            start += law.state_size

    def force(self, v, z):
        return sum(law.force(v, z[part]) for law, part in self._parts())

    def state_rhs(self, v, z):
        return jnp.concatenate(
            [law.state_rhs(v, z[part]) for law, part in self._parts()]
        )

    def state_scale(self):
        return jnp.concatenate([law.state_scale() for law in self.laws])


def _experiment(name, **fields):
    base = dict(
        system="linkage",
        model="lugre",
        data=Path("unused.csv"),
        release_time=0.1,
        profile="linear",
        speed=None,
        noise_sd=1e-6,
    )
    return Experiment(name=name, **(base | fields))


def test_coordinates_round_trip_and_the_penalties():
    law = fj.GreyBoxLuGre()
    u = unconstrained(law, ("Fc", "correction"))
    assert float(u["Fc"]) == pytest.approx(np.log(float(law.Fc)))
    back = constrained(law, u)
    assert eqx.tree_equal(
        eqx.filter(back, eqx.is_inexact_array), eqx.filter(law, eqx.is_inexact_array)
    )
    weights = sum(float(jnp.sum(layer.weight**2)) for layer in law.correction.layers)
    assert float(roughness(law)) == pytest.approx(weights)
    # Knot values on a straight line have no roughness; a kink has.
    straight = fj.SplineLuGre(Fc=1.0, increments=np.full(7, 0.2))
    assert float(roughness(straight)) == pytest.approx(0.0, abs=1e-28)
    assert float(roughness(fj.SplineLuGre())) > 0


def test_reverse_mode_equals_forward_mode_for_every_array_parameter():
    """The three flexible laws side by side on the linkage (0.3 s, the
    release and the first swing); gradient of the fit's objective with
    respect to every entry of every array and network field and the floors,
    reverse mode (the fit's) against forward mode."""
    laws = (
        fj.SplineLuGre(sigma0=5e4),
        fj.AsymmetricSplineLuGre(sigma0=5e4),
        fj.GreyBoxLuGre(sigma0=5e4),
    )
    law = Parallel(laws=laws)
    truth = fj.simulate(
        fj.Linkage(friction=fj.LuGre(Fs=2.0), forcing=fj.LinearRelease(0.1)),
        duration=0.3,
        dt=0.02,
    )
    batches = make_batches(
        [_experiment("release")],
        [Record(t=np.asarray(truth.ts), x=np.asarray(truth.x))],
        INITIAL_VALUES,
    )
    reverse = LearnedObjective(
        batches=batches,
        law=law,
        solver=fj.default_solver(1e-8),
        regularization=1e-3,
        holdout=0.25,
    )
    forward = eqx.tree_at(lambda o: o.adjoint, reverse, diffrax.ForwardMode())
    u = unconstrained(law, ("laws",))
    # Off the start, so that every weight of the network has a gradient.
    u = jax.tree.map(
        lambda a: a + 0.1 * jnp.cos(jnp.arange(a.size, dtype=float)).reshape(a.shape), u
    )
    t_end = jnp.asarray(0.3)

    @eqx.filter_jit
    def gradient(objective, u, derivative):
        return derivative(lambda params: objective.loss(params, t_end))(u)

    g_reverse = gradient(reverse, u, jax.grad)
    g_forward = gradient(forward, u, jax.jacfwd)

    def flat(tree):
        return np.concatenate([np.ravel(leaf) for leaf in jax.tree.leaves(tree)])

    a, b = flat(g_reverse), flat(g_forward)
    # 3 + 1 + 7 (spline), 3 + 2 + 14 (asymmetric), 6 + 33 (grey box)
    assert a.size == 69
    assert np.all(np.isfinite(a)) and np.count_nonzero(b) > 60
    error = np.abs(a - b) / np.maximum(np.abs(b), 1e-9 * np.max(np.abs(b)))
    assert np.max(error) < 1e-8, f"worst relative difference {np.max(error):.3g}"
