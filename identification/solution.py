"""What a fit returns: one typed solution for every problem and fitter."""

import enum
from dataclasses import dataclass, field

import numpy as np

from .convergence import Distance
from .uncertainty import Uncertainty


class RESULTS(enum.Enum):
    """How a fit ended (`FitSolution.result`), each with its message."""

    successful = "converged"
    max_iterations_reached = "maximum iterations reached"
    stalled = "no further decrease of the loss, above the convergence tolerance"
    simulation_failed = "the simulation failed"
    left_continuation = "the continuation stopped short of the full records"

    @property
    def message(self) -> str:
        """The result in words."""
        return self.value


def result_of(converged: bool, message: str) -> RESULTS:
    """The `RESULTS` of a stage that ended `converged` with `message`."""
    if converged:
        return RESULTS.successful
    if "maximum iterations" in message:
        return RESULTS.max_iterations_reached
    if "failed" in message or "cannot be" in message or "no finite step" in message:
        return RESULTS.simulation_failed
    if "no further decrease" in message:
        return RESULTS.stalled
    return RESULTS.left_continuation


class FitFailed(RuntimeError):
    """A fit that cannot run (the model fails at the start), or, with
    `throw=True`, one that did not converge."""


@dataclass
class StageLog:
    """What one stage of a fit did.

    Attributes:
        t_end: window end, s (the whole records for multiple shooting).
        iterations: linearisations.
        loss: `0.5*sum(r^2)` at its end (for multiple shooting, over the
            windows' data and continuity residuals).
        converged: it met its convergence test.
        params: the fitted values at its end, by name.
        kind: `"output error"` (a continuation stage), `"window states"` or
            `"multiple shooting"` (with the window count), or
            `"output error, windows joined"` (the stage after multiple
            shooting).
    """

    t_end: float
    iterations: int
    loss: float
    converged: bool
    params: dict
    kind: str = "output error"

    def to_json(self) -> dict:
        """The stage as `fit.json` writes it."""
        return {
            "t_end_s": self.t_end,
            "iterations": self.iterations,
            "loss": self.loss,
            "converged": self.converged,
            "params": self.params,
            "kind": self.kind,
        }


@dataclass
class FitSolution:
    """Outcome of `identification.fit`.

    Attributes:
        names: fitted parameters, in `theta` order.
        theta: final coordinates (`identification.transforms`).
        params: final values, by name, in their units.
        initial: starting values, by name.
        result: how the fit ended (`RESULTS`).
        message: why the last stage stopped, in words.
        loss: final `0.5*sum(r^2)` over the full records.
        uncertainty: standard errors, correlations and identifiability
            (`identification.uncertainty`).
        iterations: linearisations (or gradients) over all stages.
        loss_evaluations: trial evaluations without tangents.
        wall_s: time of the iterations, s (compilation excluded).
        compile_s: tracing (or loading a stored program) and compilation, s.
        stages: one `StageLog` per stage.
        history: loss after every accepted step.
        hessian: `J^T J` in `theta` at the result (full records).
        residuals: the residuals at the result, flattened.
        calls: how often each compiled function ran, by name.
        strategy: `"continuation"` or `"multiple-shooting"`: which gave the
            result; strategy_reason: why that strategy ran.
        samples: the number of residuals fitted.
        optimizer: the fitter's name.
        systems: every experiment's system with the fitted values, by
            experiment name (the fitted mechanism as a Module).
        convergence: how far from converged the last stage ended: its last
            step in standard errors and the predicted decrease of chi-square
            (`identification.convergence.Distance`).
        profiles: the profile likelihood of each parameter the local
            analysis did not settle, by name (`identification.profile`).
    """

    names: tuple
    theta: np.ndarray
    params: dict
    initial: dict
    result: RESULTS
    message: str
    loss: float
    uncertainty: Uncertainty | None = None
    iterations: int = 0
    loss_evaluations: int = 0
    wall_s: float = 0.0
    compile_s: float = 0.0
    stages: list = field(default_factory=list)
    history: list = field(default_factory=list)
    hessian: np.ndarray | None = None
    residuals: np.ndarray | None = None
    calls: dict = field(default_factory=dict)
    strategy: str = "continuation"
    strategy_reason: str = ""
    samples: int = 0
    optimizer: str = "lm"
    systems: dict = field(default_factory=dict)
    convergence: Distance | None = None
    profiles: dict = field(default_factory=dict)

    @property
    def unidentifiable(self) -> tuple[str, ...]:
        """The parameters whose profile stays within the joint 95 %
        threshold of the minimum a factor 10 away: the records do not
        determine them (`identification.profile`)."""
        return tuple(n for n, p in self.profiles.items() if p.identifiable is False)

    @property
    def converged(self) -> bool:
        """The last stage met its convergence test."""
        return self.result is RESULTS.successful

    @property
    def stderr(self) -> dict:
        """Standard errors by name (`uncertainty.stderr`)."""
        return {} if self.uncertainty is None else self.uncertainty.stderr

    @property
    def reduced_chi2(self) -> float:
        """`2*loss/(samples - parameters)`."""
        return 2.0 * self.loss / max(self.samples - len(self.names), 1)

    def to_json(self) -> dict:
        """The keys every `fit.json` starts with (docs/file-formats.md)."""
        u = self.uncertainty
        content = {
            "params": self.params,
            "stderr": self.stderr,
            "initial": self.initial,
            "loss": self.loss,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "converged": self.converged,
            "result": self.result.name,
            "compile_s": self.compile_s,
            "message": self.message,
        }
        if self.convergence is not None:
            content["convergence"] = {
                "last_step_stderr": json_number(self.convergence.step_se),
                "predicted_decrease_chi2": json_number(self.convergence.decrease_chi2),
            }
        if u is not None:
            content |= {
                "relative_stderr": u.relative_stderr,
                "correlation": u.correlation,
                "identifiability": {
                    "eigenvalues": u.eigenvalues,
                    "eigenvalues_note": "of J^T J in the fit's coordinates "
                    "(log(params) for positive ones): 1/relative variance",
                    "condition_number": u.condition_number,
                    "worst_direction": u.worst_direction,
                    "worst_direction_relative_stderr": u.worst_direction_stderr,
                    "unidentifiable": list(self.unidentifiable),
                    "profiles": {n: p.to_json() for n, p in self.profiles.items()},
                },
                "noise_scale": u.noise_scale,
            }
        content |= {
            "optimizer": self.optimizer,
            "strategy": self.strategy,
            "strategy_reason": self.strategy_reason,
            "loss_evaluations": self.loss_evaluations,
            "samples": self.samples,
            "reduced_chi2": self.reduced_chi2,
            "stages": [s.to_json() for s in self.stages],
        }
        return content


def json_number(value: float) -> float | None:
    """`value`, or `None` (JSON null) where it is not finite."""
    return float(value) if np.isfinite(value) else None
