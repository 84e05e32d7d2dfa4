"""Model comparison: several friction laws fitted to the same experiments.

Each law is fitted by the one fit engine (`pipeline.fit_experiments`) to the
first part of every record, then simulated over the whole record with the
fitted parameters and scored on the part it never saw (the hold-out, the last
third by default). The fit part gives the loss, the reduced chi-square and
the information criteria; the hold-out gives an error that does not reward
parameters spent on noise.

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

import jax.numpy as jnp
import numpy as np

from frictionjax import SolverConfig
from frictionjax.models import friction_parameters

from .experiments import (
    IDENTIFIABLE_MODELS,
    MIN_SAMPLES,
    DataError,
    ExperimentFile,
    Record,
    check_fit_params,
    read_record,
)
from .fit import DEFAULT_STAGES, FitFailed
from .model import make_batches, simulated_positions
from .pipeline import fit_experiments, solver_from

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
        holdout_rms_m: RMS of `x_model - x_data` over every held-out sample, m.
        holdout_rms_sd: the same residuals divided by each experiment's
            noise_sd (dimensionless; about 1 for a law that predicts to the
            noise level).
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
    """

    scores: list
    holdout: float
    split_times: dict
    noise_known: bool

    def ranking(self, key: str) -> list[str]:
        """The laws that did not fail, best (lowest `key`) first: `key` is
        "bic", "aic" or "holdout_rms_sd"."""
        usable = [s for s in self.scores if math.isfinite(getattr(s, key))]
        return [s.model for s in sorted(usable, key=lambda s: getattr(s, key))]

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
                "holdout": self.ranking("holdout_rms_sd"),
            },
            "models": {s.model: s.to_json() for s in self.scores},
        }

    def table(self) -> str:
        """A markdown table: one row per law, best BIC first."""
        best = min((s.bic for s in self.scores if math.isfinite(s.bic)), default=0.0)
        lines = [
            "| model | status | parameters (value +- stderr) | loss | reduced "
            "chi2 | AIC | BIC | delta BIC | hold-out RMS, um | hold-out RMS / "
            "noise sd |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        order = self.ranking("bic")
        order += [s.model for s in self.scores if s.model not in order]
        by_model = {s.model: s for s in self.scores}
        for model in order:
            s = by_model[model]
            if s.status == "failed":
                lines.append(f"| {model} | failed: {s.error} |" + " |" * 8)
                continue
            params = ", ".join(
                f"{n} = {s.params[n]:.4g} +- {s.stderr[n]:.2g}" for n in s.names
            )
            lines.append(
                f"| {model} | {s.status} | {params} | {s.loss:.6g} | "
                f"{s.reduced_chi2:.4g} | {s.aic:.6g} | {s.bic:.6g} | "
                f"{s.bic - best:.4g} | {1e6 * s.holdout_rms_m:.4g} | "
                f"{s.holdout_rms_sd:.4g} |"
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


def _score(model, names, report, spec, records, splits, solver) -> ModelScore:
    """Simulate `spec` (experiments of law `model`) over the full `records`
    at the fitted values of `report` and score the fit and hold-out parts."""
    r = report.result
    k, n = len(names), report.n_residuals
    chi2 = 2.0 * r.loss
    noise_known = all(e.noise_sd_given for e in spec.experiments)
    aic, bic = information_criteria(chi2, n, k, noise_known)
    values = dict(spec.initial) | r.params
    batches = make_batches(spec.experiments, records, values)
    fitted = jnp.asarray([r.params[name] for name in names])
    by_name = {e.name: e for e in spec.experiments}
    curves, per_experiment, held_m, held_sd = {}, {}, [], []
    for batch in batches:
        x, _ = simulated_positions(batch, names, fitted, solver)
        x = np.asarray(x)
        for i, name in enumerate(batch.names):
            t, x_data = np.asarray(batch.ts[i]), np.asarray(batch.x[i])
            curves[name] = (t, x_data, x[i])
            residual = x[i] - x_data
            first = splits[name]
            held_m.append(residual[first:])
            held_sd.append(residual[first:] / by_name[name].noise_sd)
            per_experiment[name] = {
                "fit_rms_m": _rms(residual[:first]),
                "holdout_rms_m": _rms(residual[first:]),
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
        experiments=per_experiment,
        wall_s=r.wall_s,
        curves={e.name: curves[e.name] for e in spec.experiments},
    )


def compare_models(
    spec: ExperimentFile,
    models: tuple[str, ...] = DEFAULT_MODELS,
    holdout: float = DEFAULT_HOLDOUT,
    params: dict[str, tuple[str, ...]] | None = None,
    solver: SolverConfig | None = None,
    stages=DEFAULT_STAGES,
    max_iterations: int = 50,
    optimizer=None,
    progress: bool = True,
    on_model=None,
) -> Comparison:
    """Fit every law of `models` to the experiments of `spec` and score it.

    Every experiment is refitted with each law in turn (the TOML's `model`
    keys are overridden), from the `[initial]` values, on the samples before
    its hold-out; then simulated over its whole record at the fitted values.

    Args:
        spec: a loaded `EXPERIMENTS.toml`.
        models: registry names of the laws (`IDENTIFIABLE_MODELS`).
        holdout: fraction of each record held out of the fit, in (0, 1)
            (its last samples: `split_index`).
        params: fitted parameters by law (default `compared_parameters`).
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
    chosen = {}
    for model in models:
        if model not in IDENTIFIABLE_MODELS:
            raise DataError(f"--models: unknown model {model!r}")
        names = (params or {}).get(model) or compared_parameters(model)
        experiments = [dataclasses.replace(e, model=model) for e in spec.experiments]
        source = f"--params for {model}"
        chosen[model] = (check_fit_params(names, experiments, source), experiments)
    records = [read_record(e.data) for e in spec.experiments]
    splits = {}
    for experiment, record in zip(spec.experiments, records):
        first = split_index(record.t.size, holdout)
        if first < MIN_SAMPLES or first >= record.t.size:
            raise DataError(
                f"experiment {experiment.name!r}: a hold-out of {holdout:g} leaves "
                f"{first} of {record.t.size} samples to fit (at least "
                f"{MIN_SAMPLES}) and {record.t.size - first} to score (at least 1)"
            )
        splits[experiment.name] = first
    fit_records = [
        Record(t=r.t[: splits[e.name]], x=r.x[: splits[e.name]])
        for e, r in zip(spec.experiments, records)
    ]
    solver = solver_from(spec) if solver is None else solver
    scores = []
    for model in models:
        names, experiments = chosen[model]
        model_spec = dataclasses.replace(spec, experiments=experiments)
        try:
            report = fit_experiments(
                model_spec,
                params=names,
                solver=solver,
                stages=stages,
                progress=progress,
                max_iterations=max_iterations,
                optimizer=optimizer,
                records=fit_records,
            )
            score = _score(model, names, report, model_spec, records, splits, solver)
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
            e.name: float(r.t[splits[e.name]])
            for e, r in zip(spec.experiments, records)
        },
        noise_known=all(e.noise_sd_given for e in spec.experiments),
    )
