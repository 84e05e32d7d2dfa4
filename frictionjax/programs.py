"""Traced programs kept on disk, so a warm start skips Python tracing.

JAX's persistent compilation cache skips XLA compilation, but each new
process still traces the solver in Python before it can look the program up:
for the chapter sweep that is about 4 s of a 7 s warm start. Where the
persistent cache is on (`jax_compilation_cache_dir` set, as every
`frictionjax` command does), `compile_flat` also stores the traced program as
a `jax.export` artifact next to it, keyed by the program's name, the shapes
and static configuration of its inputs, the device count, and a digest of this
package's source and the JAX/diffrax/equinox versions; a later process loads
it instead of tracing. A stale or unreadable artifact is ignored and
replaced.
"""

import functools
import gc
import hashlib
import importlib.metadata
import os
import weakref
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx
import jax
from jax import export

from . import diffrax_fixes

_PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix")


@functools.lru_cache(maxsize=4)
def source_digest(root: Path | None = None) -> str:
    """SHA-1 of the Python source under `root` (default: this package) and
    the key dependencies' versions. A package that stores programs of its
    own functions (`compile_tree`) puts its digest into their key."""
    digest = hashlib.sha1()
    root = Path(__file__).resolve().parent if root is None else Path(root)
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    for name in _PACKAGES:
        try:
            digest.update(f"{name}={importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"{name}=none".encode())
    return digest.hexdigest()


@functools.lru_cache(maxsize=1)
def _can_serialize() -> bool:
    """jax.export serializes with `flatbuffers` (a dependency of this package)."""
    try:
        import flatbuffers  # noqa: F401
    except ImportError:
        return False
    return True


def stores_programs() -> bool:
    """Whether `compile_flat` stores and loads traced programs in this
    process: the persistent cache is on, `jax.export` can serialize, and
    equinox's runtime checks return NaN (`EQX_ON_ERROR=nan`, as every
    `frictionjax` command sets it). Otherwise they are host callbacks, which
    `jax.export` cannot store (an attempt would trace the program twice),
    and a program stored by a process with NaN checks would run without the
    checks this process asked for."""
    try:
        from equinox._config import EQX_ON_ERROR
    except ImportError:  # another equinox layout: what it read at import
        EQX_ON_ERROR = os.environ.get("EQX_ON_ERROR", "raise")
    return _folder() is not None and _can_serialize() and EQX_ON_ERROR == "nan"


def faithful_key(text: str) -> bool:
    """Whether `text` (reprs of a program's static configuration) names it
    across processes: a function's or a plain object's repr carries its
    memory address, which another process may give to something else."""
    return " at 0x" not in text


def _folder() -> Path | None:
    base = jax.config.jax_compilation_cache_dir
    return Path(base) / "frictionjax-exported" if base else None


def lower_flat(
    name: str,
    fn: Callable,
    args: Sequence[jax.Array],
    key: str,
) -> jax.stages.Lowered:
    """`fn(*args)` (a function of arrays only) lowered for compilation,
    through a stored `jax.export` artifact where the persistent cache is on:
    `compile_flat` without its last step, for callers that compile several
    programs at once (`compile_trees`).

    Args:
        name: a label for the file name.
        fn: the function; `key` must determine it completely together with
            the shapes, dtypes and shardings of `args`.
        args: example arguments (arrays, possibly sharded).
        key: text naming everything else the program depends on (static
            configuration, tree structure); a key with a memory address in
            it (`faithful_key`) lowers without storing.
    """
    if not stores_programs() or not faithful_key(key):
        return jax.jit(fn).lower(*args)
    folder = _folder()
    signature = [
        (tuple(a.shape), str(a.dtype), str(getattr(a, "sharding", None))) for a in args
    ]
    # (whether diffrax's loop is rolled: the digest is kept per process,
    # the fix may be applied after it was taken)
    text = "\n".join(
        [
            name,
            key,
            repr(signature),
            jax.default_backend(),
            source_digest(),
            diffrax_fixes.state(),
        ]
    )
    path = folder / f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:24]}.jaxexport"
    exported = None
    if path.exists():
        try:
            exported = export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # a stale or damaged artifact: trace again
            exported = None
    if exported is None:
        try:
            exported = export.export(jax.jit(fn))(*args)
        except NotImplementedError:
            # a host callback of the program's own (jax.debug.print, a
            # pure_callback), which jax.export cannot serialize
            return jax.jit(fn).lower(*args)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(exported.serialize())
            tmp.replace(path)
        except OSError:
            pass  # a read-only cache only costs the next start its tracing
    return jax.jit(exported.call).lower(*args)


