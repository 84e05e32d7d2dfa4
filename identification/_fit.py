"""Weighted least squares through the solver: the one fit engine.

`fit(problem, fitter)` minimises `0.5*sum(r^2)` of any residual problem
(`identification.problems`: open-loop records, the carriage's closed loop,
or a user's own) by any fitter (`identification.fitters`: the project's
Levenberg-Marquardt, an optimistix least-squares solver, an optax
transformation), as optimistix's `least_squares` takes any solver: the fitter
runs each stage, and this module owns what is common to all of them.

Output error on stick-slip records is non-convex in (Fs, Vs): the phase of
the slip cycles moves with them. The fit therefore runs as a continuation in
record length (`stages`): it first fits only the first part of every record,
where the phases have not had time to drift apart, and lengthens the window
stage by stage, warm-starting each from the last. The window end is a traced
value, so every stage reuses one compiled residual and Jacobian.

Where no early part of the records pins the parameters (stick-slip records
alone, whose first seconds are all sticking), the continuation decorrelates
too; `strategy="auto"` sees it in a stage's residuals (`decorrelation`) and
fits by multiple shooting instead (`identification.problems.shooting`),
joining the windows by a last output-error stage on the full records.
"""

from pathlib import Path

import numpy as np

from .checkpoint import Journal, fingerprint
from .clock import Clock
from .convergence import noise_scale
from .evaluate import checked_loss, checked_normal_equations
from .fitters import (
    AbstractFitter,
    LevenbergMarquardt,
    StageContext,
    StartFailed,
)
from .problems.shooting import multiple_shooting, supports_shooting
from .profile import PROFILE_MIN_BUDGET_S, needs_profile, profiles
from .solution import RESULTS, FitFailed, FitSolution, StageLog, result_of
from .uncertainty import gauss_newton_uncertainty, null_space_coordinates

#: Default continuation: fractions of the longest record fitted at each stage.
DEFAULT_STAGES = (0.125, 0.25, 0.5, 1.0)

#: What `strategy` accepts (`fit`): the continuation in record length,
#: multiple shooting, or the continuation switching to multiple shooting
#: where its residuals decorrelate.
STRATEGIES = ("auto", "continuation", "multiple-shooting")

#: What `auto` fits instead of a continuation that decorrelates or runs away
#: where multiple shooting cannot take over (records that do not give the
#: whole state at a window's start: a mechanism of several degrees of
#: freedom, signals other than the position): one output-error stage on the
#: full records from the start. On the drive train's example the
#: continuation's 0.5 s stage decorrelated and its course ended 189
#: iterations later, unconverged at 6 times the optimum's loss, where the
#: full records converge from the same start in 15.
FULL_RECORDS = "full records"

#: Samples per multiple-shooting window unless told.
DEFAULT_WINDOW_SAMPLES = 200

#: `auto` also leaves the continuation where a stage moves a parameter by more
#: than this factor from its start (on stick-slip records alone the first
#: window is all sticking, and its fit ran sigma1 down twelve decades, each
#: step slower than the last as Vs fell). The joint and linkage-only examples
#: move no parameter by more than a factor 1.4. Only parameters fitted in
#: logs (`identification.transforms.Log` above 0) are watched.
RUNAWAY_FACTOR = 10.0

#: The plain fit's residuals count as decorrelated (`decorrelation`) where
#: their reduced chi-square exceeds this...
DECORRELATED_CHI2 = 4.0
#: ...and their lag-1 autocorrelation this.
DECORRELATED_AUTOCORRELATION = 0.5


def decorrelation(problem, residuals: np.ndarray, t_end: float) -> tuple[float, float]:
    """Reduced chi-square and lag-1 autocorrelation of the weighted
    `residuals` of `problem` (flattened as `problem.residuals` gives them)
    over the samples up to `t_end` (s).

    Where the model's slips have drifted out of phase with the data's, the
    residuals are the difference of two staircases: far above the noise
    (chi-square) and smooth from sample to sample (autocorrelation near 1).
    White noise gives about 1 and 0.
    """
    layout = problem.layout()
    active = layout.times <= t_end
    r = np.where(active, np.asarray(residuals), 0.0)
    square = float(np.sum(r * r))
    # each series (an experiment's signal) in time order: the residuals of
    # several signals are interleaved sample by sample
    order = np.lexsort((layout.times, layout.series))
    r, series = r[order], layout.series[order]
    same = series[1:] == series[:-1]
    lagged = float(np.sum(np.where(same, r[1:] * r[:-1], 0.0)))
    count = int(np.sum(active))
    chi2 = square / max(count - len(problem.names), 1)
    return chi2, lagged / max(square, 1e-300)


