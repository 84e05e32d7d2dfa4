"""From the names of the fitted parameters to coordinates and field paths in
every experiment's system."""

from collections.abc import Sequence

from ..fields import UnknownField, resolve
from ._base import FittedParameter, ParameterSet


def _expand(name: str, found) -> list[tuple[str, object]]:
    """`(reported name, leaf)` of each leaf a name resolves to: the name as
    given for one leaf, `name_i` per entry for a whole array field."""
    if len(found) == 1:
        return [(name, found[0])]
    return [(f"{name}_{leaf.path.entry + 1}", leaf) for leaf in found]


def resolve_parameters(
    experiments: Sequence, params: Sequence[str], per_experiment: Sequence[str] = ()
) -> tuple[ParameterSet, dict]:
    """The `ParameterSet` of `params` (shared by every experiment) and
    `per_experiment` (one value per experiment) over `experiments`, and where
    each coordinate lies in each experiment's system.

    Args:
        experiments: `Experiment`s (their systems are searched).
        params: names shared by every experiment that has them
            (`identification.fields`).
        per_experiment: names fitted once per experiment that has them,
            reported as `name[experiment]`.

    Returns:
        `(parameters, placement)`: `placement[experiment name]` is a list of
        `(theta index, FieldPath)`.

    Raises:
        ValueError: a name that resolves in no experiment's system, or to
            leaves of different kinds in two experiments, or is given twice;
            the message names the experiment and the field.
    """
    names = list(params) + list(per_experiment)
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"params: {name!r} is listed twice")
    parameters: list[FittedParameter] = []
    start: list[float] = []
    initial: list[float] = []
    placement: dict = {e.name: [] for e in experiments}

    def having(name):
        """`(experiment, leaves)` of every experiment whose system has
        `name`: a shared parameter ties the experiments that have it (the
        linkage's `release_time` in a file of linkages and drags). A name no
        experiment has is refused, with the first experiment's fields."""
        found, missing = [], None
        for experiment in experiments:
            try:
                found.append((experiment, resolve(experiment.system, name)))
            except UnknownField as error:
                missing = missing or (experiment, error)
            except ValueError as error:
                raise ValueError(f"experiment {experiment.name!r}: {error}") from None
        if not found:
            experiment, error = missing
            raise ValueError(
                f"{name!r} is not a parameter of any experiment (experiment "
                f"{experiment.name!r}: {error})"
            )
        return found

    for name in params:
        first = None
        for experiment, leaves_found in having(name):
            expanded = _expand(name, leaves_found)
            if first is None:
                first = expanded
                offset = len(parameters)
                for reported, leaf in expanded:
                    parameters.append(
                        FittedParameter(reported, leaf.transform, None, leaf.unit)
                    )
                    value = leaf.path.value(experiment.system)
                    start.append(_theta(leaf, value, reported, experiment))
                    initial.append(value)
            elif [r for r, _ in expanded] != [r for r, _ in first] or [
                leaf.transform for _, leaf in expanded
            ] != [leaf.transform for _, leaf in first]:
                raise ValueError(
                    f"experiment {experiment.name!r}: {name!r} is not the same kind "
                    f"of parameter as in experiment {experiments[0].name!r} "
                    "(other entries or bounds)"
                )
            for i, (_, leaf) in enumerate(expanded):
                placement[experiment.name].append((offset + i, leaf.path))
    for name in per_experiment:
        for experiment, leaves_found in having(name):
            for reported, leaf in _expand(name, leaves_found):
                placement[experiment.name].append((len(parameters), leaf.path))
                parameters.append(
                    FittedParameter(
                        f"{reported}[{experiment.name}]",
                        leaf.transform,
                        experiment.name,
                        leaf.unit,
                    )
                )
                start.append(
                    leaf.transform.to_theta(leaf.path.value(experiment.system))
                )
    parameters = ParameterSet(
        parameters=tuple(parameters), start=tuple(start), initial=tuple(initial)
    )
    return parameters, placement


def _theta(leaf, value: float, name: str, experiment) -> float:
    """The coordinate of a starting value, or a `ValueError` naming it."""
    try:
        return leaf.transform.to_theta(value)
    except ValueError as error:
        raise ValueError(
            f"experiment {experiment.name!r}: {name} starts at {value!r}: {error}"
        ) from None
