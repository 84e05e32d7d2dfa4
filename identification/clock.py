"""Compilation and run time of a fit's compiled functions, apart; and the
stored programs that let a warm start skip tracing the fit's evaluations."""

import dataclasses
import hashlib
import inspect
import time
from collections.abc import Hashable
from pathlib import Path

import equinox as eqx
import jax

from frictionjax.programs import (
    ProgramCache,
    TreeProgram,
    compile_trees,
    source_digest,
    tree_key,
)
from frictionjax.xla_settings import compile_time_options

from .evaluate import STORED

#: Compiled programs of the fit's stored evaluations (`STORED`) in this
#: process, by function and argument shapes (static fields included), one
#: per part of a problem: a second fit of the same problem shapes compiles
#: nothing, as the jitted functions' own caches did
#: (`frictionjax.clear_caches` empties it). Room for the loss and the
#: Gauss-Newton evaluation of 16 batches at four multiple-shooting window
#: lengths.
_PROGRAMS = ProgramCache(128)

#: Where this package's source lies: its digest keys the stored programs.
_SOURCE = Path(__file__).resolve().parent

#: Packages whose source `frictionjax`'s digest and this one's cover.
_COVERED = ("frictionjax", "identification", "equinox", "jax", "diffrax")


def _module_types(tree) -> set[type]:
    """The classes of every Module in `tree`."""
    found: set[type] = set()

    def walk(node):
        if isinstance(node, eqx.Module):
            found.add(type(node))
            for field in dataclasses.fields(node):
                walk(getattr(node, field.name, None))
        elif isinstance(node, list | tuple):
            for child in node:
                walk(child)
        elif isinstance(node, dict):
            for child in node.values():
                walk(child)

    walk(tree)
    return found


def user_source_digest(tree) -> str:
    """SHA-1 of the source files of the Module classes in `tree` that come
    from outside this project (a user's own system): a stored program of a
    fit through them is stale once they change."""
    digest = hashlib.sha1()
    files = set()
    for cls in _module_types(tree):
        if cls.__module__.split(".")[0] in _COVERED:
            continue
        try:
            files.add(inspect.getsourcefile(cls))
        except TypeError:
            files.add(f"{cls.__module__}.{cls.__qualname__}")
    for name in sorted(f for f in files if f):
        digest.update(name.encode())
        path = Path(name)
        if path.is_file():
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _signature(args) -> tuple:
    """What a jitted function compiles anew for: the arguments' tree
    structure (static fields included) and their leaves' shapes and types."""
    leaves, structure = jax.tree.flatten(args)
    shapes = tuple(
        (getattr(leaf, "shape", None), str(getattr(leaf, "dtype", type(leaf))))
        for leaf in leaves
    )
    return structure, shapes


def program_key(args) -> Hashable:
    """What a stored evaluation compiles anew for
    (`frictionjax.programs.tree_key`); where a static field does not hash,
    its `repr` keys it instead."""
    key = tree_key(args)
    if key is not None:
        return key
    shapes = jax.tree.map(
        lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype) if eqx.is_array(a) else a,
        args,
    )
    return repr(shapes)


class Clock:
    """Compilation and run time of the jitted functions of a fit, apart, and
    how often each ran (`calls`, by function name)."""

    def __init__(self):
        self.seen = set()
        self.compile_s = 0.0
        self.run_s = 0.0
        self.calls: dict = {}

    def timed(self, fn, *args):
        """`fn(*args)`, finished. The fit's evaluations (`STORED`: `loss`,
        `normal_equations`, multiple shooting's and the optax fitters'
        gradient) are compiled ahead of their first call, through
        a stored `jax.export` program where the persistent cache is on, so
        a warm start skips tracing them. For any other `fn`, the first call
        traces and compiles, and a second, identical call splits compilation
        from running (and is not counted in `calls`); so does the first call
        with arguments of other shapes or static fields (multiple shooting's
        shorter windows), which compiles again."""
        if fn in STORED:
            return self.timed_parts(fn, [args])[0]
        name = getattr(fn, "__name__", type(fn).__name__)
        self.calls[name] = self.calls.get(name, 0) + 1
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        first = time.perf_counter() - start
        key = (fn, *_signature(args))
        try:
            hash(key)
        except TypeError:  # a static field that cannot be hashed
            key = (fn,)
        if key in self.seen:
            self.run_s += first
            return out
        self.seen.add(key)
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        second = time.perf_counter() - start
        self.compile_s += max(first - second, 0.0)
        self.run_s += second
        return out

    def timed_parts(self, fn, parts: list) -> list:
        """`[fn(*args) for args in parts]`, finished, for one of the fit's
        stored evaluations (`identification.evaluate.STORED`) over a
        problem's independent parts (`AbstractResidualProblem.parts`): the
        programs not yet made compile side by side (`compile_trees`), and
        every part's program is started before any is waited for, so their
        runs may overlap too. Any other `fn` runs part by part (`timed`)."""
        if fn not in STORED:
            return [self.timed(fn, *args) for args in parts]
        name = getattr(fn, "__name__", type(fn).__name__)
        self.calls[name] = self.calls.get(name, 0) + 1
        programs = self._stored_programs(fn, name, parts)
        start = time.perf_counter()
        out = jax.block_until_ready(
            [program(*args) for program, args in zip(programs, parts)]
        )
        self.run_s += time.perf_counter() - start
        return out

    def _stored_programs(self, fn, name, parts: list) -> list:
        """The compiled `fn` for arguments shaped like each of `parts`, made
        once per process (those missing compiled together) and kept for
        later fits of the same shapes (their making is counted as
        compilation)."""

        keys = [(fn, program_key(args)) for args in parts]
        found = {key: _PROGRAMS.get(key, None) for key in keys if key in _PROGRAMS}
        missing = {}
        for key, args in zip(keys, parts):
            if key not in found:
                missing.setdefault(key, args)
        if missing:
            start = time.perf_counter()
            text = (
                f"identification.{name}\n{source_digest(_SOURCE)}\n"
                f"{user_source_digest(parts)}"
            )
            made = compile_trees(
                [
                    TreeProgram(f"fit_{name}", fn, args, text)
                    for args in missing.values()
                ],
                compiler_options=compile_time_options(),
            )
            for key, program in zip(missing, made):
                found[key] = _PROGRAMS.get(key, lambda program=program: program)
            self.compile_s += time.perf_counter() - start
        return [found[key] for key in keys]
