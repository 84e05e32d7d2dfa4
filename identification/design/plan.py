"""From an `EXPERIMENTS.toml` to a design report: the steps `frictionjax
design` runs (families, linearisation point, optimisation, comparison with
the file's own experiments)."""

import math
import time
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from frictionjax import SolverConfig

from ..errors import DataError
from ..formats.fit_json import read_fit_json as _read_fit_json
from ..formats.toml import ExperimentFile
from ..pipeline import solver_from
from .budget import (
    DurationResult,
    RecordCurve,
    allocate_durations,
    cumulative_information,
)
from .criteria import CRITERIA, DesignResult, optimise_design, relative_standard_errors
from .families import (
    FamilySpec,
    design_families,
    designed_experiments,
    experiments_information,
    family_of,
    record_jacobians,
    select_families,
)


@dataclass(frozen=True)
class PriorFit:
    """An earlier fit read from its `fit.json`.

    Attributes:
        params: fitted values, SI, by name.
        covariance: covariance of `log(params)` of `names` (relative
            covariance), from its relative standard errors and correlations.
        names: the fitted names, the order of `covariance`.
    """

    params: dict
    covariance: np.ndarray
    names: tuple


def read_prior(path: str | Path) -> PriorFit:
    """Read the `params`, `relative_stderr` and `correlation` of a
    `fit.json` (`identification.formats.fit_json.read_fit_json`);
    `DataError` naming the file and key on a bad one."""
    fit = _read_fit_json(path, covariance=True, positive=True)
    return PriorFit(params=fit.params, covariance=fit.covariance, names=fit.names)


@dataclass
class DesignReport:
    """A finished design with its comparison.

    Attributes:
        spec: the experiments file.
        families: the families searched.
        names: the parameters the design is for.
        point: the friction parameters it was linearised at, SI.
        criterion: one of `CRITERIA`.
        n: number of experiments chosen.
        result: the `DesignResult`.
        chosen: `(family, setting)` of each chosen experiment.
        own_information: Fisher information of the file's own experiments.
        prior_information: information added from `--prior` (or None).
        wall_s: time of the design, s (compilation included).
        point_source: where `point` came from (`[initial]` or `--prior`).
        targets: the parameters `max-rse` counts (None: all).
        budget: the total record length, s, where the lengths were chosen
            too (`identification.design_budget`), else None.
        allocation: the chosen lengths (`DurationResult`), else None.
        curves: each chosen record's information against its length
            (`RecordCurve`) under a budget, else empty.
    """

    spec: ExperimentFile
    families: list
    names: tuple
    point: dict
    criterion: str
    n: int
    result: DesignResult
    chosen: list
    own_information: np.ndarray
    prior_information: np.ndarray | None
    wall_s: float
    point_source: str = "[initial]"
    targets: tuple | None = None
    budget: float | None = None
    allocation: DurationResult | None = None
    curves: tuple = ()

    def durations(self) -> tuple:
        """Record length of each chosen experiment, s: the allocated ones
        under a budget, else the templates'."""
        if self.allocation is not None:
            return self.allocation.durations
        return tuple(float(f.template.duration) for f, _ in self.chosen)

    def _summary(self, information) -> dict:
        from .criteria import criterion_value

        rse = relative_standard_errors(information)
        mask = None
        if self.targets:
            mask = jnp.asarray([1.0 if n in self.targets else 0.0 for n in self.names])
        value = float(criterion_value(jnp.asarray(information), self.criterion, mask))
        return {
            "criterion_value": value,
            "relative_stderr": dict(zip(self.names, rse.tolist())),
            "stderr": {n: float(self.point[n] * r) for n, r in zip(self.names, rse)},
        }

    def to_json(self) -> dict:
        """The `design.json` content (docs/file-formats.md)."""
        template_length = self._summary(self.result.information)
        designed = template_length
        if self.budget_information is not None:
            designed = self._summary(self.budget_information)
        designed["total_duration_s"] = float(sum(self.durations()))
        own_information = self.own_information
        if self.prior_information is not None:
            own_information = own_information + self.prior_information
        own = self._summary(own_information)
        own["experiments"] = [e.name for e in self.spec.experiments]
        own["total_duration_s"] = float(sum(e.duration for e in self.spec.experiments))
        return {
            "criterion": self.criterion,
            "n": self.n,
            "params": list(self.names),
            "point": {n: self.point[n] for n in self.names},
            "point_source": self.point_source,
            "prior_information_added": self.prior_information is not None,
            "families": {
                f.name: {
                    "template": f.template.name,
                    "system": f.template.kind,
                    "setting": f.setting,
                    "unit": f.unit,
                    "bounds": [f.lower, f.upper],
                }
                for f in self.families
            },
            "design": [
                {
                    "name": e.name,
                    "family": f.name,
                    f.setting: float(value),
                    "duration": float(e.duration),
                }
                for e, (f, value) in zip(self.experiments(), self.chosen)
            ],
            "predicted": designed,
            "budget": None
            if self.allocation is None
            else self._budget_json(template_length),
            "own_experiments": own,
            "stderr_ratio_designed_to_own": {
                n: designed["relative_stderr"][n] / own["relative_stderr"][n]
                for n in self.names
            },
            "grid_criterion_value": self.result.grid_criterion,
            "starts": [
                {"allocation": list(a), "grid": g, "refined": r}
                for a, g, r in self.result.starts
            ],
            "history": self.result.history,
            "wall_s": self.wall_s,
        }

    def _budget_json(self, template_length: dict) -> dict:
        allocation = self.allocation
        equal_rse = {}
        if np.isfinite(allocation.equal_criterion):
            equal_rse = self._summary(self.equal_split_information)["relative_stderr"]
        return {
            "budget_s": self.budget,
            "quantum_s": allocation.quantum,
            "durations_s": list(allocation.durations),
            "duration_bounds_s": [list(f.durations) for f, _ in self.chosen],
            "equal_split": {
                "durations_s": list(allocation.equal_durations),
                "criterion_value": allocation.equal_criterion,
                "relative_stderr": equal_rse,
            },
            "template_length": {
                "durations_s": [float(f.template.duration) for f, _ in self.chosen],
                **template_length,
            },
        }

    @property
    def budget_information(self) -> np.ndarray | None:
        """The design's information at the chosen lengths, with the prior;
        None without a budget."""
        if self.allocation is None:
            return None
        return self._information_at(self.allocation.durations)

    @property
    def equal_split_information(self) -> np.ndarray:
        """The information with the budget split equally (for comparison)."""
        return self._information_at(self.allocation.equal_durations)

    def _information_at(self, durations) -> np.ndarray:
        total = 0.0 if self.prior_information is None else self.prior_information
        return total + sum(c.information(d) for c, d in zip(self.curves, durations))

    def experiments(self) -> list:
        """The chosen experiments (`designed_experiments`), with their
        record lengths (`durations`)."""
        return designed_experiments(self.chosen, durations=self.durations())


