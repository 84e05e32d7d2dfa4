"""From an `EXPERIMENTS.toml` to a fit report: the steps `frictionjax fit` runs."""

from dataclasses import dataclass

import numpy as np

from frictionjax import SolverConfig

from .experiments import (
    MODEL_PARAMETERS,
    DataError,
    ExperimentFile,
    check_fit_params,
    read_record,
)
from .fit import DEFAULT_STAGES, FitResult, Problem, fit
from .model import make_batches
from .uncertainty import Uncertainty, gauss_newton_uncertainty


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


@dataclass
class FitReport:
    """A finished fit with its uncertainty and the fitted curves.

    Attributes:
        spec: the experiments file.
        result: the `FitResult`.
        uncertainty: standard errors and identifiability.
        curves: `{name: (t, x_data, x_model)}` per experiment, s and m.
        known: every friction parameter not fitted, at its held value, SI.
        solver: the `SolverConfig` used.
        n_residuals: number of samples fitted.
    """

    spec: ExperimentFile
    result: FitResult
    uncertainty: Uncertainty
    curves: dict
    known: dict
    solver: SolverConfig
    n_residuals: int
    optimizer: str = "lm"

    def to_json(self) -> dict:
        """The `fit.json` content (the keys every fit writes first; see
        docs/file-formats.md)."""
        r, u = self.result, self.uncertainty
        per_experiment = {}
        by_name = {e.name: e for e in self.spec.experiments}
        for name, (_, x_data, x_model) in self.curves.items():
            rms = float(np.sqrt(np.mean(np.square(x_model - x_data))))
            per_experiment[name] = {
                "rms_residual_m": rms,
                "noise_sd_m": by_name[name].noise_sd,
                "samples": int(x_data.size),
            }
        return {
            "params": r.params,
            "stderr": u.stderr,
            "initial": r.initial,
            "loss": r.loss,
            "iterations": r.iterations,
            "wall_s": r.wall_s,
            "converged": r.converged,
            "compile_s": r.compile_s,
            "message": r.message,
            "relative_stderr": u.relative_stderr,
            "correlation": u.correlation,
            "identifiability": {
                "eigenvalues": u.eigenvalues,
                "eigenvalues_note": "of J^T J in log(params): 1/relative variance",
                "condition_number": u.condition_number,
                "worst_direction": u.worst_direction,
                "worst_direction_relative_stderr": u.worst_direction_stderr,
            },
            "noise_scale": u.noise_scale,
            "known": self.known,
            "optimizer": self.optimizer,
            "strategy": r.strategy,
            "strategy_reason": r.strategy_reason,
            "loss_evaluations": r.loss_evaluations,
            "samples": self.n_residuals,
            "reduced_chi2": 2.0 * r.loss / max(self.n_residuals - len(r.names), 1),
            "stages": [
                {
                    "t_end_s": s.t_end,
                    "iterations": s.iterations,
                    "loss": s.loss,
                    "converged": s.converged,
                    "params": s.params,
                    "kind": s.kind,
                }
                for s in r.stages
            ],
            "solver": {
                "solver": type(self.solver.solver).__name__,
                "rtol": self.solver.rtol,
                "atol": self.solver.atol,
            },
            "experiments": per_experiment,
        }


def fit_experiments(
    spec: ExperimentFile,
    params: tuple | None = None,
    solver: SolverConfig | None = None,
    stages=DEFAULT_STAGES,
    progress: bool = True,
    max_iterations: int = 50,
    optimizer=None,
    strategy: str | None = None,
    window_samples: int | None = None,
    records: list | None = None,
) -> FitReport:
    """Read the records of `spec`, fit `params` jointly, and summarise.

    Args:
        spec: a loaded `EXPERIMENTS.toml`.
        params: names to fit (default: `[fit] params`, i.e. sigma0, sigma1,
            Fs, Vs); every other friction parameter stays at its `[initial]`
            value.
        solver: integrator (default `solver_from(spec)`).
        stages: the record-length continuation (see `fit`).
        progress: show a progress bar.
        max_iterations: the most iterations per stage.
        optimizer: "lm", "lbfgs", "adam" or an optax transformation (see
            `fit`); default `[fit] optimizer` of the file, else "lm".
        strategy: "auto", "continuation" or "multiple-shooting" (see `fit`);
            default `[fit] strategy`, else "auto".
        window_samples: samples per multiple-shooting window; default
            `[fit] window_samples`, else 200.
        records: the experiments' `Record`s in file order (default: read
            from their CSV files); `identification.compare` passes the first
            part of each record.

    Raises:
        DataError: a bad record or parameter name.
        FitFailed: the model cannot be simulated at the start.
    """
    if params:
        names = check_fit_params(params, spec.experiments, "--params")
    else:
        names = check_fit_params(
            spec.fit_params, spec.experiments, f"{spec.path}: [fit] params"
        )
    solver = solver_from(spec) if solver is None else solver
    if records is None:
        records = [read_record(e.data) for e in spec.experiments]
    batches = make_batches(spec.experiments, records, spec.initial)
    problem = Problem(batches=batches, names=names, solver=solver)
    noise_given = all(e.noise_sd_given for e in spec.experiments)
    result = fit(
        problem,
        spec.initial,
        stages=stages,
        progress=progress,
        max_iterations=max_iterations,
        optimizer=spec.optimizer if optimizer is None else optimizer,
        strategy=spec.strategy if strategy is None else strategy,
        window_samples=(
            spec.window_samples if window_samples is None else window_samples
        ),
        noise_known=noise_given,
    )
    chosen = spec.optimizer if optimizer is None else optimizer
    optimizer_name = chosen if isinstance(chosen, str) else type(chosen).__name__
    n = problem.size
    noise_scale = 1.0 if noise_given else 2.0 * result.loss / max(n - len(names), 1)
    uncertainty = gauss_newton_uncertainty(
        names, result.params, result.hessian, noise_scale
    )
    curves = {}
    for batch, r in zip(batches, problem.split_residuals(result.residuals)):
        x_data = np.asarray(batch.x)
        x_model = x_data + r / np.asarray(batch.weight)[:, None]
        # index on the host: indexing the JAX array compiles a gather per shape
        ts = np.asarray(batch.ts)
        for i, name in enumerate(batch.names):
            curves[name] = (ts[i], x_data[i], x_model[i])
    curves = {e.name: curves[e.name] for e in spec.experiments}
    models = {e.model for e in spec.experiments}
    known = {
        name: spec.initial[name]
        for model in sorted(models)
        for name in MODEL_PARAMETERS[model]
        if name not in names
    }
    return FitReport(
        spec=spec,
        result=result,
        uncertainty=uncertainty,
        curves=curves,
        known=known,
        solver=solver,
        n_residuals=n,
        optimizer=optimizer_name,
    )
