"""Model comparison: several friction laws fitted to the same experiments.

Each law is fitted by the one fit engine (`pipeline.fit_experiments`) to the
first part of every record, then simulated over the whole record with the
fitted parameters and scored on the part it never saw (the hold-out, the last
third by default), for any kind of system (open-loop records of any
mechanism, the carriage's closed loop). The fit part gives the loss, the
reduced chi-square and the information criteria; the hold-out gives an error
that does not reward parameters spent on noise: the RMS residual in noise
standard deviations, and the relative error `100*||y - y_sim||/||y||` of
each recorded signal over the held-out samples (the carriage's force error).

Information criteria (Akaike 1974, Schwarz 1978), with `k` fitted
parameters, `n` fitted samples and `chi2 = sum(((x_model - x_data)/noise_sd)^2)`
over the fit part (`2*loss`):

- every experiment gives `noise_sd` (the Gaussian likelihood is known up to
  a constant that is the same for every law): `AIC = chi2 + 2*k`,
  `BIC = chi2 + k*ln(n)`;
- otherwise (the noise level is estimated from the residuals, as the
  standard errors are): `AIC = n*ln(chi2/n) + 2*k`, `BIC = n*ln(chi2/n) +
  k*ln(n)`.

Only differences between laws on the same data mean anything; the lowest
value is preferred.
"""

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from frictionjax import SolverConfig
from frictionjax.models import friction_parameters

from .errors import DataError
from .formats.csv import MIN_SAMPLES
from .formats.toml import IDENTIFIABLE_MODELS, INITIAL_VALUES, ExperimentFile
from .pipeline import fit_experiments, solver_from, with_records
from .score import relative_error
from .solution import FitFailed

#: The laws `frictionjax compare` fits when `--models` is not given.
DEFAULT_MODELS = ("lugre", "elastoplastic", "gms", "dahl", "coulomb")

#: The fraction of every record held out of the fit (its last samples).
DEFAULT_HOLDOUT = 1.0 / 3.0

#: Viscous coefficients, held by `compared_parameters`: on records at one
#: sliding speed a viscous force is collinear with the Coulomb level.
VISCOUS_PARAMETERS = frozenset({"sigma2", "Fv", "Fv_pos", "Fv_neg"})


def compared_parameters(model: str) -> tuple[str, ...]:
    """The parameters `compare` fits for the law `model` unless told: its
    stiffness, damping and Stribeck levels (`friction_parameters(model,
    shape=False)`), without its viscous coefficients unless it has nothing
    else. Held at their `[initial]` values: the viscous `sigma2`, the
    Stribeck exponent `delta`, the shape fractions (`z_ba_ratio`,
    `stick_ratio`, GMS's `alpha_i`) and the sigmoid sharpness `n`."""
    levels = friction_parameters(model, shape=False)
    return tuple(n for n in levels if n not in VISCOUS_PARAMETERS) or levels


def mechanism_parameters(spec: ExperimentFile) -> tuple[str, ...]:
    """The file's `[fit] params` that are no friction law's (a mechanism's
    inertia, a stiffness): every law of a comparison fits them too."""
    if not spec.fit_params_given:
        return ()
    # a law's parameter by name (`Fs`) or by its contact's path (`load_friction.Fs`)
    return tuple(
        n for n in spec.fit_params if n.rpartition(".")[2] not in INITIAL_VALUES
    )


def parse_models(text: str | None) -> tuple[str, ...]:
    """The laws of a comma list such as `"lugre,dahl,coulomb"` (default
    `DEFAULT_MODELS` for `None`).

    Raises:
        DataError: an empty list, an unknown or repeated name (the message
            starts with `--models` and lists the allowed names).
    """
    if text is None:
        return DEFAULT_MODELS
    models = tuple(part.strip() for part in text.split(",") if part.strip())
    allowed = ", ".join(IDENTIFIABLE_MODELS)
    if not models:
        raise DataError(f"--models: give at least one model (allowed: {allowed})")
    for name in models:
        if name not in IDENTIFIABLE_MODELS:
            raise DataError(f"--models: unknown model {name!r} (allowed: {allowed})")
        if models.count(name) > 1:
            raise DataError(f"--models: {name!r} is listed twice")
    return models


def check_holdout(fraction: float) -> float:
    """`fraction` if it is a valid hold-out fraction, `0 < fraction < 1`.

    Raises:
        DataError: starting with `--holdout`.
    """
    if not (isinstance(fraction, int | float) and 0.0 < fraction < 1.0):
        raise DataError(
            f"--holdout: the held-out fraction must be in (0, 1), got {fraction!r}"
        )
    return float(fraction)


