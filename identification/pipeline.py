"""From an `EXPERIMENTS.toml` to a fit report: the steps `frictionjax fit`
runs, for any kind of system."""

from dataclasses import dataclass, field

from frictionjax import SolverConfig
from frictionjax.models import parameter_values

from ._fit import DEFAULT_STAGES, fit
from .errors import DataError
from .fitters import AbstractFitter, fitter_from_name
from .formats.toml import ExperimentFile
from .kinds import friction_field
from .solution import FitSolution
from .uncertainty import Uncertainty


def solver_from(spec: ExperimentFile, rtol: float | None = None) -> SolverConfig:
    """The `SolverConfig` of a fit: `[solver]` of the TOML, `rtol` overriding
    it (default 1e-8, atol = rtol/100 m: solver error far below micrometre
    noise)."""
    options = dict(spec.solver)
    if rtol is not None:
        options["rtol"] = rtol
        options.pop("atol", None)
    rtol = float(options.get("rtol", 1e-8))
    if not 0 < rtol < 1:
        raise DataError(f"{spec.path}: [solver]: rtol must be in (0, 1), got {rtol}")
    atol = float(options.get("atol", rtol * 1e-2))
    return SolverConfig(
        rtol=rtol, atol=atol, max_steps=int(options.get("max_steps", 1_000_000))
    )


def with_records(spec: ExperimentFile, records: list | None = None) -> ExperimentFile:
    """`spec` with every experiment's record: `records` (in file order) or
    read from the experiments' files by their kind.

    Raises:
        DataError: a bad record (the message names the file, line, column).
    """
    if records is None:
        records = [e.options["kind"].read_record(e) for e in spec.experiments]
    return spec.with_experiments(
        e.with_record(r) for e, r in zip(spec.experiments, records)
    )


def file_problem(
    spec: ExperimentFile,
    params: tuple | None = None,
    solver: SolverConfig | None = None,
    per_experiment: tuple | None = None,
    source: str = "--params",
):
    """The residual problem of `spec`'s experiments (with their records) and
    the parameters `params` (default `[fit] params`) and `per_experiment`
    (default `[fit] per_experiment`).

    Raises:
        DataError: a name no experiment's system has (the message starts
            with `source`, or `[fit] params` where the file's are used).
    """
    if not params:
        params, source = spec.fit_params, f"{spec.path}: [fit] params"
    if per_experiment is None:
        per_experiment = spec.per_experiment
    solver = solver_from(spec) if solver is None else solver
    kind = spec.experiments[0].options["kind"]
    try:
        return kind.problem(spec.experiments, tuple(params), per_experiment, solver)
    except ValueError as error:
        raise DataError(f"{source}: {error}") from None


@dataclass
class FitReport:
    """A finished fit of an experiments file.

    Attributes:
        spec: the experiments file (records included).
        result: the `FitSolution`.
        problem: the residual problem that was fitted.
        curves: `{name: (t, data, model)}` per experiment: its first
            measured signal (the position of open-loop records) recorded and
            fitted, s and the signal's unit.
        known: the friction parameters not fitted, at their held values.
        solver: the `SolverConfig` used.
        follow_up: what the experiments' kind adds after the fit (the
            carriage's hold-out fit).
    """

    spec: ExperimentFile
    result: FitSolution
    problem: object
    curves: dict
    known: dict
    solver: SolverConfig
    follow_up: dict = field(default_factory=dict)

    @property
    def uncertainty(self) -> Uncertainty:
        """Standard errors and identifiability."""
        return self.result.uncertainty

    @property
    def n_residuals(self) -> int:
        """Number of residuals fitted."""
        return self.problem.size

    @property
    def optimizer(self) -> str:
        """The fitter's name."""
        return self.result.optimizer

    def to_json(self) -> dict:
        """The `fit.json` content (docs/file-formats.md)."""
        from .formats.fit_json import fit_json

        return fit_json(self)


def _in_file_order(spec: ExperimentFile, by_name: dict) -> dict:
    """The curves in the file's order of experiments (an experiment's
    further signals, `"name: column"`, after its first)."""
    order = {e.name: i for i, e in enumerate(spec.experiments)}
    kept = [k for k in by_name if k.partition(": ")[0] in order]
    return {
        k: by_name[k] for k in sorted(kept, key=lambda k: order[k.partition(": ")[0]])
    }