def _starting_point(spec: ExperimentFile, names: tuple, source: str) -> dict:
    """The value of each of `names` in the file's experiments (their
    `[initial]` start); `DataError` starting with `source` where a name is
    not a field of every experiment, or is given twice."""
    from ..fields import resolve

    point = {}
    for name in names:
        if list(names).count(name) > 1:
            raise DataError(f"{source}: {name!r} is listed twice")
        for experiment in spec.experiments:
            try:
                found = resolve(experiment.system, name)
            except ValueError as error:
                raise DataError(
                    f"{source}: experiment {experiment.name!r}: {error}"
                ) from None
            point.setdefault(name, found[0].path.value(experiment.system))
    if not names:
        raise DataError(f"{source}: give at least one parameter to fit")
    return point


def check_budget(families: list, n: int, budget: float | None) -> None:
    """`DataError` naming `--budget` where `n` records of `families` cannot
    fit in `budget` s even at their shortest (nothing to check for None)."""
    if budget is None:
        return
    shortest = min(f.durations[0] for f in families)
    if not (math.isfinite(budget) and budget >= n * shortest):
        raise DataError(
            f"--budget must be at least {n} x the shortest record length "
            f"allowed, {n * shortest:g} s, got {budget!r}"
        )


def plan_design(
    spec: ExperimentFile,
    n: int,
    criterion: str = "D",
    families: list | None = None,
    params: tuple | None = None,
    prior: PriorFit | None = None,
    add_prior_information: bool = False,
    targets: tuple | None = None,
    grid_points: int = 9,
    starts: int = 4,
    iterations: int = 40,
    learning_rate: float = 0.02,
    derivative: str = "central",
    solver: SolverConfig | None = None,
    progress=None,
    budget: float | None = None,
) -> DesignReport:
    """Choose `n` experiments of `spec`'s families that minimise `criterion`.

    Args:
        spec: a loaded `EXPERIMENTS.toml` (its experiments need `duration`
            and `sample_interval`).
        n: number of experiments (>= 1).
        criterion: one of `CRITERIA`.
        families: names of the families to search (default all).
        params: the parameters the design is for (default `[fit] params`).
        prior: an earlier fit (`read_prior`): the design is linearised at
            its parameters (default: the file's `[initial]` values).
        add_prior_information: also add the prior fit's information (its
            inverse covariance) to the designed and to the file's
            experiments, as for experiments added to what is known.
        targets: for `"max-rse"`, the parameters whose largest relative
            standard error counts (default all of `params`).
        grid_points, starts, iterations, learning_rate: as for
            `identification.design.optimise_design`.
        derivative: `"central"` (default) or `"forward"`: how each
            experiment's information is differentiated in its setting
            (`identification.design.Family`).
        solver: integrator of every sensitivity (default the file's
            `[solver]`, as for `fit`).
        progress: called with 1 after each gradient step.
        budget: total record length, s: the settings are chosen at the
            templates' lengths first, then the length of each chosen record
            within its family's `duration` bounds so that they sum to at most
            `budget` (`identification.design_budget.allocate_durations`).
            `None`: every record keeps its template's length.

    Raises:
        DataError: a bad family, parameter, prior or input, naming it.
    """
    start = time.perf_counter()
    if criterion not in CRITERIA:
        raise DataError(
            f"--criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}"
        )
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise DataError(f"--n must be an integer >= 1, got {n!r}")
    chosen_families = select_families(design_families(spec), families)
    source = "--params" if params else f"{spec.path}: [fit] params"
    names = tuple(params or spec.fit_params)
    point = _starting_point(spec, names, source)
    point_source = "[initial]"
    prior_information = None
    if prior is not None:
        point.update(prior.params)
        point_source = "--prior"
        if add_prior_information:
            missing = [n for n in names if n not in prior.names]
            if missing:
                raise DataError(
                    f"--prior: the fit did not fit {', '.join(missing)}, so it "
                    "holds no information on them"
                )
            index = [prior.names.index(n) for n in names]
            prior_information = np.linalg.inv(prior.covariance[np.ix_(index, index)])
    target_mask = None
    if targets:
        unknown = [t for t in targets if t not in names]
        if unknown:
            raise DataError(
                f"--targets: {unknown[0]!r} is not among the designed "
                f"parameters ({', '.join(names)})"
            )
        target_mask = np.asarray([1.0 if n in targets else 0.0 for n in names])
    check_budget(chosen_families, n, budget)
    solver = solver_from(spec) if solver is None else solver
    design = [family_of(f, names, point, solver, derivative) for f in chosen_families]
    result = optimise_design(
        tuple(design),
        n,
        criterion,
        prior_information=prior_information,
        targets=target_mask,
        grid_points=grid_points,
        starts=starts,
        iterations=iterations,
        learning_rate=learning_rate,
        progress=progress,
    )
    chosen: list[tuple[FamilySpec, float]] = [
        (f, value) for f in chosen_families for value in result.settings[f.name]
    ]
    allocation, curves = None, ()
    if budget is not None:
        jacobians = record_jacobians(chosen, names, point, solver)
        curves = tuple(
            RecordCurve(
                cumulative_information(j), f.template.sample_interval, *f.durations
            )
            for (f, _), j in zip(chosen, jacobians)
        )
        try:
            allocation = allocate_durations(
                list(curves), budget, criterion, prior_information, target_mask
            )
        except ValueError as error:
            raise DataError(f"--budget: {error}")
    own = experiments_information(spec.experiments, names, point, solver)
    return DesignReport(
        spec=spec,
        families=chosen_families,
        names=names,
        point=point,
        criterion=criterion,
        n=n,
        result=result,
        chosen=chosen,
        own_information=own,
        prior_information=prior_information,
        wall_s=time.perf_counter() - start,
        point_source=point_source,
        targets=tuple(targets) if targets else None,
        budget=budget,
        allocation=allocation,
        curves=curves,
    )
