"""Fitting flexible friction laws (a spline curve, a network correction) by
optax through the stiff solve, with early stopping on a held-out part of the
records.

The fitted fields are whole fields of the law (`fields`): a positive scalar
(`Fc`, `sigma2`, ...) is fitted as its logarithm, an array field (a spline's
`increments`) or a network field (the grey-box `correction`) as it is, since
those are unconstrained by construction. With dozens to hundreds of such
parameters the gradient comes from one reverse-mode pass through the solver
(`jax.value_and_grad`, diffrax's checkpointed adjoint, exact because the step
sizes are rounded to a lattice: `frictionjax.solvers.resumable`), where
forward mode would cost one tangent per parameter. The Levenberg-Marquardt
engine of `identification.fit` needs those tangents and log-positive
parameters, so it is not used here.

The objective on the fitted part of the records is

    L(u) = 0.5*mean(r^2) + regularization*roughness(law)

with `r` the residuals weighted by `1/noise_sd` (so `sqrt(2 L)` is the RMS
residual in noise standard deviations: 1 at the noise level) and `roughness`
the squared second differences of a spline's knot values relative to their
mean (a smoothness penalty) or the squared weights of a network (weight
decay). The records' last `holdout` fraction is never fitted: it is
simulated every `check_every` iterations of the last stage, and the
parameters with the lowest hold-out RMS are returned (early stopping; the
fit stops after `patience` checks without improvement).

As in `identification.fit`, the fit runs as a continuation in record length:
its stages fit the first `stages[i]` of the fitted part of every record, each
starting from the last stage's result; the window end is a traced value, so
one compiled gradient serves every stage.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from frictionjax import AbstractFriction, SolverConfig
from frictionjax.friction import AsymmetricSplineLuGre, GreyBoxLuGre, SplineLuGre

from .fit import _Clock
from .model import ExperimentBatch, batch_axis, solve_at
from .optax_stage import init_state, strongly_typed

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


def _is_scalar(value) -> bool:
    return eqx.is_array(value) and value.ndim == 0


def unconstrained(law: AbstractFriction, fields: Sequence[str]) -> dict:
    """The fitted coordinates of `law`: `log` of each scalar field, the
    inexact arrays of each array or network field as they are."""
    out = {}
    for name in fields:
        value = getattr(law, name)
        out[name] = (
            jnp.log(value)
            if _is_scalar(value)
            else eqx.filter(value, eqx.is_inexact_array)
        )
    return out


def constrained(law: AbstractFriction, u: dict) -> AbstractFriction:
    """`law` with the fields of `u` (`unconstrained`'s coordinates) put back."""
    names = tuple(u)
    if not names:
        return law
    values = []
    for name in names:
        current = getattr(law, name)
        if _is_scalar(current):
            values.append(jnp.exp(u[name]))
        else:
            _, static = eqx.partition(current, eqx.is_inexact_array)
            values.append(eqx.combine(u[name], static))
    return eqx.tree_at(
        lambda law: tuple(getattr(law, n) for n in names), law, replace=tuple(values)
    )


class LearnedObjective(eqx.Module):
    """The fit's objective and hold-out score over batches of experiments.

    Attributes:
        batches: the `ExperimentBatch`es (their systems' friction laws are
            replaced by the fitted one).
        law: the friction law at the start; its fields not in `u` stay.
        solver: the integrator.
        regularization: weight of `roughness` in the objective.
        holdout: the fraction of every record (its end) left out of the fit.
        adjoint: how the solve is differentiated (diffrax's checkpointed
            reverse mode by default; `diffrax.ForwardMode()` for `jacfwd`).
    """

    batches: list
    law: AbstractFriction
    solver: SolverConfig
    regularization: float | Float[Array, ""] = 0.0
    holdout: float = eqx.field(static=True, default=1.0 / 3.0)
    adjoint: diffrax.AbstractAdjoint = diffrax.RecursiveCheckpointAdjoint()

    def split_times(self) -> list:
        """Per batch, each record's first held-out time, s: samples after it
        are held out."""
        return [b.ts[:, -1] * (1.0 - self.holdout) for b in self.batches]

    def residuals(self, u: dict, t_end=None) -> tuple[list, Array]:
        """Weighted residuals `(x_model - x)/noise_sd` per batch (shaped like
        its records) of the law at `u`, integrated to `t_end` (s, all by
        default), and whether every solve succeeded."""
        law = constrained(self.law, u)
        parts, oks = [], []
        for batch in self.batches:

            def one(system, ts):
                system = eqx.tree_at(lambda s: s.friction, system, law)
                return solve_at(system, ts, self.solver, self.adjoint, t_end)

            x, ok = eqx.filter_vmap(one, in_axes=(batch_axis, 0))(
                batch.systems, batch.ts
            )
            parts.append((x - batch.x) * batch.weight[:, None])
            oks.append(jnp.all(ok))
        return parts, jnp.all(jnp.stack(oks))

    def loss(self, u: dict, t_end) -> Float[Array, ""]:
        """`0.5*mean(r^2)` over the fitted samples up to `t_end` (s) plus the
        penalty; infinite where a solve failed (a line search backs off)."""
        parts, ok = self.residuals(u, t_end)
        total, count = 0.0, 0.0
        for batch, r, split in zip(self.batches, parts, self.split_times()):
            mask = (batch.ts <= t_end) & (batch.ts <= split[:, None])
            total = total + jnp.sum(jnp.where(mask, jnp.square(r), 0.0))
            count = count + jnp.sum(mask, dtype=float)
        value = 0.5 * total / count
        value = value + self.regularization * roughness(constrained(self.law, u))
        return jnp.where(ok & jnp.isfinite(value), value, jnp.inf)

    def scores(self, u: dict) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """RMS weighted residual (noise standard deviations) over the fitted
        part and over the held-out part of the records (NaN if a solve
        failed)."""
        parts, ok = self.residuals(u)
        sums = [0.0, 0.0]
        counts = [0.0, 0.0]
        for batch, r, split in zip(self.batches, parts, self.split_times()):
            fitted = batch.ts <= split[:, None]
            for i, mask in enumerate((fitted, ~fitted)):
                sums[i] = sums[i] + jnp.sum(jnp.where(mask, jnp.square(r), 0.0))
                counts[i] = counts[i] + jnp.sum(mask, dtype=float)
        rms = [jnp.sqrt(s / jnp.maximum(c, 1.0)) for s, c in zip(sums, counts)]
        return tuple(jnp.where(ok, value, jnp.nan) for value in rms)


@eqx.filter_jit
def _value_and_grad(objective: "EarlyStoppingObjective", u, t_end):
    return jax.value_and_grad(objective.loss)(u, t_end)


@eqx.filter_jit
def _update(
    objective: "EarlyStoppingObjective", optimizer, u, state, value, grad, t_end
):
    def value_fn(params):
        return objective.loss(params, t_end)

    # optax mixes int32 and int64 counters, which strict promotion refuses.
    with jax.numpy_dtype_promotion("standard"):
        updates, state = optimizer.update(
            grad, state, u, value=value, grad=grad, value_fn=value_fn
        )
    trial = optax.apply_updates(u, updates)
    cached_value = optax.tree_utils.tree_get(state, "value")
    cached_grad = optax.tree_utils.tree_get(state, "grad")
    if cached_value is None or cached_grad is None:
        cached_value, cached_grad = jax.value_and_grad(value_fn)(trial)
    return trial, state, cached_value, cached_grad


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
        fields: the fitted fields.
        train_rms: RMS weighted residual over the fitted part of the
            records, noise standard deviations.
        holdout_rms: the same over the held-out part.
        iterations: optimizer steps over all stages.
        best_iteration: the step whose parameters were kept.
        message: why the last stage stopped.
        wall_s: time of the iterations, s (compilation excluded).
        compile_s: tracing and compilation, s.
        history: `(iteration, t_end, loss)` after every step, and
        checks: `(iteration, train_rms, holdout_rms)` at every hold-out check.
    """

    law: AbstractFriction
    fields: tuple
    train_rms: float
    holdout_rms: float
    iterations: int
    best_iteration: int
    message: str
    wall_s: float
    compile_s: float
    history: list = field(default_factory=list)
    checks: list = field(default_factory=list)


def fit_learned(
    batches: list[ExperimentBatch],
    law: AbstractFriction,
    fields: Sequence[str],
    solver: SolverConfig,
    optimizer: optax.GradientTransformation | None = None,
    stages: Sequence[float] = DEFAULT_STAGES,
    max_iterations: int = 100,
    regularization: float = 0.0,
    holdout: float = 1.0 / 3.0,
    check_every: int = 5,
    patience: int = 4,
    loss_rtol: float = 1e-9,
) -> LearnedFit:
    """Fit the `fields` of `law` to the records of `batches` by `optimizer`.

    Args:
        batches: experiments of one shape each (`identification.make_batches`),
            whose friction laws are replaced by `law` in every simulation.
        law: the starting law (its other fields stay as they are).
        fields: the fitted fields, by name (`"increments"`, `"correction"`,
            `"Fc"`, ...); scalars are fitted as their logarithm.
        solver: the integrator (`SolverConfig`).
        optimizer: any optax transformation (default `optax.lbfgs()`, with
            its zoom line search).
        stages: fractions of the fitted part of every record fitted in turn
            (the last should be 1.0).
        max_iterations: the most optimizer steps per stage.
        regularization: weight of the `roughness` penalty (dimensionless).
        holdout: fraction of every record, at its end, left out of the fit
            and used for early stopping (0 < holdout < 1).
        check_every: steps between hold-out checks in the last stage.
        patience: the last stage stops after this many checks without a
            lower hold-out RMS.
        loss_rtol: a stage also stops when a step lowers the objective by
            less than this fraction.

    Returns:
        A `LearnedFit` with the law of the lowest hold-out RMS seen.
    """
    if not 0.0 < holdout < 1.0:
        raise ValueError(f"holdout must be between 0 and 1, got {holdout!r}")
    objective = LearnedObjective(
        batches=list(batches),
        law=law,
        solver=solver,
        regularization=jnp.asarray(regularization, dtype=float),
        holdout=float(holdout),
    )
    fitted_end = max(float(np.max(b.ts)) for b in batches) * (1.0 - holdout)
    run = minimize_with_early_stopping(
        objective,
        unconstrained(law, fields),
        fitted_end,
        optimizer=optimizer,
        stages=stages,
        max_iterations=max_iterations,
        check_every=check_every,
        patience=patience,
        loss_rtol=loss_rtol,
    )
    return LearnedFit(
        law=constrained(law, run.u),
        fields=tuple(fields),
        train_rms=run.train,
        holdout_rms=run.held,
        iterations=run.iterations,
        best_iteration=run.best_iteration,
        message=run.message,
        wall_s=run.wall_s,
        compile_s=run.compile_s,
        history=run.history,
        checks=run.checks,
    )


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
    """
    optimizer = optax.lbfgs() if optimizer is None else optimizer
    u = strongly_typed(u)
    clock = _Clock()
    history, checks = [], []
    iterations, best_iteration = 0, 0
    best_u, best_holdout = u, np.inf
    message = ""
    for index, fraction in enumerate(stages):
        last = index == len(stages) - 1
        t_end = jnp.asarray(fraction * fitted_end, dtype=float)
        state = init_state(optimizer, u)
        value, grad = clock.timed(_value_and_grad, objective, u, t_end)
        stale, message = 0, "maximum iterations reached"
        for step in range(1, max_iterations + 1):
            trial, trial_state, trial_value, trial_grad = clock.timed(
                _update, objective, optimizer, u, state, value, grad, t_end
            )
            if not np.isfinite(float(trial_value)):
                message = "a step the solver could not simulate: stopped"
                break
            improvement = float(value) - float(trial_value)
            u, state, value, grad = trial, trial_state, trial_value, trial_grad
            iterations += 1
            history.append((iterations, float(t_end), float(value)))
            if last and (step % check_every == 0 or step == max_iterations):
                train, held = (float(s) for s in clock.timed(scores, objective, u))
                checks.append((iterations, train, held))
                if held < best_holdout:
                    best_u, best_holdout, best_iteration, stale = (
                        u,
                        held,
                        iterations,
                        0,
                    )
                else:
                    stale += 1
                if stale >= patience:
                    message = f"early stopping: no better hold-out in {patience} checks"
                    break
            if 0 <= improvement <= loss_rtol * abs(float(value)):
                message = "objective stalled"
                break
    train, held = (float(s) for s in clock.timed(scores, objective, u))
    checks.append((iterations, train, held))
    if held < best_holdout:
        best_u, best_holdout, best_iteration = u, held, iterations
    train, held = (float(s) for s in clock.timed(scores, objective, best_u))
    return EarlyStoppingRun(
        u=best_u,
        train=train,
        held=held,
        iterations=iterations,
        best_iteration=best_iteration,
        message=message,
        wall_s=clock.run_s,
        compile_s=clock.compile_s,
        history=history,
        checks=checks,
    )


def learned_fit_json(result: LearnedFit, model: str) -> dict:
    """A fit.json for `result` (`frictionjax score --params` reads its
    `params`): every parameter of the fitted law by the registry's names
    (`frictionjax.models.parameter_values`), a spline's knots, the scores and
    the times. The registry builds a spline law on its default knots, so
    `score` takes a spline fit only where it has those knots (other knots give
    increments the registry law has not: `score` refuses them by name)."""
    from frictionjax.models import FRICTION_MODELS, parameter_values

    if not isinstance(result.law, FRICTION_MODELS.get(model, ())):
        raise ValueError(
            f"model: {model!r} is not the registry name of a "
            f"{type(result.law).__name__}"
        )
    knots = getattr(result.law, "knots", None)
    return {
        "model": model,
        "params": parameter_values(result.law),
        "knots": None if knots is None else list(knots),
        "fields": list(result.fields),
        "train_rms": result.train_rms,
        "holdout_rms": result.holdout_rms,
        "iterations": result.iterations,
        "best_iteration": result.best_iteration,
        "message": result.message,
        "wall_s": result.wall_s,
        "compile_s": result.compile_s,
    }
