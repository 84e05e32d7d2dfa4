"""XLA compiler options for the programs whose compilation is most of a
user's wait: one `simulate`, and a fit's loss and Gauss-Newton evaluations.

XLA's CPU backend generates the code of its fused kernels, by default, with
its MLIR "fusion emitters". On those programs (thousands of small scalar
operations inside a solver's while loop) the older elemental emitters,
`xla_cpu_use_fusion_emitters=False`, compile faster (one `simulate`: a fifth
less time in XLA; every program of a fit: a third less) and run about as
fast (`benchmarks/compile_time.py`; benchmarks/README.md, "Compilation").
The batched sweep is the other way round: its fused loop over 24 lanes runs
about a third slower with the older emitters, so sweeps, and every other
program, keep XLA's default.

The option is given per program (`jax.jit(..., compiler_options=...)`), not
through `XLA_FLAGS`: XLA refuses an option it does not know with an error
that can be caught (it ends the process on an unknown flag), and nothing
else a user compiles in the process changes. It is used only

- on the CPU backend;
- where the installed jaxlib accepts it (checked once, by compiling a
  one-operation program with it);
- where `XLA_FLAGS` does not mention it (a user's own choice is kept);
- and not where `FRICTIONJAX_XLA_OPTIONS=off`.

The option changes how XLA generates code, not what it computes: results
agree with the default emitters to rounding (`tests/test_xla_settings.py`).
"""

import functools
import os

FUSION_EMITTERS_OPTION = "xla_cpu_use_fusion_emitters"

#: Set to "off" to compile every program with XLA's defaults.
OPT_OUT_ENV = "FRICTIONJAX_XLA_OPTIONS"


def wanted_options(environ: dict, backend: str) -> dict:
    """The options `compile_time_options` would try, for an environment and
    a JAX backend name, before checking that jaxlib accepts them."""
    if environ.get(OPT_OUT_ENV, "").strip().lower() == "off":
        return {}
    if FUSION_EMITTERS_OPTION in environ.get("XLA_FLAGS", ""):
        return {}
    if backend != "cpu":
        return {}
    return {FUSION_EMITTERS_OPTION: False}


@functools.cache
def compile_time_options() -> dict:
    """Compiler options (`jax.jit(compiler_options=...)`) for programs whose
    compilation takes longer than their run: `{}` where none apply (see the
    module's docstring).

    The first call creates JAX's backend and compiles a one-operation
    program, so call it only where a compilation is about to happen anyway
    (after `enable_compilation_cache`, where that is wanted)."""
    import jax

    options = wanted_options(os.environ, jax.default_backend())
    if not options:
        return {}
    try:
        jax.jit(lambda x: x + 1).lower(1.0).compile(compiler_options=options)
    except Exception:  # an older or newer jaxlib without the option
        return {}
    return dict(options)


def at_top_level() -> bool:
    """Whether JAX is not tracing (no jit, grad or vmap around the caller),
    where a program may carry its own compiler options. `False` where this
    JAX does not say (its trace context is not public API)."""
    try:
        from jax._src import core

        return bool(core.trace_ctx.is_top_level())
    except (ImportError, AttributeError):
        return False
