"""The rolled `t1_clip_floor` of `frictionjax.diffrax_fixes`: the same value
as diffrax's 100 unrolled `prevbefore` calls for every kind of `t1`, the same
solutions, a smaller program, and diffrax left as installed where asked."""

import inspect
import textwrap

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from diffrax import _integrate

import frictionjax as fj
from frictionjax import diffrax_fixes

# Positive and negative, normal, subnormal and zero, small and huge, and
# the edges: within 100 steps of the smallest normal, of the largest finite
# number, infinities and NaN (where the bits are not stepped).
_TINY, _MAX = float(np.finfo(np.float64).tiny), float(np.finfo(np.float64).max)
T1_VALUES = [
    3.0, 1.0, -2.5, 0.0, -0.0, 1e-310, 5e-324, -1e-310, 2.2e-306, 1e300, -1e300,
    _TINY, -_TINY, _TINY * (1 + 2e-14), _TINY * (1 + 3e-14), _MAX, -_MAX,
    np.nextafter(-_MAX, 0.0), np.inf, -np.inf, np.nan,
]  # fmt: skip


def _run_lines(lines: str, t1):
    """`t1_clip_floor` as the given lines of `loop` compute it, run in a
    copy of diffrax's module namespace."""
    namespace = dict(vars(_integrate), t1=t1)
    exec(textwrap.dedent(lines), namespace)
    return namespace["t1_clip_floor"]


_unrolled = jax.jit(lambda t1: _run_lines(diffrax_fixes.UNROLLED, t1))
_rolled = jax.jit(lambda t1: _run_lines(diffrax_fixes.ROLLED, t1))


@pytest.mark.parametrize("t1", T1_VALUES)
def test_rolled_floor_is_the_unrolled_floor_bit_for_bit(t1):
    t1 = jnp.asarray(t1)
    unrolled, rolled = np.asarray(_unrolled(t1)), np.asarray(_rolled(t1))
    assert unrolled.view(np.int64) == rolled.view(np.int64), (t1, unrolled, rolled)


def test_rolled_floor_of_a_batch_and_in_single_precision():
    """Under `vmap` (normal and special values in one batch) and for
    float32 times."""
    batch = jnp.asarray(T1_VALUES)
    unrolled = np.asarray(jax.vmap(_unrolled)(batch))
    rolled = np.asarray(jax.vmap(_rolled)(batch))
    np.testing.assert_array_equal(rolled.view(np.int64), unrolled.view(np.int64))
    single = jnp.asarray([3.0, -2.5, 0.0, 1e-40, 1e38, np.inf], dtype=jnp.float32)
    unrolled, rolled = jax.vmap(_unrolled)(single), jax.vmap(_rolled)(single)
    assert rolled.dtype == jnp.float32
    np.testing.assert_array_equal(
        np.asarray(rolled).view(np.int32), np.asarray(unrolled).view(np.int32)
    )


def _has_unrolled_form() -> bool:
    source = inspect.getsource(diffrax_fixes._ORIGINAL_LOOP or _integrate.loop)
    return diffrax_fixes.UNROLLED in source


skip_if_opted_out = pytest.mark.skipif(
    diffrax_fixes.opted_out(), reason=f"{diffrax_fixes.OPT_OUT_ENV}=off"
)


@skip_if_opted_out
def test_the_fix_applies_to_the_installed_diffrax():
    if not _has_unrolled_form():
        pytest.skip(f"diffrax {diffrax.__version__}: loop no longer unrolls")
    assert diffrax_fixes.roll_t1_clip_floor()
    assert _integrate.loop is not diffrax_fixes._ORIGINAL_LOOP
    assert _integrate.loop.__globals__ is _integrate.__dict__
    assert diffrax_fixes.roll_t1_clip_floor()  # twice changes nothing


def _decay_end(t1, adjoint=diffrax.RecursiveCheckpointAdjoint()):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: -y),
        fj.SolverConfig().solver,
        0.0,
        t1,
        None,
        jnp.asarray([1.0, 2.0]),
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-8),
        adjoint=adjoint,
    )
    return sol.ys[-1]


def _hlo_instructions(fn, *args) -> int:
    text = jax.jit(fn).lower(*args).compiler_ir("hlo").as_hlo_text()
    return sum(" = " in line for line in text.splitlines())


@skip_if_opted_out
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
            # `simulate` inside a jit: not a stored program, which would
            # have been traced once for both
            results[rolled] = (
                np.asarray(jax.jit(_decay_end)(jnp.asarray(1.7))),
                np.asarray(jax.jit(lambda s: fj.simulate(s, 1.0).x)(system)),
                _hlo_instructions(_decay_end, jnp.asarray(1.7)),
            )
    finally:
        diffrax_fixes.roll_t1_clip_floor()
    (end0, x0, size0), (end1, x1, size1) = results[False], results[True]
    np.testing.assert_array_equal(end1, end0)
    np.testing.assert_allclose(end1, np.exp(-1.7) * np.asarray([1.0, 2.0]), rtol=1e-7)
    np.testing.assert_array_equal(x1, x0)
    assert size1 <= size0 - 1000, (size0, size1)


@skip_if_opted_out
def test_both_modes_differentiate_through_the_end_time():
    """Through the rolled loop, forward and reverse mode give d/dt1 of
    exp(-t1) y0."""
    assert diffrax_fixes.roll_t1_clip_floor()
    exact = -np.exp(-1.7) * np.asarray([1.0, 2.0])
    forward = jax.jacfwd(lambda t1: _decay_end(t1, diffrax.ForwardMode()))(
        jnp.asarray(1.7)
    )
    reverse = jax.jacrev(_decay_end)(jnp.asarray(1.7))
    np.testing.assert_allclose(forward, exact, rtol=1e-6)
    np.testing.assert_allclose(reverse, exact, rtol=1e-6)


@skip_if_opted_out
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
        assert diffrax_fixes.state() == "as installed"
    finally:
        monkeypatch.delenv(diffrax_fixes.OPT_OUT_ENV)
        assert diffrax_fixes.roll_t1_clip_floor()
    assert diffrax_fixes.state() == "rolled"
