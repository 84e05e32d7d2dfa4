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
import hashlib
import importlib.metadata
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
from jax import export

_PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix")


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-1 of this package's Python source and its key dependencies' versions."""
    digest = hashlib.sha1()
    root = Path(__file__).resolve().parent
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


def _folder() -> Path | None:
    base = jax.config.jax_compilation_cache_dir
    return Path(base) / "frictionjax-exported" if base else None


def compile_flat(
    name: str, fn: Callable, args: Sequence[jax.Array], key: str
) -> Callable:
    """Compile `fn(*args)` (a function of arrays only), through a stored
    `jax.export` artifact where the persistent cache is on.

    Args:
        name: a label for the file name.
        fn: the function; `key` must determine it completely together with
            the shapes, dtypes and shardings of `args`.
        args: example arguments (arrays, possibly sharded).
        key: text naming everything else the program depends on (static
            configuration, tree structure).

    Returns:
        The compiled callable, taking arguments like `args`.
    """
    folder = _folder()
    if folder is None or not _can_serialize():
        return jax.jit(fn).lower(*args).compile()
    signature = [
        (tuple(a.shape), str(a.dtype), str(getattr(a, "sharding", None))) for a in args
    ]
    text = "\n".join(
        [name, key, repr(signature), jax.default_backend(), source_digest()]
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
            # e.g. equinox's runtime checks as host callbacks (EQX_ON_ERROR
            # other than nan), which jax.export cannot serialize
            return jax.jit(fn).lower(*args).compile()
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(exported.serialize())
            tmp.replace(path)
        except OSError:
            pass  # a read-only cache only costs the next start its tracing
    return jax.jit(exported.call).lower(*args).compile()
