"""Weighted least squares through the diffrax solver: the fit's front end.

The fitted friction parameters live in log space (`theta = log(p)`), so every
step is relative and positivity holds. The optimizer is chosen by name or
passed in (`fit(..., optimizer=...)`):

- `"lm"` (default): the project's Levenberg-Marquardt
  (`levenberg_marquardt.py`); each iteration takes one forward-mode Jacobian
  of the weighted residuals (`jax.jacfwd` through `diffeqsolve` with
  `diffrax.ForwardMode`), one step with Marquardt's diagonal scaling, and one
  simulation per trial step (with its tangents where the last trial was
  accepted, so an accepted trial is not simulated twice);
- `"gauss-newton"`: optimistix's Gauss-Newton on the same Jacobians
  (`optimistix_stage.py`);
- `"lbfgs"`, `"adam"` or any `optax.GradientTransformation`: optax on
  reverse-mode gradients (`optax_stage.py`).

Levenberg-Marquardt is the default because it was the fastest to the same
minimum on the short joint example (`benchmarks/fit_optimizers.py`; the table
is in `identification/examples/README.md`): with four parameters a forward-mode
Jacobian costs about as much as one reverse pass, and a Gauss-Newton step
uses it far better than a quasi-Newton one.

Output error on stick-slip records is non-convex in (Fs, Vs): the phase of the
slip cycles moves with them. The fit therefore runs as a continuation in
record length (`stages`): it first fits only the first part of every record,
where the phases have not had time to drift apart, and lengthens the window
stage by stage, warm-starting each from the last. The window end is a traced
value, so every stage reuses one compiled residual and Jacobian.

Where no early part of the records pins the parameters (stick-slip records
alone, whose first seconds are all sticking), the continuation decorrelates
too; `strategy="auto"` sees it in a stage's residuals (`decorrelation`) and
fits by multiple shooting instead (`multiple_shooting.py`), joining the
windows by a last output-error stage on the full records.
"""

import time
from dataclasses import dataclass, field
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from frictionjax import SolverConfig
from frictionjax._exported import ProgramCache, compile_tree, source_digest

from .experiments import DEFAULT_WINDOW_SAMPLES, OPTIMIZER_NAMES, STRATEGIES
from .levenberg_marquardt import MAX_LOG_STEP, StartFailed, levenberg_marquardt
from .model import batch_residuals
from .multiple_shooting import multiple_shooting
from .optax_stage import (
    PRECONDITIONED,
    named_optimizer,
    optax_stage,
)
from .optimistix_stage import OPTIMISTIX_SOLVERS, optimistix_stage

#: Default continuation: fractions of the longest record fitted at each stage.
DEFAULT_STAGES = (0.125, 0.25, 0.5, 1.0)


class Problem(eqx.Module):
    """A weighted least-squares problem over batches of experiments.

    Attributes:
        batches: the `ExperimentBatch`es (systems carry the known values of
            every parameter not fitted).
        names: the fitted friction parameters (static).
        solver: the integrator for every simulation.
    """

    batches: list
    names: tuple = eqx.field(static=True)
    solver: SolverConfig

    def residuals(
        self, theta: Float[Array, " p"], t_end=None, adjoint=None
    ) -> tuple[Float[Array, " m"], Array]:
        """All weighted residuals, flattened, at `theta = log(params)`; and
        whether every simulation succeeded. Samples after `t_end` (s) are 0."""
        if adjoint is None:
            adjoint = diffrax.RecursiveCheckpointAdjoint()
        values = jnp.exp(theta)
        parts, oks = [], []
        for batch in self.batches:
            r, ok = batch_residuals(
                batch, self.names, values, self.solver, adjoint, t_end
            )
            parts.append(r.reshape(-1))
            oks.append(jnp.all(ok))
        return jnp.concatenate(parts), jnp.all(jnp.stack(oks))

    @property
    def size(self) -> int:
        """Number of residuals."""
        return sum(b.size for b in self.batches)

    def split_residuals(self, residuals) -> list[np.ndarray]:
        """The flattened `residuals` of `residuals()` as one array per batch,
        shaped like its records (experiments, samples)."""
        parts, offset = [], 0
        for batch in self.batches:
            part = np.asarray(residuals[offset : offset + batch.size])
            parts.append(part.reshape(batch.x.shape))
            offset += batch.size
        return parts


