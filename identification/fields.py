"""The float leaves of a system PyTree, named by field path.

What a fit may fit is any float leaf of an experiment's system: a friction
law's `sigma0` (`friction.sigma0`), a mechanism's `inertia`, an input's
`forcing.release_time`, a controller's `controller.latency`, one entry of an
array field (GMS's `k_2`, entry 2 of `friction.k`) or of a network's weights
(`friction.correction_17`). A leaf answers to its full dotted path, to its
field's name and to the symbol its field declares (`frictionjax.parameter`,
e.g. `k` for a stiffness, `M` for a carriage mass), with `_i` (from 1) for an
entry; a short name must name one leaf only. Its fitting transform comes from
the field's declared bounds (`identification.transforms`).

Array fields are entries in row-major order; a Module-valued field marked as
a block (`frictionjax.parameters.BLOCK`, the grey-box network) is its
inexact arrays flattened in `jax.flatten_util.ravel_pytree` order. Any other
Module, list or tuple is walked into.
"""

import dataclasses
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from frictionjax.parameters import BLOCK, KEEP_NUMBER, ParameterInfo, parameter_info

from .transforms import AbstractTransform, transform_for


class UnknownField(ValueError):
    """A name that names no float of a system."""


@dataclass(frozen=True)
class FieldPath:
    """Where one float lies in a PyTree.

    Attributes:
        keys: attribute names (and sequence indices) from the root to the
            field, e.g. `("friction", "sigma0")`.
        entry: the flat index within an array or block field, `None` for a
            scalar field.
    """

    keys: tuple
    entry: int | None = None

    def __str__(self) -> str:
        text = ".".join(str(k) for k in self.keys)
        return text if self.entry is None else f"{text}_{self.entry + 1}"

    def field_value(self, tree):
        """The value of the whole field (array, block Module or scalar)."""
        node = tree
        for key in self.keys:
            node = node[key] if isinstance(key, int) else getattr(node, key)
        return node

    def value(self, tree) -> float:
        """The float at this path (concrete trees)."""
        value = self.field_value(tree)
        if self.entry is None:
            return float(value)
        return float(np.asarray(_flat(value)[0])[self.entry])


@dataclass(frozen=True)
class Leaf:
    """A float of a system that a fit can reach.

    Attributes:
        path: where it lies.
        aliases: the short names it answers to besides `str(path)`: its
            field's name and symbol (with `_i` for an entry).
        info: its field's declaration (`None` where the field was not made by
            `frictionjax.parameter`).
        transform: its fitting transform (from `info`'s bounds).
        static: a Python number the field keeps as one (a Stribeck exponent
            of 2, `frictionjax.parameters.KEEP_NUMBER`): it is named alone,
            not with its Module's other floats.
    """

    path: FieldPath
    aliases: tuple
    info: ParameterInfo | None
    transform: AbstractTransform
    static: bool = False

    @property
    def name(self) -> str:
        """The shortest name: the field's own (with `_i`)."""
        return self.aliases[0]

    @property
    def unit(self) -> str | None:
        """The declared unit, if any."""
        return None if self.info is None else self.info.unit


def _flat(value):
    """The inexact arrays of `value` (an array or a Module) as one flat array,
    and the function that puts a flat array back."""
    arrays, structure = eqx.partition(value, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(arrays)
    return flat, lambda entries: eqx.combine(unravel(entries), structure)


def _is_float(value) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, float | np.floating):
        return True
    return eqx.is_inexact_array(value)


def _names(field: str, symbol: str | None, entry: int | None) -> tuple:
    names = (field,) if symbol is None or symbol == field else (field, symbol)
    if entry is None:
        return names
    return tuple(f"{n}_{entry + 1}" for n in names)


def leaves(tree) -> list[Leaf]:
    """Every float leaf of `tree` that a fit can reach, in field order."""
    out: list[Leaf] = []

    def walk(node, keys):
        if isinstance(node, list | tuple):
            for i, child in enumerate(node):
                walk(child, keys + (i,))
            return
        if not isinstance(node, eqx.Module):
            return
        for field in dataclasses.fields(node):
            if field.metadata.get("static", False):
                continue
            value = getattr(node, field.name, None)
            if value is None:
                continue
            here = keys + (field.name,)
            info = parameter_info(field)
            if isinstance(value, eqx.Module) and not field.metadata.get(BLOCK):
                walk(value, here)
                continue
            if isinstance(value, list | tuple):
                walk(value, here)
                continue
            if isinstance(value, eqx.Module):  # a block (a network)
                size = int(_flat(value)[0].size)
                entries = range(size)
            elif _is_float(value):
                entries = [None] if np.ndim(value) == 0 else range(int(np.size(value)))
            else:
                continue
            transform = transform_for(info, node)
            symbol = None if info is None else info.symbol
            static = isinstance(value, float) and bool(field.metadata.get(KEEP_NUMBER))
            for entry in entries:
                out.append(
                    Leaf(
                        FieldPath(here, entry),
                        _names(field.name, symbol, entry),
                        info,
                        transform,
                        static,
                    )
                )

    walk(tree, ())
    return out