def parse_params(entries: list[str] | None) -> dict[str, tuple[str, ...]]:
    """Per-law parameter lists from `MODEL=a,b,c` strings (`--params`).

    Raises:
        DataError: an entry without `=`, an unknown law, or an empty list.
    """
    out: dict[str, tuple[str, ...]] = {}
    for entry in entries or ():
        model, equals, names = entry.partition("=")
        model = model.strip()
        if not equals:
            raise DataError(f"--params: expected MODEL=a,b,c, got {entry!r}")
        if model not in IDENTIFIABLE_MODELS:
            allowed = ", ".join(IDENTIFIABLE_MODELS)
            raise DataError(f"--params: unknown model {model!r} (allowed: {allowed})")
        out[model] = tuple(n.strip() for n in names.split(",") if n.strip())
    return out


def information_criteria(
    chi2: float, samples: int, parameters: int, noise_known: bool
) -> tuple[float, float]:
    """`(AIC, BIC)` of a least-squares fit (module docstring for the forms).

    Args:
        chi2: sum of squared weighted residuals over the fitted samples
            (dimensionless: residuals divided by noise_sd).
        samples: number of fitted samples `n`.
        parameters: number of fitted parameters `k`.
        noise_known: every experiment gave `noise_sd` (else the noise level
            is estimated, `chi2/n`).
    """
    if noise_known:
        fit_term = chi2
    else:
        fit_term = samples * math.log(chi2 / samples)
    return fit_term + 2.0 * parameters, fit_term + parameters * math.log(samples)


def split_index(samples: int, holdout: float) -> int:
    """The first held-out sample of a record of `samples` samples: the last
    `holdout` fraction (rounded) is held out."""
    return int(round((1.0 - holdout) * samples))