def _runaway(problem, start: np.ndarray):
    """`theta -> what moved by more than RUNAWAY_FACTOR from start, or None`."""
    relative = problem.parameters.relative()
    initial = problem.parameters.values_dict(start)

    def check(theta):
        away = relative & (np.abs(np.asarray(theta) - start) > np.log(RUNAWAY_FACTOR))
        if not np.any(away):
            return None
        now = problem.parameters.values_dict(theta)
        return "moved " + ", ".join(
            f"{n} {initial[n]:.4g} -> {now[n]:.4g}"
            for n, a in zip(problem.names, away)
            if a
        )

    return check


def fit(
    problem,
    fitter: AbstractFitter | None = None,
    *,
    stages=DEFAULT_STAGES,
    max_iterations: int | None = None,
    strategy: str = "auto",
    window_samples: int = DEFAULT_WINDOW_SAMPLES,
    progress: bool = True,
    throw: bool = False,
    theta0: np.ndarray | None = None,
    optimizer_name: str | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    profile: bool = True,
) -> FitSolution:
    """Fit `problem`'s parameters by `fitter`, with a continuation in record
    length, or by multiple shooting where that fails.

    Args:
        problem: an `identification.problems.AbstractResidualProblem`; it
            starts from its systems' values (`problem.start()`).
        fitter: an `identification.fitters.AbstractFitter` (default
            `LevenbergMarquardt()`); `identification.fitters.FITTERS` has the
            named ones.
        stages: fractions of the longest record fitted in turn (the last
            should be 1.0); `(1.0,)` fits the full records at once.
        max_iterations: the most iterations per stage (default the fitter's:
            50 linearisations, 200 gradients for optax).
        strategy: `"continuation"`: the stages above; `"multiple-shooting"`:
            multiple shooting on windows of `window_samples` samples
            (always by Levenberg-Marquardt), then one output-error stage on
            the full records by `fitter`; `"auto"` (default): the
            continuation, switching to multiple shooting from the start where
            a stage's residuals are decorrelated (`decorrelation`: reduced
            chi-square above `DECORRELATED_CHI2` with lag-1 autocorrelation
            above `DECORRELATED_AUTOCORRELATION`; the chi-square test needs
            `problem.noise_known`), where a stage moves a parameter by more
            than `RUNAWAY_FACTOR` from the start, or where a stage cannot
            start from the last one's result. Multiple shooting needs
            open-loop position records of one degree of freedom; elsewhere
            `auto` fits the full records from the start instead
            (`FULL_RECORDS`) where a stage before the last fails so.
        window_samples: samples per multiple-shooting window.
        progress: show a tqdm progress bar (one tick per iteration).
        throw: raise `FitFailed` where the fit does not converge (else the
            solution says so in `result`).
        theta0: start coordinates (default `problem.start()`).
        optimizer_name: the fitter's name for reports (default its class).
        checkpoint: a file to keep the fit's progress in, written atomically
            after every accepted iterate (`identification.checkpoint`) and
            removed when the fit returns; `None` keeps none.
        resume: continue from `checkpoint` where it exists: finished stages
            are not run again and the running one goes on from its last
            accepted iterate (Levenberg-Marquardt, multiple shooting and the
            optax fitters; an optimistix stage runs again from its start).
            The result is the uninterrupted fit's; `wall_s` and `compile_s`
            count this run only.
        profile: where the fit converged, compute the profile likelihood of
            every parameter the local analysis does not settle (relative
            standard error above 20 %; `identification.profile`) and report
            those the records do not determine within a factor 10 as
            unidentifiable (`FitSolution.unidentifiable`, their standard
            errors infinite).

    Returns:
        A `FitSolution`; its `result` says how the final stage ended, its
        `uncertainty` holds the standard errors (the noise level estimated
        from the residuals where `problem.noise_known` is False).

    Raises:
        FitFailed: the simulation fails at the start (or, with `throw`, the
            fit did not converge).
        ValueError: an unknown `strategy`.
        ResumeRefused: `checkpoint` holds the progress of another fit.
    """
    from tqdm.auto import tqdm

    if strategy not in STRATEGIES:
        raise ValueError(
            f"strategy must be one of {list(STRATEGIES)}, got {strategy!r}"
        )
    fitter = LevenbergMarquardt() if fitter is None else fitter
    if max_iterations is None:
        max_iterations = fitter.default_max_iterations
    start = problem.start() if theta0 is None else np.asarray(theta0, dtype=float)
    theta = start
    longest = problem.duration
    clock = Clock()
    journal = None
    if checkpoint is not None:
        key = fingerprint(
            problem,
            fitter,
            start=start.tolist(),
            stages=list(stages),
            max_iterations=max_iterations,
            strategy=strategy,
            window_samples=window_samples,
        )
        journal = Journal(Path(checkpoint), key, resume)
    history: list = [] if journal is None else list(journal.history)
    logs: list[StageLog] = []
    totals = [0, 0]
    bar = tqdm(total=None, desc="fit", unit="it", disable=not progress, leave=False)
    outcome = None
    reason = "requested"
    runaway = _runaway(problem, start)
    shootable = supports_shooting(problem)
    if strategy == "multiple-shooting" and not shootable:
        raise ValueError(
            "strategy: multiple shooting needs open-loop records of a "
            "one-degree-of-freedom system whose one measured signal is the "
            "position"
        )

    def _context(t_end, final, samples, stop, saved, save):
        return StageContext(
            problem=problem,
            t_end=t_end,
            final=final,
            max_iterations=max_iterations,
            linearized=lambda th: checked_normal_equations(problem, th, t_end, clock),
            trial_loss=lambda th: checked_loss(problem, th, t_end, clock),
            clock=clock,
            progress=bar,
            history=history,
            stop=stop,
            noise_scale=lambda loss: noise_scale(
                loss, samples, len(problem.names), problem.noise_known
            ),
            saved=saved,
            save=save,
        )

    def output_error(theta, fraction, kind, stop=None):
        final = fraction >= 1.0
        t_end = longest if final else fraction * longest
        samples = int(np.sum(problem.layout().times <= t_end))

        def run(saved, save):
            context = _context(t_end, final, samples, stop, saved, save)
            return fitter.run_stage(theta, context)

        # stages are named by their place and window: the fit's course is
        # the same on every run, so a resumed fit meets them in this order
        stage = f"{kind} {len(logs)} to {t_end!r} s"
        outcome = (
            run(None, None) if journal is None else journal.stage(stage, history, run)
        )
        totals[0] += outcome.iterations
        totals[1] += outcome.evaluations
        logs.append(
            StageLog(
                t_end=t_end,
                iterations=outcome.iterations,
                loss=outcome.loss,
                converged=outcome.converged,
                params=problem.parameters.values_dict(outcome.theta),
                kind=kind,
            )
        )
        return outcome, t_end

    converged, message = False, ""
    try:
        chosen = strategy
        if strategy in ("auto", "continuation"):
            auto = strategy == "auto"
            # where multiple shooting cannot take over (a mechanism of several
            # degrees of freedom, signals other than the position), `auto`
            # leaves a failing continuation for the full records from the start
            fallback = "multiple-shooting" if shootable else FULL_RECORDS
            for index, fraction in enumerate(stages):
                try:
                    outcome, t_end = output_error(
                        theta,
                        fraction,
                        "output error",
                        stop=runaway
                        if auto and (shootable or fraction < 1.0)
                        else None,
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
                    if auto:
                        chosen = fallback
                        reason = f"auto: {message}"
                    break
                theta = outcome.theta
                converged, message = outcome.converged, outcome.message
                # the full records are the continuation's own last stage
                if not auto or (not shootable and t_end >= longest):
                    continue
                moved = runaway(theta)
                if moved:
                    chosen = fallback
                    reason = (
                        f"auto: the stage to {t_end:.4g} s {moved} (more than a "
                        f"factor {RUNAWAY_FACTOR:g}): its window does not "
                        "determine them"
                    )
                    break
                chi2, rho = decorrelation(problem, outcome.residuals, t_end)
                if (
                    problem.noise_known
                    and chi2 > DECORRELATED_CHI2
                    and rho > DECORRELATED_AUTOCORRELATION
                ):
                    chosen = fallback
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
                    reason = "auto: no stage of the continuation decorrelated" + (
                        ""
                        if shootable
                        else " (multiple shooting needs open-loop position "
                        "records of one degree of freedom)"
                    )
        if chosen == FULL_RECORDS:
            outcome, _ = output_error(start, 1.0, "output error, full records")
            theta = outcome.theta
            converged, message = outcome.converged, outcome.message
        if chosen == "multiple-shooting":
            theta, phases = multiple_shooting(
                problem,
                start,
                clock,
                progress=bar,
                history=history,
                window_samples=window_samples,
                max_iterations=max_iterations,
                noise_known=problem.noise_known,
                journal=journal,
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
                        params=problem.parameters.values_dict(phase["theta"]),
                        kind=f"{phase['label']} ({phase['windows']} windows of "
                        f"{phase['window_samples']} samples)",
                    )
                )
            outcome, _ = output_error(theta, 1.0, "output error, windows joined")
            theta = outcome.theta
            converged, message = outcome.converged, outcome.message
    except StartFailed as error:
        # Every stage runner raises it where the model fails at its start.
        raise FitFailed(str(error)) from None
    finally:
        bar.close()
    if journal is not None:
        journal.discard()
    final_loss = logs[-1].loss
    if logs[-1].t_end < longest:  # a continuation that stopped short
        final_loss = checked_loss(problem, theta, longest, clock)[0]
    return _solution(
        problem,
        fitter,
        start,
        theta,
        outcome,
        converged,
        message,
        final_loss,
        totals,
        clock,
        logs,
        history,
        chosen,
        reason,
        throw,
        optimizer_name,
        profile,
    )