def _loss_of(residual):
    return 0.5 * jnp.sum(jnp.square(residual))


@eqx.filter_jit
def loss(problem: Problem, theta: Float[Array, " p"], t_end=None):
    """`0.5*sum(r^2)` of the weighted residuals, and the success flag."""
    r, ok = problem.residuals(theta, t_end)
    return _loss_of(r), ok


@eqx.filter_jit
def linearize(problem: Problem, theta: Float[Array, " p"], t_end=None):
    """Residuals, their Jacobian with respect to `theta` (forward mode through
    the solver) and the success flag."""

    def f(th):
        r, ok = problem.residuals(th, t_end, diffrax.ForwardMode())
        return r, (r, ok)

    jacobian, (r, ok) = jax.jacfwd(f, has_aux=True)(theta)
    return r, jacobian, ok


@eqx.filter_jit
def normal_equations(problem: Problem, theta: Float[Array, " p"], t_end=None):
    """Loss, gradient `J^T r`, Gauss-Newton matrix `J^T J` (all in `theta`),
    the success flag and the residuals; the Jacobian never leaves the device."""
    r, jacobian, ok = linearize(problem, theta, t_end)
    return _loss_of(r), jacobian.T @ r, jacobian.T @ jacobian, ok, r


#: The functions `_Clock` compiles ahead of time, through stored programs.
_STORED = (loss, normal_equations)