@dataclass
class ModelScore:
    """One law's row of the comparison.

    Attributes:
        model: the law's registry name.
        names: fitted parameters.
        status: "converged", "not converged" or "failed".
        error: why the fit failed (empty otherwise).
        params: fitted values, SI (N/m, N s/m, N, m/s).
        stderr: their standard errors, SI.
        loss: `0.5*chi2` over the fit part.
        samples: fitted samples `n`.
        reduced_chi2: `chi2/(n - k)`.
        aic: Akaike information criterion (module docstring).
        bic: Bayesian (Schwarz) information criterion.
        holdout_rms_m: RMS of `model - data` of the first measured signal over
            every held-out sample, in its unit (m for a position).
        holdout_rms_sd: the same residuals divided by each experiment's
            noise_sd (dimensionless; about 1 for a law that predicts to the
            noise level).
        holdout_errors: relative error `100*||y - y_sim||/||y||` of each
            recorded signal over the held-out samples of every record, percent.
        experiments: per experiment, fit and hold-out RMS errors, m.
        wall_s: time of the fit's iterations, s (compilation excluded).
        curves: `{experiment: (t, x_data, x_model)}` over the whole record,
            s and m (not written to JSON).
    """

    model: str
    names: tuple
    status: str
    error: str = ""
    params: dict = field(default_factory=dict)
    stderr: dict = field(default_factory=dict)
    loss: float = math.nan
    samples: int = 0
    reduced_chi2: float = math.nan
    aic: float = math.nan
    bic: float = math.nan
    holdout_rms_m: float = math.nan
    holdout_rms_sd: float = math.nan
    holdout_errors: dict = field(default_factory=dict)
    experiments: dict = field(default_factory=dict)
    wall_s: float = math.nan
    curves: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The row as JSON values (NaN as `null`)."""
        out = {
            key: value
            for key, value in dataclasses.asdict(self).items()
            if key != "curves"
        }
        out["names"] = list(self.names)
        return _nan_to_none(out)


@dataclass
class Comparison:
    """Every law's score on the same experiments.

    Attributes:
        scores: one `ModelScore` per law, in the order asked for.
        holdout: the held-out fraction of each record.
        split_times: the first held-out time of each experiment, s.
        noise_known: every experiment gave `noise_sd` (AIC and BIC forms).
        main_signal: the signal whose hold-out relative error ranks the laws
            where the noise is not known (the carriage's `force`).
    """

    scores: list
    holdout: float
    split_times: dict
    noise_known: bool
    main_signal: str = "x"

    def _value(self, score: ModelScore, key: str) -> float:
        if key == "holdout":
            if self.noise_known:
                return score.holdout_rms_sd
            return score.holdout_errors.get(self.main_signal, math.nan)
        return getattr(score, key)

    def ranking(self, key: str) -> list[str]:
        """The laws that did not fail, best (lowest `key`) first: `key` is
        "bic", "aic", "holdout_rms_sd", or "holdout" (the RMS in noise
        standard deviations where the noise is known, else the hold-out
        relative error of `main_signal`)."""
        usable = [s for s in self.scores if math.isfinite(self._value(s, key))]
        return [s.model for s in sorted(usable, key=lambda s: self._value(s, key))]

    def to_json(self) -> dict:
        """The `compare.json` content (docs/file-formats.md)."""
        return {
            "holdout_fraction": self.holdout,
            "split_times_s": self.split_times,
            "noise_known": self.noise_known,
            "criteria": (
                "AIC = chi2 + 2k, BIC = chi2 + k ln n"
                if self.noise_known
                else "AIC = n ln(chi2/n) + 2k, BIC = n ln(chi2/n) + k ln n"
            ),
            "ranking": {
                "bic": self.ranking("bic"),
                "aic": self.ranking("aic"),
                "holdout": self.ranking("holdout"),
            },
            "models": {s.model: s.to_json() for s in self.scores},
        }

    def table(self) -> str:
        """A markdown table: one row per law, best BIC first."""
        best = min((s.bic for s in self.scores if math.isfinite(s.bic)), default=0.0)
        lines = [
            "| model | status | parameters (value +- stderr) | loss | reduced "
            "chi2 | AIC | BIC | delta BIC | hold-out RMS | hold-out RMS / "
            "noise sd | hold-out error (%) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        order = self.ranking("bic")
        order += [s.model for s in self.scores if s.model not in order]
        by_model = {s.model: s for s in self.scores}
        for model in order:
            s = by_model[model]
            if s.status == "failed":
                lines.append(f"| {model} | failed: {s.error} |" + " |" * 9)
                continue
            params = ", ".join(
                f"{n} = {s.params[n]:.4g} +- {s.stderr[n]:.2g}" for n in s.names
            )
            errors = ", ".join(f"{k} {v:.4g}" for k, v in s.holdout_errors.items())
            lines.append(
                f"| {model} | {s.status} | {params} | {s.loss:.6g} | "
                f"{s.reduced_chi2:.4g} | {s.aic:.6g} | {s.bic:.6g} | "
                f"{s.bic - best:.4g} | {s.holdout_rms_m:.4g} | "
                f"{s.holdout_rms_sd:.4g} | {errors} |"
            )
        return "\n".join(lines) + "\n"


def _nan_to_none(value):
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _rms(values) -> float:
    values = np.asarray(values)
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else math.nan


def _score(model, names, report, spec, splits, solver) -> ModelScore:
    """Simulate the experiments of `spec` (law `model`, whole records) at the
    fitted values of `report` and score the fit and hold-out parts."""
    r = report.result
    k, n = len(names), report.n_residuals
    chi2 = 2.0 * r.loss
    noise_known = report.problem.noise_known
    aic, bic = information_criteria(chi2, n, k, noise_known)
    fitted = spec.with_experiments(
        e.with_system(r.systems[e.name]) for e in spec.experiments
    )
    kind = spec.experiments[0].options["kind"]
    problem = kind.problem(fitted.experiments, (), (), solver, fitting=False)
    by_name = {e.name: e for e in spec.experiments}
    curves, per_experiment, held_m, held_sd = {}, {}, [], []
    held_signals: dict = {}
    for signals in problem.signals(np.zeros((0,))):
        name = signals.name
        first = splits[name]
        columns = list(signals.measured)
        data = signals.measured[columns[0]]
        model_x = signals.simulated[columns[0]]
        curves[name] = (signals.t, data, model_x)
        residual = model_x - data
        held_m.append(residual[first:])
        held_sd.append(residual[first:] / by_name[name].noise_sd[0])
        per_experiment[name] = {
            "fit_rms_m": _rms(residual[:first]),
            "holdout_rms_m": _rms(residual[first:]),
        }
        for column in columns:
            measured, simulated = held_signals.setdefault(column, ([], []))
            measured.append(signals.measured[column][first:])
            simulated.append(signals.simulated[column][first:])
    holdout_errors = {
        column: relative_error(np.concatenate(m), np.concatenate(s))
        for column, (m, s) in held_signals.items()
    }
    return ModelScore(
        model=model,
        names=names,
        status="converged" if r.converged else "not converged",
        error="" if r.converged else r.message,
        params=dict(r.params),
        stderr=dict(report.uncertainty.stderr),
        loss=r.loss,
        samples=n,
        reduced_chi2=chi2 / max(n - k, 1),
        aic=aic,
        bic=bic,
        holdout_rms_m=_rms(np.concatenate(held_m)),
        holdout_rms_sd=_rms(np.concatenate(held_sd)),
        holdout_errors=holdout_errors,
        experiments=per_experiment,
        wall_s=r.wall_s,
        curves={e.name: curves[e.name] for e in spec.experiments if e.name in curves},
    )


def compare_models(
    spec: ExperimentFile,
    models: tuple[str, ...] = DEFAULT_MODELS,
    holdout: float = DEFAULT_HOLDOUT,
    params: dict[str, tuple[str, ...]] | None = None,
    solver: SolverConfig | None = None,
    stages=None,
    max_iterations: int | None = None,
    optimizer=None,
    progress: bool = True,
    on_model=None,
) -> Comparison:
    """Fit every law of `models` to the experiments of `spec` and score it.

    Every experiment is refitted with each law in turn (the TOML's `model`
    keys are overridden; `SystemKind.with_model` builds the law from the
    file's starting values), on the samples before its hold-out; then
    simulated over its whole record at the fitted values.

    Args:
        spec: a loaded `EXPERIMENTS.toml`.
        models: registry names of the laws (those the file's kind of system
            takes: `IDENTIFIABLE_MODELS` for open-loop records).
        holdout: fraction of each record held out of the fit, in (0, 1)
            (its last samples: `split_index`).
        params: fitted parameters by law (default `compared_parameters`, or
            the kind's own defaults: the carriage's model parameters, `n`
            and the latency; with the file's mechanism parameters,
            `mechanism_parameters`, and its `[fit] per_experiment`).
        solver: integrator (default `solver_from(spec)`).
        stages, max_iterations, optimizer: as `pipeline.fit_experiments`.
        progress: show each fit's progress bar.
        on_model: called with each `ModelScore` as it is done (optional).

    Returns:
        A `Comparison`. A law whose fit fails (its model cannot be simulated
        at the start, say) has status "failed" and the reason; the others
        are still fitted.

    Raises:
        DataError: a bad hold-out fraction, model or parameter name, a bad
            record, or a fit part shorter than `MIN_SAMPLES` samples (all
            checked before any fit starts).
    """
    holdout = check_holdout(holdout)
    if not models:
        raise DataError("--models: give at least one model")
    kind = spec.experiments[0].options["kind"]
    spec = with_records(spec)
    chosen = {}
    for model in models:
        if model not in kind.models():
            raise DataError(
                f"--models: unknown model {model!r} (allowed: "
                f"{', '.join(kind.models())})"
            )
        model_spec = spec.with_experiments(
            kind.with_model(e, model, spec.initial) for e in spec.experiments
        )
        names = (params or {}).get(model) or kind.compared_params(
            model, model_spec.experiments
        ) + mechanism_parameters(spec)
        chosen[model] = (tuple(names), model_spec)
    splits, heads = {}, []
    for experiment in spec.experiments:
        size = len(experiment.record.t)
        first = split_index(size, holdout)
        if first < MIN_SAMPLES or first >= size:
            raise DataError(
                f"experiment {experiment.name!r}: a hold-out of {holdout:g} leaves "
                f"{first} of {size} samples to fit (at least "
                f"{MIN_SAMPLES}) and {size - first} to score (at least 1)"
            )
        splits[experiment.name] = first
        heads.append(kind.head(experiment.record, first))
    solver = solver_from(spec) if solver is None else solver
    for model, (names, model_spec) in chosen.items():
        # every name checked before any fit starts
        from .pipeline import file_problem

        file_problem(
            model_spec.with_experiments(
                e.with_record(h) for e, h in zip(model_spec.experiments, heads)
            ),
            names,
            solver,
            source=f"--params for {model}",
        )
    scores = []
    for model in models:
        names, model_spec = chosen[model]
        try:
            report = fit_experiments(
                model_spec,
                params=names,
                solver=solver,
                stages=stages,
                progress=progress,
                max_iterations=max_iterations,
                optimizer=optimizer,
                records=heads,
                follow_up=False,
            )
            score = _score(
                model, report.result.names, report, model_spec, splits, solver
            )
        except (FitFailed, DataError, FloatingPointError, RuntimeError) as error:
            message = str(error).splitlines()[0] if str(error) else type(error).__name__
            score = ModelScore(model=model, names=names, status="failed", error=message)
        scores.append(score)
        if on_model is not None:
            on_model(score)
    return Comparison(
        scores=scores,
        holdout=holdout,
        split_times={
            e.name: float(e.record.t[splits[e.name]]) for e in spec.experiments
        },
        noise_known=all(e.noise_sd_given for e in spec.experiments),
        main_signal=kind.main_signal,
    )