def compile_flat(
    name: str,
    fn: Callable,
    args: Sequence[jax.Array],
    key: str,
    compiler_options: dict | None = None,
) -> Callable:
    """Compile `fn(*args)` (a function of arrays only), through a stored
    `jax.export` artifact where the persistent cache is on (`lower_flat`,
    compiled).

    Args:
        name, fn, args, key: as `lower_flat` takes them.
        compiler_options: XLA options for this program's compilation
            (`jax.stages.Lowered.compile`); they do not change the stored
            artifact, which is the program before XLA compiles it.

    Returns:
        The compiled callable, taking arguments like `args`.
    """
    return lower_flat(name, fn, args, key).compile(compiler_options)


def _value_key(value) -> tuple:
    """A non-array leaf as a key: its type and value, and for a float its
    `repr` too (0.0 and -0.0 are equal, and compile differently)."""
    if isinstance(value, float):
        return (float, value, repr(value))
    return (type(value), value)


def tree_key(args) -> Hashable | None:
    """What a program of the PyTree `args` compiles anew for, as
    `compile_trees` makes it: the tree structure (static fields included),
    the array leaves' shapes, dtypes and weak types, and the other leaves'
    types and values (they are part of the program). Hashed, not printed:
    it is made at every call of a kept program (printing a fit problem's
    Modules took 6-17 ms). `None` where a leaf or static field does not
    hash."""
    leaves, structure = jax.tree.flatten(args)
    key = (
        structure,
        tuple(
            (tuple(leaf.shape), leaf.dtype, getattr(leaf, "weak_type", False))
            if eqx.is_array(leaf)
            else _value_key(leaf)
            for leaf in leaves
        ),
    )
    try:
        hash(key)
    except TypeError:
        return None
    return key


@dataclass(frozen=True)
class TreeProgram:
    """One program for `compile_trees`: `fn(*args)` of PyTrees.

    Attributes:
        name: a label for the stored file's name.
        fn: the function, called as `fn(*args)`.
        args: example arguments; their array leaves become the program's
            arguments, everything else (static fields, Python floats held
            static, tree structure) is part of the program and of its key,
            by `repr`. So only pass `args` whose non-array parts are values
            with a faithful `repr` (numbers, strings, tuples, the static
            fields of this package's Modules).
        key: further text the program depends on (e.g. the function's
            module and name).
    """

    name: str
    fn: Callable
    args: tuple
    key: str = ""


