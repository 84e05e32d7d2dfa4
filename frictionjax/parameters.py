"""Physical-parameter fields: float64 storage, declared bounds, units and
symbols, and the canonical form that keeps one compiled solve for every value.

A system or friction law declares each physical parameter once, with
`parameter`:

    class RotaryJoint(fj.AbstractSystem):
        inertia: float = fj.parameter(0.02, lower=0.0, unit="kg m^2", symbol="J")
        offset: float = fj.parameter(0.0, unit="N m")

and gets from that one declaration: float64 array storage (so `eqx.filter_jit`
sees a value, not a constant to compile in), a check of every concrete value
against the bounds when the Module is built (`check_bounds`, run by the
abstract bases of systems, friction laws and inputs), and what the
identification package needs to fit it (its unit, a short name, and a
fitting transform derived from the bounds: log above a lower bound, logit
between two, none where unbounded).
"""

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

#: Field metadata key of a shape parameter (`parameter(..., shape=True)`).
SHAPE = "shape"

#: Field metadata key of a field's `ParameterInfo`.
INFO = "parameter"

#: Field metadata key of a number that stays a Python number where it is
#: one (a Stribeck exponent of 2, a compile-time constant): `canonical`
#: leaves it alone.
KEEP_NUMBER = "keep_number"

#: Field metadata key of a Module-valued field fitted as one block of
#: entries (a network's weights), not as a component with named fields.
BLOCK = "parameter_block"


@dataclasses.dataclass(frozen=True)
class ParameterInfo:
    """What a `parameter` field declares.

    Attributes:
        lower: lower bound (a number, or the name of another field of the
            same Module whose value bounds it), `None` for none.
        upper: upper bound, the same way.
        closed: the bounds belong to the domain (`>=`, `<=`); else strict.
        unit: the unit of the value (e.g. "N/m"), for reports.
        symbol: a short name (e.g. "k" for a stiffness) accepted wherever the
            field's name is.
        shape: a dimensionless exponent or ratio that sets the form of a law,
            held at its default by a fit that does not name it.
    """

    lower: float | str | None = None
    upper: float | str | None = None
    closed: bool = False
    unit: str | None = None
    symbol: str | None = None
    shape: bool = False

    def bound(self, module, which: str) -> float | None:
        """The `"lower"` or `"upper"` bound as a number for `module` (a bound
        naming another field reads it from `module`)."""
        value = getattr(self, which)
        if isinstance(value, str):
            value = getattr(module, value)
        return None if value is None else float(value)


def to_float_array(value):
    """`value` as a float64 array (`None` and traced values as they are): the
    converter of every `parameter` field."""
    if value is None or isinstance(value, jax.core.Tracer):
        return value
    return jnp.asarray(value, dtype=float)


def parameter(
    default: Any = None,
    *,
    lower: float | str | None = None,
    upper: float | str | None = None,
    closed: bool = False,
    unit: str | None = None,
    symbol: str | None = None,
    shape: bool = False,
    default_factory=None,
):
    """A physical-parameter field, stored as a float64 array.

    Arrays (not Python floats) make parameters dynamic under `eqx.filter_jit`,
    so one compiled solve serves every parameter value.

    Args:
        default: the default value (a number or an array of any shape).
        lower, upper: bounds of the value: numbers, or the name of another
            field of the same Module (a latency bounded by the sample
            period `"dt"`); `None` for no bound. A concrete value outside
            them is refused with a `ValueError` naming the field when the
            Module is built (`check_bounds`).
        closed: the bounds are allowed values (`lower <= value`); by default
            they are not (`lower < value`).
        unit: the unit of the value, for reports (e.g. `"N s/m"`).
        symbol: a short name accepted for the field by name (e.g. `"k"`).
        shape: a shape parameter (a dimensionless exponent or ratio that sets
            the form of the law rather than its force or stiffness levels),
            held at its default by a fit that does not name it.
        default_factory: instead of `default`, a function giving it.

    Returns:
        An `eqx.field` with a float64 converter and the declaration in its
        metadata (`parameter_info`).
    """
    info = ParameterInfo(lower, upper, closed, unit, symbol, shape)
    options = {} if default_factory is None else {"default_factory": default_factory}
    if default_factory is None:
        options["default"] = default
    return eqx.field(
        converter=to_float_array, metadata={SHAPE: shape, INFO: info}, **options
    )


def parameter_info(field: dataclasses.Field) -> ParameterInfo | None:
    """The `ParameterInfo` a dataclass field declares (`None` if it was not
    made by `parameter`)."""
    return field.metadata.get(INFO)


def is_shape_parameter(field: dataclasses.Field) -> bool:
    """True where the dataclass `field` is a shape parameter (`parameter`)."""
    return bool(field.metadata.get(SHAPE, False))


def is_concrete(value) -> bool:
    """True where `value` is a Python number or a concrete array (not traced)."""
    return not isinstance(value, jax.core.Tracer)