def _solution(
    problem,
    fitter,
    start,
    theta,
    outcome,
    converged,
    message,
    final_loss,
    totals,
    clock,
    logs,
    history,
    strategy,
    reason,
    throw,
    optimizer_name,
    profile=True,
) -> FitSolution:
    """The `FitSolution` of a finished fit, its standard errors included."""
    result = result_of(converged, message)
    if not converged and logs[-1].t_end < problem.duration:
        result = RESULTS.left_continuation
    if throw and result is not RESULTS.successful:
        raise FitFailed(f"the fit did not converge: {message}")
    params = problem.parameters.values_dict(theta)
    n = problem.size
    scale = noise_scale(final_loss, n, len(params), problem.noise_known)
    uncertainty = gauss_newton_uncertainty(
        problem.names,
        params,
        outcome.hessian,
        scale,
        value_derivative=problem.parameters.derivatives(params),
    )
    found = {}
    if profile and result is RESULTS.successful:
        found = _profiles(
            problem, theta, final_loss, outcome.hessian, scale, uncertainty, clock
        )
        for name, item in found.items():
            if item.identifiable is False:
                uncertainty.stderr[name] = float("inf")
                uncertainty.relative_stderr[name] = float("inf")
    return FitSolution(
        names=problem.names,
        theta=np.asarray(theta),
        params=params,
        initial=(
            problem.parameters.initial_dict()
            if np.array_equal(start, problem.start())
            else problem.parameters.values_dict(start)
        ),
        result=result,
        message=message,
        loss=final_loss,
        uncertainty=uncertainty,
        iterations=totals[0],
        loss_evaluations=totals[1],
        compile_s=clock.compile_s,
        stages=logs,
        history=history,
        hessian=outcome.hessian,
        residuals=outcome.residuals,
        calls=dict(clock.calls),
        strategy=strategy,
        strategy_reason=reason,
        samples=n,
        optimizer=optimizer_name or type(fitter).__name__,
        systems=problem.systems_at(theta),
        convergence=outcome.distance,
        profiles=found,
        wall_s=clock.run_s,
    )


def _profiles(problem, theta, loss, hessian, scale, uncertainty, clock) -> dict:
    """The profiles (`identification.profile`) of the parameters whose
    relative standard error the local analysis leaves above 20 %."""
    chosen = needs_profile(uncertainty.relative_stderr)
    if not chosen:
        return {}
    inverse = np.linalg.pinv(0.5 * (hessian + hessian.T), rcond=1e-14, hermitian=True)
    stderr_theta = np.sqrt(np.maximum(np.diag(inverse), 0.0) * scale)
    return profiles(
        lambda th: checked_normal_equations(problem, th, problem.duration, clock),
        np.asarray(theta, dtype=float),
        loss,
        tuple(problem.names),
        chosen,
        problem.parameters.relative(),
        stderr_theta,
        scale,
        budget_s=max(PROFILE_MIN_BUDGET_S, clock.run_s),
        undetermined=null_space_coordinates(hessian),
    )