@dataclass
class StageLog:
    """What one stage of a fit did.

    Attributes:
        t_end: window end, s (the whole records for multiple shooting).
        iterations: linearisations.
        loss: `0.5*sum(r^2)` at its end (for multiple shooting, over the
            windows' data and continuity residuals).
        converged: it met its convergence test.
        params: the fitted values at its end, SI.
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


@dataclass
class FitResult:
    """Outcome of `fit`.

    Attributes:
        names: fitted parameters.
        theta: final `log(params)`.
        params: final values, SI.
        initial: starting values, SI.
        loss: final `0.5*sum(r^2)` over the full records.
        iterations: Jacobian evaluations over all stages.
        loss_evaluations: trial-step simulations over all stages.
        converged: the last stage met the convergence test.
        wall_s: time of the iterations, s (compilation excluded).
        compile_s: tracing (or loading a stored program) and compilation,
            s: for `loss` and `normal_equations`, their ahead-of-time
            compilation; for the other jitted functions, the first call less
            the time of a second, identical call.
        stages: one `StageLog` per stage.
        history: loss after every accepted step.
        message: why the fit stopped.
        hessian: `J^T J` in `theta` at the result (full records).
        residuals: weighted residuals at the result, flattened batch by batch.
        calls: how often each compiled function ran, by name:
            `normal_equations` (one simulation with 1 + p tangents),
            `loss` (one simulation), `_value_and_grad` and `_update` (one
            reverse pass each; `_update` also runs an optax line search,
            whose extra reverse passes are in `linesearch_steps`), `_solve`
            (one optimistix solve), `shooting_normal_equations` and
            `shooting_loss` (one simulation of every multiple-shooting
            window, with or without its tangents).
        strategy: `"continuation"` or `"multiple-shooting"`: which gave the
            result.
        strategy_reason: why that strategy ran (requested, or what `auto`
            saw).
    """

    names: tuple
    theta: np.ndarray
    params: dict
    initial: dict
    loss: float
    iterations: int
    loss_evaluations: int
    converged: bool
    wall_s: float
    compile_s: float
    stages: list = field(default_factory=list)
    history: list = field(default_factory=list)
    message: str = ""
    hessian: np.ndarray | None = None
    residuals: np.ndarray | None = None
    calls: dict = field(default_factory=dict)
    strategy: str = "continuation"
    strategy_reason: str = ""


class FitFailed(RuntimeError):
    """The fit could not evaluate the model (a failed simulation at the start)."""


def checked_normal_equations(problem, theta, t_end, clock):
    """Loss, gradient, Gauss-Newton matrix and residuals at `theta` (NumPy),
    timed by `clock`; `ok` is False if the simulation failed or any of them
    is not finite."""
    value, gradient, hessian, ok, r = clock.timed(
        normal_equations, problem, jnp.asarray(theta), jnp.asarray(t_end, dtype=float)
    )
    value = float(value)
    gradient, hessian = np.asarray(gradient), np.asarray(hessian)
    ok = bool(ok) and all(np.all(np.isfinite(a)) for a in (value, gradient, hessian))
    return value, gradient, hessian, ok, np.asarray(r)


def _levenberg_marquardt_stage(
    problem,
    theta,
    t_end,
    max_iterations,
    loss_rtol,
    param_atol,
    decrement_tol,
    progress,
    history,
    clock,
    stop=None,
):
    """One stage of Levenberg-Marquardt on `problem` windowed at `t_end`;
    returns (theta, loss, iterations, loss evaluations, {"hessian",
    "residuals"} at theta, converged, message). `stop` may end it early
    (`levenberg_marquardt`)."""
    t_arg = jnp.asarray(t_end, dtype=float)
    # A trial that follows an accepted one is linearised at once: where it
    # is accepted too (every trial of the joint example is), the
    # Levenberg-Marquardt loop asks for that linearisation next and gets it
    # without simulating the trial a second time. After a rejection, trials
    # are simulated without tangents (`loss`) until one is accepted, so a
    # run of rejections costs at most one Jacobian; the `loss` program is
    # compiled only once a trial is rejected.
    pending = {}
    accepting = [True]

    def linearized(th):
        key = np.asarray(th).tobytes()
        out = pending.pop(key, None)
        pending.clear()
        if out is None:
            out = checked_normal_equations(problem, th, t_arg, clock)
        accepting[0] = True
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{out[0]:.6g}", t_end=f"{t_end:.3g}s")
        return out

    def trial_loss(th):
        pending.clear()
        if accepting[0]:
            out = checked_normal_equations(problem, th, t_arg, clock)
            pending[np.asarray(th).tobytes()] = out
            # rejected unless linearized() takes it up next
            accepting[0] = False
            return out[0], out[3]
        value, ok = clock.timed(loss, problem, jnp.asarray(th), t_arg)
        return float(value), bool(ok)

    return levenberg_marquardt(
        linearized,
        trial_loss,
        theta,
        max_iterations,
        loss_rtol,
        param_atol,
        decrement_tol,
        history,
        stop,
        MAX_LOG_STEP,
    )


def _optax_transformation(optimizer) -> optax.GradientTransformation | None:
    """`None` for Levenberg-Marquardt, else the optax transformation."""
    if isinstance(optimizer, optax.GradientTransformation):
        return optimizer
    if optimizer == "lm" or optimizer in OPTIMISTIX_SOLVERS:
        return None
    if optimizer in OPTIMIZER_NAMES:
        return named_optimizer(optimizer)
    raise ValueError(
        f"optimizer must be one of {list(OPTIMIZER_NAMES)} or an "
        f"optax.GradientTransformation, got {optimizer!r}"
    )


class _Clock:
    """Compilation and run time of the jitted functions, apart."""

    def __init__(self):
        self.seen = set()
        self.compile_s = 0.0
        self.run_s = 0.0
        self.calls: dict = {}

    def timed(self, fn, *args):
        """`fn(*args)`, finished. The output-error functions (`loss`,
        `normal_equations`) are compiled ahead of their first call, through
        a stored `jax.export` program where the persistent cache is on, so
        a warm start skips tracing them (`_stored_program`). For any other
        `fn`, the first call traces and compiles, and a second, identical
        call splits compilation from running (and is not counted in
        `calls`)."""
        name = getattr(fn, "__name__", type(fn).__name__)
        self.calls[name] = self.calls.get(name, 0) + 1
        if fn in _STORED:
            program = self._stored_program(fn, name, args)
            start = time.perf_counter()
            out = jax.block_until_ready(program(*args))
            self.run_s += time.perf_counter() - start
            return out
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        first = time.perf_counter() - start
        if fn in self.seen:
            self.run_s += first
            return out
        self.seen.add(fn)
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        second = time.perf_counter() - start
        self.compile_s += max(first - second, 0.0)
        self.run_s += second
        return out

    def _stored_program(self, fn, name, args):
        """The compiled `fn` for arguments shaped like `args`, made once per
        process and kept for later fits of the same shapes (its making is
        counted as compilation)."""
        shapes = jax.tree.map(
            lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype) if eqx.is_array(a) else a,
            args,
        )
        key = (fn, repr(shapes))
        kept = key in _PROGRAMS
        start = time.perf_counter()
        program = _PROGRAMS.get(
            key,
            lambda: compile_tree(
                f"fit_{name}",
                fn,
                args,
                key=f"identification.fit.{name}\n{source_digest(_SOURCE)}",
            ),
        )
        if not kept:
            self.compile_s += time.perf_counter() - start
        return program


#: Compiled `loss` and `normal_equations` programs of this process, by
#: function and argument shapes (static fields included): a second fit of
#: the same problem shapes compiles nothing, as the jitted functions' own
#: caches did (`frictionjax.clear_caches` empties it).
_PROGRAMS = ProgramCache(16)


#: Where `identification`'s source lies: its digest keys the stored programs.
_SOURCE = Path(__file__).resolve().parent


#: `auto` also leaves the continuation where a stage moves a parameter by more
#: than this factor from its start (on stick-slip records alone the first
#: window is all sticking, and its fit ran sigma1 down twelve decades, each
#: step slower than the last as Vs fell). The joint and linkage-only examples
#: move no parameter by more than a factor 1.4.
RUNAWAY_FACTOR = 10.0

#: The plain fit's residuals count as decorrelated (`decorrelation`) where
#: their reduced chi-square exceeds this...
DECORRELATED_CHI2 = 4.0
#: ...and their lag-1 autocorrelation this.
DECORRELATED_AUTOCORRELATION = 0.5


def decorrelation(
    problem: Problem, residuals: np.ndarray, t_end: float
) -> tuple[float, float]:
    """Reduced chi-square and lag-1 autocorrelation of the weighted
    `residuals` of `problem` (flattened batch by batch) over the samples up
    to `t_end` (s).

    Where the model's slips have drifted out of phase with the data's, the
    residuals are the difference of two staircases: far above the noise
    (chi-square) and smooth from sample to sample (autocorrelation near 1).
    White noise gives about 1 and 0.
    """
    square, lagged, count = 0.0, 0.0, 0
    for batch, r in zip(problem.batches, problem.split_residuals(residuals)):
        active = np.asarray(batch.ts) <= t_end
        r = np.where(active, r, 0.0)
        square += float(np.sum(r * r))
        lagged += float(np.sum(r[:, 1:] * r[:, :-1]))
        count += int(np.sum(active))
    chi2 = square / max(count - len(problem.names), 1)
    return chi2, lagged / max(square, 1e-300)


def fit(
    problem: Problem,
    initial: dict,
    stages=DEFAULT_STAGES,
    max_iterations: int = 50,
    loss_rtol: float = 1e-8,
    param_atol: float = 1e-6,
    decrement_tol: float = 1e-2,
    progress: bool = True,
    optimizer: str | optax.GradientTransformation = "lm",
    strategy: str = "auto",
    window_samples: int = DEFAULT_WINDOW_SAMPLES,
    noise_known: bool = True,
) -> FitResult:
    """Fit `problem.names` with a continuation in record length, or by
    multiple shooting where that fails.

    Args:
        problem: batches, fitted names, solver.
        initial: starting value of each fitted parameter, SI (> 0).
        optimizer: `"lm"` (default): Levenberg-Marquardt with Marquardt's
            scaling, forward-mode Jacobians; `"gauss-newton"`: optimistix's
            Gauss-Newton on the same Jacobians (`optimistix_stage`);
            `"lbfgs"` or `"adam"`: the optax
            transformations of `identification.optax_stage.OPTAX_OPTIMIZERS`
            on reverse-mode gradients; or any `optax.GradientTransformation`
            (made once and passed in, e.g. `optax.lbfgs()`), which runs in
            log(params). `"lbfgs"` runs preconditioned by the Gauss-Newton
            matrix of each stage's start (`optax_stage`). For optax,
            `max_iterations` counts gradients and only `decrement_tol` judges
            convergence.
        stages: fractions of the longest record fitted in turn (the last
            should be 1.0); `(1.0,)` fits the full records at once.
        max_iterations: the most Jacobians per stage.
        loss_rtol: converged when an accepted step lowers the loss by less
            than this fraction...
        param_atol: ...and changes no `log(param)` by more than this (a
            relative change of the parameter); or when
        decrement_tol: the remaining Gauss-Newton step is shorter than this,
            in standard errors (`sqrt(g^T H^-1 g)`). Intermediate stages
            use loose tolerances (1e-4, 1e-3, 1 standard error): they only
            need to bring the next stage near its minimum.
        progress: show a tqdm progress bar (one tick per iteration).
        strategy: `"continuation"`: the stages above; `"multiple-shooting"`:
            multiple shooting on windows of `window_samples` samples
            (`identification.multiple_shooting`, always by
            Levenberg-Marquardt), then one output-error stage on the full
            records by `optimizer`; `"auto"` (default): the continuation,
            switching to multiple shooting from `initial` where a stage's
            residuals are decorrelated (`decorrelation`: reduced chi-square
            above `DECORRELATED_CHI2` with lag-1 autocorrelation above
            `DECORRELATED_AUTOCORRELATION`; the chi-square test needs
            `noise_known`), where a stage moves a parameter by more than
            `RUNAWAY_FACTOR` from `initial`, or where a stage cannot start
            from the last one's result.
        window_samples: samples per multiple-shooting window.
        noise_known: the residuals are weighted by the true noise levels, so
            a reduced chi-square far above 1 means a misfit.

    Returns:
        A `FitResult`; `converged` says whether the final stage met the test;
        `strategy` says which strategy gave it, and why.

    Raises:
        FitFailed: the simulation fails at the starting parameters.
        ValueError: an unknown `strategy` or optimizer.
    """
    from tqdm.auto import tqdm

    if strategy not in STRATEGIES:
        raise ValueError(
            f"strategy must be one of {list(STRATEGIES)}, got {strategy!r}"
        )
    transformation = _optax_transformation(optimizer)
    precondition = isinstance(optimizer, str) and optimizer in PRECONDITIONED
    names = problem.names
    start = np.log(np.asarray([initial[n] for n in names], dtype=float))
    theta = start
    longest = max(float(np.max(b.ts)) for b in problem.batches)
    clock = _Clock()
    history: list = []
    logs = []
    totals = [0, 0]
    bar = tqdm(total=None, desc="fit", unit="it", disable=not progress, leave=False)
    converged, message, state = False, "", {}
    reason = f"{strategy} (requested)"

    def runaway(theta):
        """What moved by more than `RUNAWAY_FACTOR` from the start, if any."""
        away = np.abs(np.asarray(theta) - start) > np.log(RUNAWAY_FACTOR)
        if not np.any(away):
            return None
        return "moved " + ", ".join(
            f"{n} {initial[n]:.4g} -> {np.exp(t):.4g}"
            for n, t, a in zip(names, theta, away)
            if a
        )

    def output_error(theta, fraction, kind, stop=None):
        last = fraction >= 1.0
        t_end = longest if last else fraction * longest
        # The optimizer's stage runner; `stop` is heeded by Levenberg-Marquardt only.
        if optimizer in OPTIMISTIX_SOLVERS:
            outcome = optimistix_stage(
                problem,
                optimizer,
                theta,
                t_end,
                max_iterations,
                1e-8 if last else 1e-4,
                decrement_tol if last else 1.0,
                lambda th, t=t_end: checked_normal_equations(problem, th, t, clock),
                clock,
                bar,
            )
        elif transformation is None:
            outcome = _levenberg_marquardt_stage(
                problem,
                theta,
                t_end,
                max_iterations,
                loss_rtol if last else 1e-4,
                param_atol if last else 1e-3,
                decrement_tol if last else 1.0,
                bar,
                history,
                clock,
                stop,
            )
        else:
            outcome = optax_stage(
                problem,
                transformation,
                theta,
                t_end,
                max_iterations,
                decrement_tol if last else 1.0,
                lambda th, t=t_end: checked_normal_equations(problem, th, t, clock),
                clock,
                bar,
                history,
                precondition=precondition,
            )
        theta, value, iterations, evaluations, state, converged, message = outcome
        totals[0] += iterations
        totals[1] += evaluations
        logs.append(
            StageLog(
                t_end=t_end,
                iterations=iterations,
                loss=value,
                converged=converged,
                params=dict(zip(names, np.exp(theta).tolist())),
                kind=kind,
            )
        )
        return theta, state, converged, message, t_end

    try:
        chosen = strategy
        if strategy in ("auto", "continuation"):
            for index, fraction in enumerate(stages):
                try:
                    theta, state, converged, message, t_end = output_error(
                        theta,
                        fraction,
                        "output error",
                        stop=runaway if strategy == "auto" else None,
                    )
                except StartFailed:
                    if index == 0:
                        raise
                    # The last stage's result cannot be linearised over the
                    # longer window: the continuation has failed, not the
                    # model at the user's start.
                    converged = False
                    message = (
                        "the simulation or its sensitivities failed at the start "
                        f"of the stage to {min(fraction, 1.0) * longest:.4g} s "
                        "(the previous stage's result)"
                    )
                    if strategy == "auto":
                        chosen = "multiple-shooting"
                        reason = f"auto: {message}"
                    break
                if strategy != "auto":
                    continue
                moved = runaway(theta)
                if moved:
                    chosen = "multiple-shooting"
                    reason = (
                        f"auto: the stage to {t_end:.4g} s {moved} (more than a "
                        f"factor {RUNAWAY_FACTOR:g}): its window does not "
                        "determine them"
                    )
                    break
                chi2, rho = decorrelation(problem, state["residuals"], t_end)
                if (
                    noise_known
                    and chi2 > DECORRELATED_CHI2
                    and rho > DECORRELATED_AUTOCORRELATION
                ):
                    chosen = "multiple-shooting"
                    reason = (
                        f"auto: the residuals of the stage to {t_end:.4g} s are "
                        f"decorrelated (reduced chi-square {chi2:.3g}, lag-1 "
                        f"autocorrelation {rho:.3f})"
                    )
                    break
            else:
                # An unconverged fit whose residuals are not decorrelated
                # (an iteration cap, a flat loss) is left as it is: multiple
                # shooting would not mend it.
                if strategy == "auto":
                    reason = "auto: no stage of the continuation decorrelated"
        if chosen == "multiple-shooting":
            theta, phases = multiple_shooting(
                problem,
                start,
                clock,
                progress=bar,
                history=history,
                window_samples=window_samples,
                max_iterations=max_iterations,
                noise_known=noise_known,
            )
            for phase in phases:
                totals[0] += phase["iterations"]
                totals[1] += phase["loss_evaluations"]
                logs.append(
                    StageLog(
                        t_end=longest,
                        iterations=phase["iterations"],
                        loss=phase["loss"],
                        converged=phase["converged"],
                        params=dict(zip(names, np.exp(phase["theta"]).tolist())),
                        kind=f"{phase['label']} ({phase['windows']} windows of "
                        f"{phase['window_samples']} samples)",
                    )
                )
            theta, state, converged, message, _ = output_error(
                theta, 1.0, "output error, windows joined"
            )
    except StartFailed as error:
        # Every stage runner raises it where the model fails at its start.
        raise FitFailed(str(error)) from None
    finally:
        bar.close()
    final_loss = logs[-1].loss
    if logs[-1].t_end < longest:  # a continuation that stopped short
        final_loss = float(clock.timed(loss, problem, jnp.asarray(theta))[0])
    return FitResult(
        names=names,
        theta=theta,
        params=dict(zip(names, np.exp(theta).tolist())),
        initial={n: float(initial[n]) for n in names},
        loss=final_loss,
        iterations=totals[0],
        loss_evaluations=totals[1],
        converged=converged,
        wall_s=clock.run_s,
        compile_s=clock.compile_s,
        stages=logs,
        history=history,
        message=message,
        hessian=state["hessian"],
        residuals=state["residuals"],
        calls=dict(clock.calls),
        strategy=chosen,
        strategy_reason=reason,
    )