def resolve(tree, name: str) -> list[Leaf]:
    """The leaves of `tree` that `name` names: one leaf for a full path or a
    short name (`sigma0`, `k_2`, `M`), every entry for an array or block field
    named as a whole (`increments`, `friction.correction`).

    Raises:
        UnknownField: `name` names nothing.
        ValueError: a short name names several leaves (the message lists
            their full paths).
    """
    found = leaves(tree)
    exact = [leaf for leaf in found if str(leaf.path) == name]
    if exact:
        return exact
    short = [leaf for leaf in found if name in leaf.aliases]
    if len(short) == 1:
        return short
    if len(short) > 1:
        paths = ", ".join(str(leaf.path) for leaf in short)
        raise ValueError(f"{name}: names several fields ({paths}); give the full path")
    # a field named as a whole: an array's or a network's entries, or every
    # float of a Module, list or tuple field (the laws side by side of a
    # composite law)
    groups: dict[tuple, list] = {}
    wanted = tuple(name.split("."))
    for leaf in found:
        if leaf.static:
            continue
        keys = leaf.path.keys
        for end in range(1, len(keys) + 1):
            prefix = keys[:end]
            whole_field = end < len(keys) or leaf.path.entry is not None
            if not whole_field:
                continue
            spelled = tuple(map(str, prefix))
            if spelled == wanted or (len(wanted) == 1 and spelled[-1] == name):
                groups.setdefault(prefix, []).append(leaf)
    if len(groups) == 1:
        return next(iter(groups.values()))
    if len(groups) > 1:
        paths = ", ".join(".".join(map(str, k)) for k in sorted(groups, key=str))
        raise ValueError(f"{name}: names several fields ({paths}); give the full path")
    known = sorted(
        {leaf.name if leaf.path.entry is None else leaf.path.keys[-1] for leaf in found}
    )
    raise UnknownField(
        f"{name}: not a field of {type(tree).__name__} (its fields: {', '.join(known)})"
    )


def set_values(tree, paths, values):
    """`tree` with the float at each of `paths` set to `values[i]` (floats or
    JAX scalars, traced ones included); an array field's other entries stay."""
    paths = tuple(paths)
    if not paths:
        return tree
    groups: dict[tuple, list[int]] = {}
    for i, path in enumerate(paths):
        groups.setdefault(path.keys, []).append(i)
    replaced = []
    for keys, members in groups.items():
        current = paths[members[0]].field_value(tree)
        if paths[members[0]].entry is None:
            value = values[members[-1]]
            if isinstance(current, float) and _same_number(value, current):
                # a static number (a Stribeck exponent of 2) set to itself
                # stays static
                replaced.append(current)
            else:
                replaced.append(jnp.asarray(value, dtype=float))
            continue
        flat, rebuild = _flat(current)
        if [paths[i].entry for i in members] == list(range(flat.size)):
            # every entry, in order: one stack instead of a scatter each
            flat = jnp.stack([jnp.asarray(values[i], dtype=float) for i in members])
        else:
            for i in members:
                flat = flat.at[paths[i].entry].set(values[i])
        replaced.append(rebuild(flat))
    locations = [paths[members[0]] for members in groups.values()]
    return eqx.tree_at(
        lambda t: tuple(p.field_value(t) for p in locations),
        tree,
        replace=tuple(replaced),
    )


def _same_number(value, current: float) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        return False
    return float(value) == current


def get_values(tree, paths) -> np.ndarray:
    """The floats at `paths` of a concrete `tree`."""
    return np.asarray([path.value(tree) for path in paths], dtype=float)


def is_leaf_float(value) -> bool:
    """Whether `value` is a float leaf (a number or an inexact array)."""
    return _is_float(value) or isinstance(value, jax.Array)
