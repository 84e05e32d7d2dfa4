"""The rolled `t1_clip_floor` of `frictionjax.diffrax_fixes`: the same value
as diffrax's 100 unrolled `prevbefore` calls for every kind of `t1`, the same
solutions, a smaller program, and diffrax left as installed where asked."""

import inspect

import diffrax
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from diffrax import _integrate

import frictionjax as fj
from frictionjax import diffrax_fixes

# Positive and negative, normal, subnormal and zero, small and huge: the
# `prevbefore` chain crosses zero from the smallest of them.
T1_VALUES = [3.0, 1.0, -2.5, 0.0, 1e-310, 5e-324, -1e-310, 2.2e-306, 1e300, -1e300]


@jax.jit
def _unrolled(t1):
    out = t1
    for _ in range(100):
        out = eqxi.prevbefore(out)
    return out


@jax.jit
def _rolled(t1):
    return jax.lax.fori_loop(0, 100, lambda _, x: eqxi.prevbefore(x), t1)


@pytest.mark.parametrize("t1", T1_VALUES)
def test_rolled_floor_is_the_unrolled_floor_bit_for_bit(t1):
    t1 = jnp.asarray(t1)
    unrolled, rolled = np.asarray(_unrolled(t1)), np.asarray(_rolled(t1))
    assert unrolled.view(np.int64) == rolled.view(np.int64), (t1, unrolled, rolled)
    assert unrolled < t1 or (t1 == 0 and unrolled < 0)


def _has_unrolled_form() -> bool:
    source = inspect.getsource(diffrax_fixes._ORIGINAL_LOOP or _integrate.loop)
    return diffrax_fixes.UNROLLED in source


def test_the_fix_applies_to_the_installed_diffrax():
    if not _has_unrolled_form():
        pytest.skip(f"diffrax {diffrax.__version__}: loop no longer unrolls")
    assert diffrax_fixes.roll_t1_clip_floor()
    assert _integrate.loop is not diffrax_fixes._ORIGINAL_LOOP
    assert _integrate.loop.__globals__ is _integrate.__dict__
    assert diffrax_fixes.roll_t1_clip_floor()  # twice changes nothing


def _decay_end(t1):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: -y),
        fj.SolverConfig().solver,
        0.0,
        t1,
        None,
        jnp.asarray([1.0, 2.0]),
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-8),
    )
    return sol.ys[-1]


def _hlo_instructions(fn, *args) -> int:
    text = jax.jit(fn).lower(*args).compiler_ir("hlo").as_hlo_text()
    return sum(" = " in line for line in text.splitlines())


def test_same_solutions_and_a_smaller_program():
    """A solve with a traced `t1` (as a fit's window end is) and the
    linkage's `simulate`: identical results with diffrax's own loop and
    with the rolled one, and at least 1,000 fewer HLO instructions."""
    if not _has_unrolled_form():
        pytest.skip(f"diffrax {diffrax.__version__}: loop no longer unrolls")
    system = fj.Linkage(
        friction=fj.LuGre.from_damping_ratio(0.5), forcing=fj.LinearRelease(0.3)
    )
    results = {}
    try:
        for rolled in (False, True):
            diffrax_fixes.restore_diffrax()
            if rolled:
                assert diffrax_fixes.roll_t1_clip_floor()
            jax.clear_caches()  # diffeqsolve keeps its traced program
            results[rolled] = (
                np.asarray(jax.jit(_decay_end)(jnp.asarray(1.7))),
                np.asarray(fj.simulate(system, 1.0).x),
                _hlo_instructions(_decay_end, jnp.asarray(1.7)),
            )
    finally:
        diffrax_fixes.roll_t1_clip_floor()
    (end0, x0, size0), (end1, x1, size1) = results[False], results[True]
    np.testing.assert_array_equal(end1, end0)
    np.testing.assert_allclose(end1, np.exp(-1.7) * np.asarray([1.0, 2.0]), rtol=1e-7)
    np.testing.assert_array_equal(x1, x0)
    assert size1 <= size0 - 1000, (size0, size1)


def test_the_opt_out_keeps_diffrax_as_installed(monkeypatch):
    if not _has_unrolled_form():
        pytest.skip(f"diffrax {diffrax.__version__}: loop no longer unrolls")
    assert diffrax_fixes.roll_t1_clip_floor()
    original = diffrax_fixes._ORIGINAL_LOOP
    try:
        diffrax_fixes.restore_diffrax()
        monkeypatch.setenv(diffrax_fixes.OPT_OUT_ENV, "off")
        assert not diffrax_fixes.roll_t1_clip_floor()
        assert _integrate.loop is original
    finally:
        monkeypatch.delenv(diffrax_fixes.OPT_OUT_ENV)
        assert diffrax_fixes.roll_t1_clip_floor()
