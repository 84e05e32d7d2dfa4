"""Fitting flexible friction laws (a spline curve, a network correction) by
optax through the solve, with early stopping on a held-out part of the
records, for any residual problem (open-loop records, the carriage's closed
loop).

The fitted parameters are named like any fit's (`identification.fields`): a
whole array or network field (a spline's `increments`, the grey-box
`correction`) is all its entries, a scalar one value; each moves in the
coordinate its field declares (`identification.transforms`: log for a
positive level, none for raw increments and weights, `dt*sigmoid` for a
latency). With dozens to hundreds of such parameters the gradient comes from
one reverse-mode pass through the solver (`jax.value_and_grad`, diffrax's
checkpointed adjoint, exact because the step sizes are rounded to a
lattice: `frictionjax.solvers.resumable`), where forward mode would cost one
tangent per parameter.

The objective on the fitted part of the records is

    L(theta) = 0.5*sum(r^2)/scale + regularization*roughness(law)

over the fitted residuals `r` (those up to the stage's window end and not
held out), with `scale` the problem's (`objective_scale`): their count for
open-loop records weighted by `1/noise_sd` (so `sqrt(2 L)` is the RMS
residual in noise standard deviations: 1 at the noise level), and the
squared norm of the recorded signal over the same rows for the carriage (so
`L` is half the squared relative error in percent); `roughness` is the
squared second differences of a spline's knot values relative to their
mean (a smoothness penalty) or the squared weights of a network (weight
decay). The records' last `holdout` fraction is never fitted
(`holdout_split` of the problem): it is scored every `check_every`
iterations of the last stage, and the parameters with the lowest held-out
score are returned (early stopping; the fit stops after `patience` checks
without improvement).

As in `identification.fit`, the fit runs as a continuation in record length:
its stages fit the first `stages[i]` of the fitted part of every record, each
starting from the last stage's result; the window end is a traced value, so
one compiled gradient serves every stage.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from frictionjax import AbstractFriction, SolverConfig
from frictionjax.friction import AsymmetricSplineLuGre, GreyBoxLuGre, SplineLuGre
from frictionjax.friction.greybox import DEFAULT_WIDTH, zero_correction

from .checkpoint import Journal, fingerprint
from .clock import Clock
from .fields import FieldPath, set_values
from .fitters.gradient import compiled_step, init_state, strongly_typed, update_step
from .fitters.host_loss import HostLoss
from .kinds import friction_field, replace_friction
from .problems import AbstractResidualProblem, open_loop_problem

#: Continuation stages: fractions of the fitted part of the records.
DEFAULT_STAGES = (0.25, 0.5, 1.0)


def roughness(law: AbstractFriction) -> Float[Array, ""]:
    """The penalty of `law`'s flexible part (dimensionless): for a spline law
    `sum((second differences of the knot values)^2)/mean(knot values)^2` per
    curve (a smoothness penalty); for the grey-box law the sum of the squared
    weights of its network, biases excluded (weight decay); 0 for others."""
    if isinstance(law, SplineLuGre | AsymmetricSplineLuGre):
        curves = law.knot_values()
        curves = curves if isinstance(curves, tuple) else (curves,)
        return sum(
            jnp.sum(jnp.square(jnp.diff(g, n=2))) / jnp.square(jnp.mean(g))
            for g in curves
        )
    if isinstance(law, GreyBoxLuGre):
        return sum(jnp.sum(jnp.square(layer.weight)) for layer in law.correction.layers)
    return jnp.asarray(0.0)


class LearnedObjective(eqx.Module):
    """The learned fit's objective and scores over a residual problem.

    Attributes:
        problem: the residual problem (its coordinates are the fitted ones).
        held: which residuals are held out (never fitted).
        times: each residual's time, s.
        law: the friction law at the start (for its roughness).
        law_paths: where the fitted coordinates lie within the law.
        law_index: their `theta` indices.
        regularization: weight of `roughness` in the objective.
        adjoint: how the solve is differentiated (`None`: the problem's own,
            reverse mode; `diffrax.ForwardMode()` for `jax.jacfwd`).
    """

    problem: AbstractResidualProblem
    held: Array
    times: Array
    law: AbstractFriction
    law_paths: tuple = eqx.field(static=True)
    law_index: tuple = eqx.field(static=True)
    regularization: float | Float[Array, ""] = 0.0
    adjoint: object = None

    def law_at(self, theta) -> AbstractFriction:
        """The friction law at `theta`."""
        values = self.problem.parameters.values(theta)
        return set_values(self.law, self.law_paths, [values[i] for i in self.law_index])

    def loss(self, theta, t_end) -> Float[Array, ""]:
        """The objective over the fitted residuals up to `t_end` (s, traced)
        plus the penalty; infinite where a simulation failed (a line search
        backs off)."""
        r, ok = self.problem.residuals(theta, t_end, self.adjoint)
        mask = (self.times <= t_end) & ~self.held
        value = 0.5 * jnp.sum(jnp.where(mask, jnp.square(r), 0.0))
        value = value / self.problem.objective_scale(mask)
        value = value + self.regularization * roughness(self.law_at(theta))
        return jnp.where(ok & jnp.isfinite(value), value, jnp.inf)

    def scores(self, theta) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """`sqrt(sum(r^2)/scale)` over the fitted and over the held-out
        residuals (the RMS residual in noise standard deviations of open-loop
        records, the relative error in percent of the carriage's); the
        fitted score twice where nothing is held out; NaN where a simulation
        failed."""
        r, ok = self.problem.residuals(theta)
        out = []
        for mask in (~self.held, self.held):
            total = jnp.sum(jnp.where(mask, jnp.square(r), 0.0))
            scale = self.problem.objective_scale(mask)
            out.append(jnp.sqrt(total / jnp.maximum(scale, 1e-300)))
        out[1] = jnp.where(jnp.any(self.held), out[1], out[0])
        return tuple(jnp.where(ok & jnp.isfinite(v), v, jnp.nan) for v in out)


@eqx.filter_jit
def _value_and_grad(objective: "EarlyStoppingObjective", u, t_end):
    return jax.value_and_grad(objective.loss)(u, t_end)


@eqx.filter_jit
def scores(objective: "EarlyStoppingObjective", u):
    """`objective.scores(u)`, compiled once per objective structure: the
    fitted and held-out scores that `minimize_with_early_stopping` checks."""
    return objective.scores(u)


@dataclass
class LearnedFit:
    """Outcome of `fit_learned`.

    Attributes:
        law: the fitted friction law (the early-stopping choice).
        names: the fitted parameters, in `theta` order.
        params: their values, by name.
        theta: their coordinates.
        systems: every experiment's system at them, by name.
        train_rms: the score of the fitted part of the records (the RMS
            residual in noise standard deviations of open-loop records, the
            relative error in percent of the carriage's).
        holdout_rms: the same over the held-out part.
        start_scores: `(fitted, held out)` scores at the start.
        iterations: optimizer steps over all stages.
        best_iteration: the step whose parameters were kept.
        message: why the last stage stopped.
        wall_s: time of the iterations, s (compilation excluded).
        compile_s: tracing and compilation, s.
        history: `(iteration, t_end, loss)` after every step, and
        checks: `(iteration, fitted score, held-out score)` at every check.
    """

    law: AbstractFriction
    names: tuple
    params: dict
    theta: np.ndarray
    systems: dict
    train_rms: float
    holdout_rms: float
    start_scores: tuple
    iterations: int
    best_iteration: int
    message: str
    wall_s: float
    compile_s: float
    history: list = field(default_factory=list)
    checks: list = field(default_factory=list)

    @property
    def size(self) -> int:
        """The number of fitted scalars."""
        return len(self.names)


def learned_objective(
    problem: AbstractResidualProblem, holdout: float, regularization: float = 0.0
) -> tuple[LearnedObjective, float]:
    """The objective of `problem` with its last `holdout` held out, and the
    end of the fitted part, s (`AbstractResidualProblem.holdout_split`)."""
    held, fitted_end = problem.holdout_split(holdout)
    experiment, placed = next(iter(problem.placements().items()))
    system = problem.systems_at(problem.start())[experiment]
    prefix = friction_field(system)
    if prefix is None:
        raise ValueError(f"experiment {experiment!r}: the system has no friction law")
    keys = tuple(prefix.split("."))
    law = system
    for key in keys:
        law = getattr(law, key)
    inside = [(i, p) for i, p in placed if p.keys[: len(keys)] == keys]
    objective = LearnedObjective(
        problem=problem,
        held=jnp.asarray(held),
        times=jnp.asarray(problem.layout().times),
        law=law,
        law_paths=tuple(FieldPath(p.keys[len(keys) :], p.entry) for _, p in inside),
        law_index=tuple(i for i, _ in inside),
        regularization=jnp.asarray(regularization, dtype=float),
    )
    return objective, fitted_end


def fit_learned(
    problem: AbstractResidualProblem,
    optimizer: optax.GradientTransformation | None = None,
    stages: Sequence[float] = DEFAULT_STAGES,
    max_iterations: int = 100,
    regularization: float = 0.0,
    holdout: float = 1.0 / 3.0,
    check_every: int = 5,
    patience: int = 4,
    loss_rtol: float = 1e-9,
    checkpoint: str | Path | None = None,
    resume: bool = False,
) -> LearnedFit:
    """Fit `problem`'s parameters (a flexible law's fields among them) by
    `optimizer` on reverse-mode gradients, with early stopping.

    Args:
        problem: a residual problem (`learned_problem` makes one of open-loop
            records with a flexible law; `identification.emps.learned` the
            carriage's) whose fitted parameters include the law's.
        optimizer: any optax transformation (default `optax.lbfgs()`, with
            its zoom line search).
        stages: fractions of the fitted part of every record fitted in turn
            (the last should be 1.0).
        max_iterations: the most optimizer steps per stage.
        regularization: weight of the `roughness` penalty (dimensionless).
        holdout: fraction of every record, at its end, left out of the fit
            and used for early stopping (`0 <= holdout < 1`; 0 for none, the
            fitted score then choosing).
        check_every: steps between hold-out checks in the last stage.
        patience: the last stage stops after this many checks without a
            lower held-out score.
        loss_rtol: a stage also stops when a step lowers the objective by
            less than this fraction.
        checkpoint: a file to keep the fit's progress in, written atomically
            after every accepted step (`identification.checkpoint`: the
            iterate, the optimizer state, the early-stopping record) and
            removed when the fit returns; `None` keeps none.
        resume: continue from `checkpoint` where it exists; the fit ends
            where an uninterrupted one ends (`wall_s` and `compile_s` count
            this run only). A file of another fit (other problem, start,
            optimizer state layout or settings) is refused
            (`identification.checkpoint.ResumeRefused`).

    Returns:
        A `LearnedFit` with the parameters of the lowest held-out score seen.
    """
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {holdout!r}")
    objective, fitted_end = learned_objective(problem, holdout, regularization)
    start = jnp.asarray(problem.start(), dtype=float)
    start_scores = tuple(float(s) for s in scores(objective, strongly_typed(start)))
    optimizer = optax.lbfgs() if optimizer is None else optimizer
    journal = None
    if checkpoint is not None:
        settings = dict(
            stages=[float(f) for f in stages],
            max_iterations=max_iterations,
            regularization=float(regularization),
            holdout=float(holdout),
            check_every=check_every,
            patience=patience,
            loss_rtol=loss_rtol,
            # an optax transformation has no comparable settings: its
            # state's layout tells L-BFGS from Adam and the like
            optimizer_state=str(jax.tree.structure(init_state(optimizer, start))),
        )
        key = fingerprint(problem, optimizer, **settings)
        journal = Journal(Path(checkpoint), key, resume)
    run = minimize_with_early_stopping(
        objective,
        start,
        fitted_end,
        optimizer=optimizer,
        stages=stages,
        max_iterations=max_iterations,
        check_every=check_every,
        patience=patience,
        loss_rtol=loss_rtol,
        journal=journal,
    )
    if journal is not None:
        journal.discard()
    theta = np.asarray(run.u)
    return LearnedFit(
        law=objective.law_at(jnp.asarray(theta)),
        names=problem.names,
        params=problem.parameters.values_dict(theta),
        theta=theta,
        systems=problem.systems_at(theta),
        train_rms=run.train,
        holdout_rms=run.held,
        start_scores=start_scores,
        iterations=run.iterations,
        best_iteration=run.best_iteration,
        message=run.message,
        wall_s=run.wall_s,
        compile_s=run.compile_s,
        history=run.history,
        checks=run.checks,
    )


def learned_problem(
    experiments: Sequence,
    law: AbstractFriction,
    fields: Sequence[str],
    solver: SolverConfig | None = None,
):
    """The open-loop problem of `experiments` with their friction laws
    replaced by `law`, fitting its `fields` (whole fields: `"increments"`,
    `"correction"`, `"Fc"`)."""
    experiments = [e.with_system(replace_friction(e.system, law)) for e in experiments]
    return open_loop_problem(experiments, tuple(fields), solver=solver)


class EarlyStoppingObjective(Protocol):
    """What `minimize_with_early_stopping` needs of an objective (an
    `eqx.Module`, so that it passes through `eqx.filter_jit`).

    `loss(u, t_end)` is the scalar minimized over the fitted samples up to
    the window end `t_end` (s, a traced value, so one compiled gradient
    serves every stage), infinite where a simulation failed; `scores(u)` is
    `(fitted, held_out)`, the scores of the fitted and of the held-out
    samples (lower is better; the held-out one chooses the parameters).
    """

    def loss(self, u, t_end) -> Float[Array, ""]: ...

    def scores(self, u) -> tuple[Float[Array, ""], Float[Array, ""]]: ...


@dataclass
class EarlyStoppingRun:
    """Outcome of `minimize_with_early_stopping` (`LearnedFit`'s fields,
    with the coordinates `u` of the chosen parameters)."""

    u: object
    train: float
    held: float
    iterations: int
    best_iteration: int
    message: str
    wall_s: float
    compile_s: float
    history: list
    checks: list


def minimize_with_early_stopping(
    objective: EarlyStoppingObjective,
    u,
    fitted_end: float,
    optimizer: optax.GradientTransformation | None = None,
    stages: Sequence[float] = DEFAULT_STAGES,
    max_iterations: int = 100,
    check_every: int = 5,
    patience: int = 4,
    loss_rtol: float = 1e-9,
    journal: Journal | None = None,
) -> EarlyStoppingRun:
    """Minimize `objective.loss` from the coordinates `u` (a pytree) by
    `optimizer` as a continuation in record length, keeping the parameters of
    the best held-out score.

    Args:
        objective: the loss and the scores (`EarlyStoppingObjective`).
        u: the starting coordinates.
        fitted_end: the end of the fitted samples, s; stage `i` fits up to
            `stages[i]*fitted_end`.
        optimizer: any optax transformation (default `optax.lbfgs()`, with
            its zoom line search).
        stages, max_iterations, check_every, patience, loss_rtol: as
            `fit_learned`'s.
        journal: where to keep the run's whole state (iterate, optimizer
            state, early-stopping record, history) after every accepted step
            (`identification.checkpoint.Journal`); a journal read from an
            interrupted run continues it from its last kept step, and the
            run then ends where an uninterrupted one ends.
    """
    optimizer = optax.lbfgs() if optimizer is None else optimizer
    u = strongly_typed(u)
    clock = Clock()
    run = _EarlyStopping(u)
    saved = None if journal is None else journal.state(JOURNAL_STAGE)
    if saved is not None:
        run.restore(saved, optimizer)
    while run.stage < len(stages):
        index = run.stage
        last = index == len(stages) - 1
        t_end = jnp.asarray(stages[index] * fitted_end, dtype=float)
        if run.step == 0:
            run.state = init_state(optimizer, run.u)
            run.value, run.grad = clock.timed(_value_and_grad, objective, run.u, t_end)
        value_fn = HostLoss(
            lambda at, t_end=t_end: clock.timed(
                _value_and_grad, objective, jax.tree.map(jnp.asarray, at), t_end
            ),
            run.u,
        )
        update = compiled_step(clock, update_step)
        ended = None
        while ended is None and run.step < max_iterations:
            trial, trial_state, trial_value, trial_grad = update(
                value_fn, optimizer, run.u, run.state, run.value, run.grad
            )
            if not np.isfinite(float(trial_value)):
                # nothing accepted, so nothing kept: a resumed run meets the
                # same step again
                ended = "a step the solver could not simulate: stopped"
                break
            improvement = float(run.value) - float(trial_value)
            run.accept(trial, trial_state, trial_value, trial_grad, float(t_end))
            if last and (run.step % check_every == 0 or run.step == max_iterations):
                train, held = (float(s) for s in clock.timed(scores, objective, run.u))
                run.check(train, held)
                if run.stale >= patience:
                    ended = f"early stopping: no better hold-out in {patience} checks"
            if ended is None and 0 <= improvement <= loss_rtol * abs(float(run.value)):
                ended = "objective stalled"
            if ended is None and run.step == max_iterations:
                ended = "maximum iterations reached"
            if ended is not None:
                run.end_stage(ended)
            if journal is not None:
                journal.save_state(
                    JOURNAL_STAGE, run.state_to_keep(), [h[2] for h in run.history]
                )
        if run.stage == index:
            run.end_stage(ended or "maximum iterations reached")
    message = run.message
    train, held = (float(s) for s in clock.timed(scores, objective, run.u))
    run.checks.append((run.iterations, train, held))
    if held < run.best_holdout:
        run.keep_best(held)
    train, held = (float(s) for s in clock.timed(scores, objective, run.best_u))
    return EarlyStoppingRun(
        u=run.best_u,
        train=train,
        held=held,
        iterations=run.iterations,
        best_iteration=run.best_iteration,
        message=message,
        wall_s=clock.run_s,
        compile_s=clock.compile_s,
        history=run.history,
        checks=run.checks,
    )


#: The journal's stage name of an early-stopping run.
JOURNAL_STAGE = "early stopping"


class _EarlyStopping:
    """The whole state of `minimize_with_early_stopping` between two steps:
    what a journal keeps and a resumed run starts from."""

    def __init__(self, u):
        self.u = u
        self.stage, self.step = 0, 0
        self.state = self.value = self.grad = None
        self.iterations, self.best_iteration, self.stale = 0, 0, 0
        self.best_u, self.best_holdout = u, np.inf
        self.history: list = []
        self.checks: list = []
        self.message = ""

    def accept(self, u, state, value, grad, t_end: float) -> None:
        """Take an accepted step of the running stage (window end `t_end`)."""
        self.u, self.state, self.value, self.grad = u, state, value, grad
        self.step += 1
        self.iterations += 1
        self.history.append((self.iterations, t_end, float(value)))

    def check(self, train: float, held: float) -> None:
        """Record the scores at the current iterate, keeping it where its
        held-out score is the lowest so far."""
        self.checks.append((self.iterations, train, held))
        if held < self.best_holdout:
            self.keep_best(held)
            self.stale = 0
        else:
            self.stale += 1

    def keep_best(self, held: float) -> None:
        self.best_u, self.best_holdout, self.best_iteration = (
            self.u,
            held,
            self.iterations,
        )

    def end_stage(self, message: str) -> None:
        """The running stage is over (`message`: why); the next starts."""
        self.stage, self.step, self.message = self.stage + 1, 0, message

    def state_to_keep(self) -> dict:
        """The state as `Journal.save_state` takes it (arrays and numbers)."""
        leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]  # noqa: E731
        return dict(
            stage=self.stage,
            step=self.step,
            u=leaves(self.u),
            best_u=leaves(self.best_u),
            opt_state=leaves(self.state) if self.step else [],
            value=np.asarray(self.value),
            grad=leaves(self.grad),
            iterations=self.iterations,
            best_iteration=self.best_iteration,
            best_holdout=float(self.best_holdout),
            stale=self.stale,
            history=np.asarray(self.history, dtype=float).reshape(-1, 3),
            checks=np.asarray(self.checks, dtype=float).reshape(-1, 3),
            message=self.message,
        )

    def restore(self, kept: dict, optimizer) -> None:
        """Take the state `state_to_keep` gave (`optimizer` rebuilds the
        optimizer state's structure)."""
        structure = jax.tree.structure(self.u)

        def tree(leaves):
            return jax.tree.unflatten(structure, [jnp.asarray(x) for x in leaves])

        self.stage, self.step = int(kept["stage"]), int(kept["step"])
        self.u, self.best_u = tree(kept["u"]), tree(kept["best_u"])
        if self.step:
            template = init_state(optimizer, self.u)
            self.state = jax.tree.unflatten(
                jax.tree.structure(template),
                [jnp.asarray(x) for x in kept["opt_state"]],
            )
            self.value = jnp.asarray(kept["value"])
            self.grad = tree(kept["grad"])
        self.iterations = int(kept["iterations"])
        self.best_iteration = int(kept["best_iteration"])
        self.best_holdout = float(kept["best_holdout"])
        self.stale = int(kept["stale"])
        self.history = [
            (int(i), float(t), float(v)) for i, t, v in np.asarray(kept["history"])
        ]
        self.checks = [
            (int(i), float(a), float(b)) for i, a, b in np.asarray(kept["checks"])
        ]
        self.message = str(kept["message"])


def learned_fit_json(result: LearnedFit, model: str) -> dict:
    """A fit.json for `result` (`frictionjax score --params` reads its
    `model`, `params` and `structure`): every parameter of the fitted law by
    the registry's names (`frictionjax.models.parameter_values`), the other
    fitted values, the law's shape (`structure`), the scores and the times."""
    from frictionjax.models import FRICTION_MODELS, parameter_values

    if not isinstance(result.law, FRICTION_MODELS.get(model, ())):
        raise ValueError(
            f"model: {model!r} is not the registry name of a "
            f"{type(result.law).__name__}"
        )
    knots = getattr(result.law, "knots", None)
    law_values = parameter_values(result.law)
    others = {n: v for n, v in result.params.items() if n not in law_values}
    return {
        "model": model,
        "params": {**law_values, **others},
        "structure": structure(result.law),
        "knots": None if knots is None else list(knots),
        "fields": list(result.names),
        "size": result.size,
        "train_rms": result.train_rms,
        "holdout_rms": result.holdout_rms,
        "iterations": result.iterations,
        "best_iteration": result.best_iteration,
        "message": result.message,
        "wall_s": result.wall_s,
        "compile_s": result.compile_s,
    }


#: The flexible laws (registry names) whose shape a fit.json's `structure`
#: records.
LEARNED_MODELS = ("spline_lugre", "spline_lugre_asymmetric", "greybox_lugre")


def structure(law: AbstractFriction) -> dict:
    """What rebuilds `law`'s shape besides its parameters: a spline's knots
    (m/s), the grey-box network's width and depth and its scales."""
    if isinstance(law, SplineLuGre | AsymmetricSplineLuGre):
        return {"knots": list(law.knots)}
    if isinstance(law, GreyBoxLuGre):
        return {
            "width": int(law.correction.width_size),
            "depth": int(law.correction.depth),
            "velocity_scale": law.velocity_scale,
            "deflection_scale": law.deflection_scale,
            "force_scale": law.force_scale,
        }
    return {}


def template_law(model: str, shape: dict) -> AbstractFriction:
    """A law of `model` with the structure `shape` (`structure`'s dict; the
    class defaults where it is empty) and placeholder parameters."""
    if model in ("spline_lugre", "spline_lugre_asymmetric"):
        knots = tuple(float(k) for k in shape.get("knots", SplineLuGre().knots))
        zeros = jnp.zeros(len(knots) - 1)
        if model == "spline_lugre":
            return SplineLuGre(increments=zeros, knots=knots)
        return AsymmetricSplineLuGre(
            increments_pos=zeros, increments_neg=zeros, knots=knots
        )
    if model == "greybox_lugre":
        scales = {
            k: float(shape[k])
            for k in ("velocity_scale", "deflection_scale", "force_scale")
            if k in shape
        }
        network = zero_correction(
            width=int(shape.get("width", DEFAULT_WIDTH)),
            depth=int(shape.get("depth", 1)),
        )
        return GreyBoxLuGre(correction=network, **scales)
    raise ValueError(f"model: expected one of {LEARNED_MODELS}, got {model!r}")