def _lowered_tree(request: TreeProgram):
    """`request` lowered (`lower_flat`), and the wrapper that calls its
    compiled form with PyTree arguments."""
    dynamic, static = eqx.partition(request.args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    static_leaves, static_def = jax.tree.flatten(static)
    fn = request.fn

    def flat(*leaves):
        return fn(*eqx.combine(jax.tree.unflatten(treedef, leaves), static))

    lowered = lower_flat(
        request.name,
        flat,
        leaves,
        key="\n".join(
            [request.key, repr(treedef), repr(static_def)]
            + [repr(s) for s in static_leaves]
        ),
    )

    def wrap(program):
        def call(*args):
            return program(*jax.tree.leaves(eqx.filter(args, eqx.is_array)))

        return call

    return lowered, wrap


#: At most this many XLA compilations at once (`compile_trees`): XLA's CPU
#: backend already spreads one compilation over more than one core, and each
#: forward-mode Jacobian of a solve can take a gigabyte or more to compile.
MAX_COMPILE_THREADS = 4


def _usable_cores() -> int:
    """The cores this process may run on (its affinity where the system
    says, else every core)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def compile_trees(
    requests: Sequence[TreeProgram], compiler_options: dict | None = None
) -> list[Callable]:
    """Compile several programs of PyTrees, their XLA compilations at once.

    Tracing and lowering hold Python's lock and run one after another; XLA's
    compilation releases it, so each program compiles in a thread of its
    own as soon as it is lowered, while the next one traces (a fit's normal
    equations, one program per batch of records). A single request compiles
    in the calling thread. JAX settings made with a context manager
    (`with jax.default_device(...)`) do not reach the compiling threads;
    those of `jax.config.update` do.

    Args:
        requests: the programs (`TreeProgram`), at least one.
        compiler_options: XLA options for every compilation.

    Returns:
        One callable per request, in order, taking arguments of the same
        structure as its `args` (new array values, same shapes) and
        returning its `fn`'s result.
    """
    if len(requests) == 1:
        lowered, wrap = _lowered_tree(requests[0])
        return [wrap(lowered.compile(compiler_options))]
    workers = min(len(requests), MAX_COMPILE_THREADS, _usable_cores())
    with ThreadPoolExecutor(max_workers=workers) as pool:
        # each compilation starts as soon as its program is lowered, so it
        # runs while the next one traces
        pending = []
        for request in requests:
            lowered, wrap = _lowered_tree(request)
            pending.append((pool.submit(lowered.compile, compiler_options), wrap))
        return [wrap(future.result()) for future, wrap in pending]


def compile_tree(
    name: str,
    fn: Callable,
    args: tuple,
    key: str = "",
    compiler_options: dict | None = None,
) -> Callable:
    """`compile_flat` for a function of PyTrees (equinox Modules among them):
    one `compile_trees` request (`TreeProgram` says what `args` may hold).

    Args:
        name: a label for the file name.
        fn: the function, called as `fn(*args)`.
        args: example arguments.
        key: further text the program depends on (e.g. the function's
            module and name).
        compiler_options: XLA options for its compilation (`compile_flat`).

    Returns:
        A callable taking arguments of the same structure as `args` (new
        array values, same shapes) and returning `fn`'s result.
    """
    return compile_trees([TreeProgram(name, fn, args, key)], compiler_options)[0]


class ProgramCache:
    """Compiled programs kept in this process, by key: at most `size`, the
    least recently used dropped first. Every instance is emptied by
    `clear_caches`."""

    def __init__(self, size: int):
        self.size = size
        self._programs: dict = {}
        _CACHES.add(self)

    def get(self, key: Hashable, build: Callable[[], Callable]) -> Callable:
        """The program under `key`, made by `build()` if it is not kept (the
        least recently used one dropped where the cache is full)."""
        if key in self._programs:
            self._programs[key] = self._programs.pop(key)
        else:
            if len(self._programs) >= self.size:
                self._programs.pop(next(iter(self._programs)))
            self._programs[key] = build()
        return self._programs[key]

    def __contains__(self, key: Hashable) -> bool:
        return key in self._programs

    def clear(self) -> None:
        """Drop every kept program."""
        self._programs.clear()


_CACHES: "weakref.WeakSet[ProgramCache]" = weakref.WeakSet()


def clear_caches() -> None:
    """Release every compiled program this process holds: this package's
    (the sweep's and the fit's `ProgramCache`s) and JAX's own caches
    (`jax.clear_caches`).

    Each XLA CPU executable holds memory mappings of its machine code (about
    400 for one `simulate`), and Linux allows a process 65,530 by default
    (`vm.max_map_count`): a long session that compiles hundreds of different
    programs runs out of them, and XLA's compiler then crashes the process.
    The next call of anything recompiles it (or loads it from the persistent
    cache)."""
    for cache in list(_CACHES):
        cache.clear()
    jax.clear_caches()
    gc.collect()