def value_text(value) -> str:
    """A value as a message prints it: `-0.01`, not `Array(-0.01, ...)`."""
    array = np.asarray(value)
    if array.ndim == 0:
        return repr(array.item())
    return np.array2string(array, precision=6, threshold=8)


def check_finite(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite."""
    if is_concrete(value) and not np.all(np.isfinite(np.asarray(value))):
        raise ValueError(f"{name} must be finite, got {value_text(value)}")


def check_positive(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite and > 0."""
    check_finite(name, value)
    if is_concrete(value) and not np.all(np.asarray(value) > 0):
        raise ValueError(f"{name} must be > 0, got {value_text(value)}")


def check_positive_or_zero(name: str, value) -> None:
    """Raise `ValueError` if a concrete `value` is not finite and >= 0."""
    check_finite(name, value)
    if is_concrete(value) and not np.all(np.asarray(value) >= 0):
        raise ValueError(f"{name} must be >= 0, got {value_text(value)}")


def _bound_text(bound: float) -> str:
    return f"{bound:g}" if math.isfinite(bound) else str(bound)


def check_bounds(module: eqx.Module) -> None:
    """Raise `ValueError` naming the field where a concrete value of a
    `parameter` field of `module` is not finite or lies outside its declared
    bounds (`None` values and traced values pass)."""
    for field in dataclasses.fields(module):
        info = parameter_info(field)
        if info is None:
            continue
        value = getattr(module, field.name, None)
        if value is None or not is_concrete(value):
            continue
        check_finite(field.name, value)
        array = np.asarray(value)
        lower, upper = info.bound(module, "lower"), info.bound(module, "upper")
        low = lower is None or np.all(array >= lower if info.closed else array > lower)
        high = upper is None or np.all(array <= upper if info.closed else array < upper)
        if low and high:
            continue
        if upper is None:
            rule = f"{'>=' if info.closed else '>'} {_bound_text(lower)}"
        elif lower is None:
            rule = f"{'<=' if info.closed else '<'} {_bound_text(upper)}"
        else:
            left, right = ("[", "]") if info.closed else ("(", ")")
            rule = f"in {left}{_bound_text(lower)}, {_bound_text(upper)}{right}"
        raise ValueError(f"{field.name} must be {rule}, got {value_text(value)}")


def _canonical_leaf(leaf):
    if isinstance(leaf, bool) or not isinstance(
        leaf, float | np.floating | jax.Array | np.ndarray
    ):
        return leaf
    if isinstance(leaf, float | np.floating):
        return jnp.asarray(np.float64(leaf))
    if not jnp.issubdtype(leaf.dtype, jnp.floating):
        return leaf
    if isinstance(leaf, jax.Array) and leaf.dtype == jnp.float64:
        if not leaf.weak_type:
            return leaf
    if is_concrete(leaf):
        # through NumPy: a device transfer, where a JAX conversion would
        # compile a small program of its own
        return jnp.asarray(np.asarray(leaf, dtype=np.float64))
    return jnp.asarray(leaf, dtype=jnp.float64)


def _keeps_number(tree, path) -> bool:
    """Whether the leaf at `path` of `tree` is a field marked `KEEP_NUMBER`."""
    owner = tree
    for key in path[:-1]:
        owner = _child(owner, key)
    last = path[-1] if path else None
    if isinstance(owner, eqx.Module) and isinstance(last, jax.tree_util.GetAttrKey):
        field = owner.__dataclass_fields__.get(last.name)
        return field is not None and bool(field.metadata.get(KEEP_NUMBER, False))
    return False


def _child(node, key):
    if isinstance(key, jax.tree_util.GetAttrKey):
        return getattr(node, key.name)
    if isinstance(key, jax.tree_util.SequenceKey):
        return node[key.idx]
    if isinstance(key, jax.tree_util.DictKey):
        return node[key.key]
    return node


def canonical(tree):
    """`tree` with every floating leaf a strongly typed float64 array.

    A Python float (as `eqx.tree_at(..., 0.2)` leaves it), a weakly typed
    array (`jnp.asarray(0.2)`) or a float32 array is a different input to
    `jax.jit` than the float64 array the field held before, so a jitted solve
    fed it compiles again; `frictionjax.simulate` canonicalises its system
    so that a new value of any parameter, however it is typed, reuses the
    compiled solve. A field marked to keep a Python number (the Stribeck
    exponent 2, `KEEP_NUMBER`) is left as it is; integers, booleans and
    static fields are not leaves that change.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(tree)
    changed = False
    out = []
    for path, leaf in leaves:
        new = _canonical_leaf(leaf)
        if new is not leaf and isinstance(leaf, float) and _keeps_number(tree, path):
            new = leaf
        changed |= new is not leaf
        out.append(new)
    return jax.tree_util.tree_unflatten(treedef, out) if changed else tree