def known_values(spec: ExperimentFile, names) -> dict:
    """The friction parameters of the experiments' laws that are not fitted,
    at their values (the first experiment of each law)."""
    known, seen = {}, set()
    for experiment in spec.experiments:
        path = friction_field(experiment.system)
        if path is None or experiment.model in seen:
            continue
        seen.add(experiment.model)
        law = experiment.system
        for key in path.split("."):
            law = getattr(law, key)
        for name, value in parameter_values(law).items():
            if name not in names:
                known[name] = value
    return known


def fit_experiments(
    spec: ExperimentFile,
    params: tuple | None = None,
    solver: SolverConfig | None = None,
    stages=None,
    progress: bool = True,
    max_iterations: int | None = None,
    optimizer: str | AbstractFitter | None = None,
    strategy: str | None = None,
    window_samples: int | None = None,
    records: list | None = None,
    per_experiment: tuple | None = None,
    follow_up: bool = True,
    checkpoint=None,
    resume: bool = False,
    profile: bool = True,
) -> FitReport:
    """Read the records of `spec`, fit `params` jointly, and summarise.

    Args:
        spec: a loaded `EXPERIMENTS.toml`.
        params: names to fit (default: `[fit] params`, i.e. sigma0, sigma1,
            Fs, Vs for open-loop records); every other parameter stays at its
            value in the experiments' systems (`[initial]`, `known`).
        solver: integrator (default `solver_from(spec)`).
        stages: the record-length continuation (default the kind's:
            `DEFAULT_STAGES` for open-loop records).
        progress: show a progress bar.
        max_iterations: the most iterations per stage (default the fitter's).
        optimizer: a fitter's name (`identification.fitters.FITTERS`) or a
            fitter; default `[fit] optimizer` of the file, else the kind's
            (Levenberg-Marquardt).
        strategy: "auto", "continuation" or "multiple-shooting" (see
            `identification.fit`); default `[fit] strategy`, else "auto".
        window_samples: samples per multiple-shooting window; default
            `[fit] window_samples`, else 200.
        records: the experiments' records in file order (default: read
            from their files); `identification.compare` passes the first
            part of each record.
        per_experiment: names fitted once per experiment (default `[fit]
            per_experiment`).
        follow_up: run what the kind adds after the fit (the carriage's
            hold-out refit where its experiment asks for one).
        checkpoint, resume: the fit's progress file and whether to continue
            from it (`identification.fit`).
        profile: profile the parameters the local analysis does not settle
            (`identification.fit`).

    Raises:
        DataError: a bad record or parameter name.
        FitFailed: the model cannot be simulated at the start.
    """
    spec = with_records(spec, records)
    solver = solver_from(spec) if solver is None else solver
    problem = file_problem(spec, params, solver, per_experiment)
    kind = spec.experiments[0].options["kind"]
    defaults = kind.fit_options()
    chosen = spec.optimizer if optimizer is None else optimizer
    if isinstance(chosen, str):
        name = chosen
        fitter = defaults.get("fitters", {}).get(name) or fitter_from_name(name)
    else:
        name, fitter = type(chosen).__name__, chosen
    result = fit(
        problem,
        fitter,
        stages=stages or defaults.get("stages", DEFAULT_STAGES),
        max_iterations=max_iterations or defaults.get("max_iterations"),
        strategy=spec.strategy if strategy is None else strategy,
        window_samples=(
            spec.window_samples if window_samples is None else window_samples
        ),
        progress=progress,
        optimizer_name=name,
        checkpoint=checkpoint,
        resume=resume,
        profile=profile,
    )
    report = FitReport(
        spec=spec,
        result=result,
        problem=problem,
        curves=_in_file_order(spec, kind.curves(problem, result)),
        known=known_values(spec, result.names),
        solver=solver,
    )
    if follow_up:

        def refit(records):
            return fit_experiments(
                spec,
                params,
                solver,
                stages,
                progress,
                max_iterations,
                optimizer,
                strategy,
                window_samples,
                records,
                per_experiment,
                follow_up=False,
            )

        report.follow_up = kind.follow_up(report, refit)
    return report
