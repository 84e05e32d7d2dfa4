"""A fix, applied at import, for one part of diffrax that makes every
solve's program larger than it needs to be.

`diffrax.diffeqsolve`'s loop (`diffrax._integrate.loop`, diffrax 0.7.2 and
its main branch of 2026) computes the threshold at which a step is rounded
to `t1`, `t1` less 100 units in the last place, by calling
`equinox.internal.prevbefore` 100 times in a Python loop. Each call traces
a `nextafter` (which XLA expands to 16 integer and select operations) and a
`where`, so every solve carries about 1,600 HLO instructions for one
scalar. They are a third of the instructions of one `simulate` of the
linkage before XLA folds them (`t1` a constant) and one seventh of a fit's
Jacobian program after optimisation (`t1` traced: the continuation's window
end), and XLA's CPU backend compiles at about a millisecond an instruction.

`roll_t1_clip_floor` rewrites those lines as one `jax.lax.fori_loop` of the
same 100 `prevbefore` calls: the same value bit for bit, for every `t1`
(`tests/test_diffrax_fixes.py`), differentiable in both modes, and no
slower to run (one `simulate` of the linkage, pinned: 11.4-11.7 ms against
11.6-16.5 ms with diffrax's loop, best of 30 calls in three rounds). It
rewrites `loop`'s own source, only where that source holds the three lines
exactly as diffrax 0.7.2 writes them, and leaves diffrax untouched
otherwise (a later diffrax that changed them, or fixed them). Set
`FRICTIONJAX_DIFFRAX_FIXES=off` to keep diffrax as installed.

The text for diffrax's issue tracker: "`loop` unrolls 100
`eqxi.prevbefore` calls to compute `t1_clip_floor`, ~1,600 HLO ops per
`diffeqsolve` (16 per `nextafter` expansion); a `lax.fori_loop` over the
same call gives the identical value in ~20 ops and cut XLA's CPU compile
time of a small stiff solve by about a quarter."
"""

import inspect
import os
import textwrap

#: Set to "off" to leave diffrax as installed.
OPT_OUT_ENV = "FRICTIONJAX_DIFFRAX_FIXES"

UNROLLED = """\
    t1_clip_floor = t1
    for _ in range(100):
        t1_clip_floor = eqxi.prevbefore(t1_clip_floor)
"""

ROLLED = """\
    t1_clip_floor = jax.lax.fori_loop(
        0, 100, lambda _, x: eqxi.prevbefore(x), jnp.asarray(t1)
    )
"""


#: diffrax's own `loop`, kept where `roll_t1_clip_floor` replaced it.
_ORIGINAL_LOOP = None


def roll_t1_clip_floor() -> bool:
    """Replace `diffrax._integrate.loop` by the same function with its 100
    unrolled `prevbefore` calls rolled into one `fori_loop` (see the
    module's docstring). Returns whether `loop` is now the rolled one;
    False where the opt-out is set or diffrax's source differs from the
    form this fix knows. Applying it twice changes nothing."""
    global _ORIGINAL_LOOP
    from diffrax import _integrate

    if _ORIGINAL_LOOP is not None:
        return _is_rolled()
    if opted_out():
        return False
    try:
        source = inspect.getsource(_integrate.loop)
    except (OSError, TypeError):
        return False
    if source.count(UNROLLED) != 1 or not source.startswith("def loop("):
        return False
    # Blank lines in front keep the line numbers of diffrax's file (ROLLED
    # has as many lines as UNROLLED), for tracebacks and HLO metadata.
    padding = "\n" * (_integrate.loop.__code__.co_firstlineno - 1)
    code = compile(
        padding + textwrap.dedent(source.replace(UNROLLED, ROLLED)),
        _integrate.__file__,
        "exec",
    )
    # Defined with diffrax's module globals, as the original is.
    defined: dict = {}
    exec(code, _integrate.__dict__, defined)
    rolled = defined["loop"]
    rolled.__doc__ = _integrate.loop.__doc__
    _ORIGINAL_LOOP = _integrate.loop
    _integrate.loop = rolled
    return True


def opted_out() -> bool:
    """Whether `FRICTIONJAX_DIFFRAX_FIXES=off` asks to keep diffrax as
    installed."""
    return os.environ.get(OPT_OUT_ENV, "").strip().lower() == "off"


def state() -> str:
    """`"rolled"` where diffrax's `loop` is the rolled one, else `"as
    installed"`: part of a stored program's key
    (`frictionjax.programs.lower_flat`)."""
    return "rolled" if _is_rolled() else "as installed"


def _is_rolled() -> bool:
    from diffrax import _integrate

    return _ORIGINAL_LOOP is not None and _integrate.loop is not _ORIGINAL_LOOP


def restore_diffrax() -> None:
    """Put diffrax's own `loop` back (for comparisons; the fix is otherwise
    kept for the process)."""
    global _ORIGINAL_LOOP
    from diffrax import _integrate

    if _ORIGINAL_LOOP is not None:
        _integrate.loop = _ORIGINAL_LOOP
        _ORIGINAL_LOOP = None
