"""Stored traced programs (`frictionjax.programs`): written where the
persistent cache is on, loaded instead of tracing, and ignored when damaged;
the programs kept in memory, and their release."""

import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import frictionjax as fj
from frictionjax import programs as _exported
from frictionjax.programs import ProgramCache


@pytest.fixture
def cache_dir(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    yield tmp_path
    jax.config.update("jax_compilation_cache_dir", before)


def test_program_is_stored_then_loaded_instead_of_traced(cache_dir):
    x = jnp.linspace(0.0, 1.0, 5)
    first = _exported.compile_flat("t", lambda a: jnp.sin(a) * 2.0, [x], key="k")
    files = list((cache_dir / "frictionjax-exported").glob("t-*.jaxexport"))
    assert len(files) == 1
    # Same name, key and shapes: the stored program runs, not this function.
    second = _exported.compile_flat("t", lambda a: a * 0.0, [x], key="k")
    np.testing.assert_array_equal(np.asarray(second(x)), np.asarray(first(x)))
    # Another key is another program.
    third = _exported.compile_flat("t", lambda a: a * 0.0, [x], key="other")
    np.testing.assert_array_equal(np.asarray(third(x)), np.zeros(5))


def test_several_programs_compile_together_each_stored(cache_dir):
    # `compile_trees`: lowered one after another, compiled in threads; each
    # result in its request's place, each program stored under its own key
    x = jnp.linspace(0.0, 1.0, 4)
    requests = [
        _exported.TreeProgram(
            "many", lambda a, k=k: (jnp.cos(a[0]) * k, a[1]), ((x, k),), f"k{k}"
        )
        for k in range(3)
    ]
    made = _exported.compile_trees(requests)
    for k, program in enumerate(made):
        value, passed = program((x + 1.0, k))
        np.testing.assert_allclose(np.asarray(value), np.cos(np.asarray(x) + 1.0) * k)
        assert passed == k
    assert len(list((cache_dir / "frictionjax-exported").glob("many-*.jaxexport"))) == 3


def test_damaged_artifact_is_ignored_and_replaced(cache_dir):
    x = jnp.arange(3.0)
    _exported.compile_flat("d", lambda a: a + 1.0, [x], key="k")
    (path,) = (cache_dir / "frictionjax-exported").glob("d-*.jaxexport")
    path.write_bytes(b"not a program")
    again = _exported.compile_flat("d", lambda a: a + 1.0, [x], key="k")
    np.testing.assert_array_equal(np.asarray(again(x)), np.asarray(x) + 1.0)
    assert path.read_bytes() != b"not a program"


def test_without_the_persistent_cache_nothing_is_written(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        x = jnp.ones(2)
        out = _exported.compile_flat("n", lambda a: 3.0 * a, [x], key="k")(x)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    np.testing.assert_array_equal(np.asarray(out), [3.0, 3.0])
    assert not (tmp_path / "frictionjax-exported").exists()


def test_tree_program_keys_static_fields_and_takes_new_values(cache_dir):
    """`compile_tree`: arrays of the Modules are arguments (new values, same
    program), static fields are part of the program (another value, another
    stored program)."""
    import equinox as eqx

    class Scaled(eqx.Module):
        weight: jax.Array
        power: int = eqx.field(static=True)

    def f(m, x):
        return m.weight * x**m.power

    x = jnp.arange(4.0)
    square = _exported.compile_tree("s", f, (Scaled(jnp.asarray(2.0), 2), x))
    np.testing.assert_array_equal(
        np.asarray(square(Scaled(jnp.asarray(3.0), 2), x)), 3.0 * np.arange(4.0) ** 2
    )
    cube = _exported.compile_tree("s", f, (Scaled(jnp.asarray(2.0), 3), x))
    np.testing.assert_array_equal(
        np.asarray(cube(Scaled(jnp.asarray(1.0), 3), x)), np.arange(4.0) ** 3
    )
    assert len(list((cache_dir / "frictionjax-exported").glob("s-*.jaxexport"))) == 2


def _memory_mappings() -> int:
    with open(f"/proc/{os.getpid()}/maps") as maps:
        return sum(1 for _ in maps)


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="Linux only")
def test_clear_caches_releases_the_programs_and_their_memory_mappings():
    kept = ProgramCache(4)
    built = []
    program = kept.get("a", lambda: built.append(1) or (lambda: 1))
    assert kept.get("a", lambda: built.append(2)) is program and built == [1]
    # The mappings of a simulation's executables go with JAX's caches.
    fj.clear_caches()
    before = _memory_mappings()
    fj.simulate(fj.Linkage(), duration=0.05).x.block_until_ready()
    compiled = _memory_mappings()
    fj.clear_caches()
    assert "a" not in kept
    released = _memory_mappings()
    assert compiled - before > 50, (before, compiled)
    assert released - before < 0.5 * (compiled - before), (before, compiled, released)


def test_a_key_with_a_memory_address_is_compiled_without_storing(cache_dir):
    def scale(a):
        return 2.0 * a

    key = repr(scale)  # "<function ... at 0x...>": another process, another object
    assert not _exported.faithful_key(key)
    x = jnp.ones(3)
    out = _exported.compile_flat("m", scale, [x], key=key)(x)
    np.testing.assert_array_equal(np.asarray(out), [2.0, 2.0, 2.0])
    assert not list((cache_dir / "frictionjax-exported").glob("m-*.jaxexport"))


def test_a_simulation_is_stored_and_a_later_process_runs_it_untraced(
    cache_dir, monkeypatch
):
    """Where programs are stored, `simulate` keeps its traced program; with
    the process's programs dropped (as in a new process) and the solver made
    untraceable, the same simulation still runs: from the stored program."""
    import sys

    simulate_module = sys.modules["frictionjax.simulate"]  # not the function

    assert _exported.stores_programs()  # the suite runs with EQX_ON_ERROR=nan
    system = fj.Linkage(forcing=fj.LinearRelease(0.4))
    first = fj.simulate(system, duration=0.3)
    assert list((cache_dir / "frictionjax-exported").glob("simulate-*.jaxexport"))
    fj.clear_caches()

    def untraceable(*args):
        raise AssertionError("traced again")

    monkeypatch.setattr(simulate_module, "_solve", untraceable)
    other = eqx.tree_at(lambda s: s.forcing.release_time, system, 0.2)
    again = fj.simulate(system, duration=0.3)
    changed = fj.simulate(other, duration=0.3)
    for name in ("ys", "input_force", "friction_force", "steps", "result"):
        np.testing.assert_array_equal(
            np.asarray(getattr(again, name)), np.asarray(getattr(first, name))
        )
    assert again.dofs == first.dofs
    # the stored program takes new values: an earlier release moves sooner
    assert float(changed.x[100]) != float(first.x[100])
    # and another horizon is another program, traced (here: refused)
    with pytest.raises(AssertionError, match="traced again"):
        fj.simulate(system, duration=0.31)
