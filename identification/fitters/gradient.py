"""The optax fitter: a stage of a fit by any optax gradient transformation.

The loss `0.5*sum(r^2)` of the weighted residuals and its gradient come from
one reverse-mode pass through the solver (`jax.value_and_grad` with diffrax's
checkpointed adjoint; exact since step sizes are rounded to a lattice, see
`frictionjax.solvers.resumable`). Any `optax.GradientTransformation` drives the
update: `optax.lbfgs()` (whose zoom line search calls the loss again through
`value_fn`: on the host, by the same compiled programs, `host_loss`),
`optax.adam(...)`, or a user's chain.

Each stage runs in preconditioned coordinates `u`, `theta = theta0 + P u`
with `P^T H P = I` for the Gauss-Newton matrix `H` at the stage's start, so
the optimizer sees a loss of unit curvature in every direction instead of one
whose eigenvalues span ten decades (sigma0 and sigma1 barely move the records;
Fs and Vs move them a lot).

Convergence is judged the way Gauss-Newton judges it, in standard errors: the
remaining Newton step `sqrt(g^T H^-1 g)` with `H = J^T J` (forward mode),
refreshed every `refresh` iterations and at the end, where the standard errors
need it anyway.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..convergence import FINAL, LOOSE, ConvergenceTest, distance
from ..evaluate import compiled_ahead
from ._base import AbstractFitter, StageContext, StageOutcome, StartFailed
from .host_loss import HostLoss


def adam_in_coordinates() -> optax.GradientTransformation:
    """The `"adam"` fitter's transformation: in `theta` (not preconditioned),
    a learning rate of 0.03 moves each log-fitted parameter by about 3 % per
    step, halved every 100 steps so the last steps resolve a fraction of a
    standard error. Adam is invariant to each coordinate's scale."""
    return optax.adam(
        optax.exponential_decay(0.03, transition_steps=100, decay_rate=0.5)
    )


def strongly_typed(tree):
    """`tree` with every array leaf strongly typed (same dtype and values).

    A weakly typed array (`jnp.asarray(0.0)`, or anything computed only
    from Python scalars) and its strongly typed twin are different input
    types to `jax.jit`, so a jitted step fed a weak value and then its own
    strong output compiles twice."""

    def strong(leaf):
        return jnp.asarray(leaf, dtype=leaf.dtype) if eqx.is_array(leaf) else leaf

    return jax.tree.map(strong, tree)


def init_state(optimizer: optax.GradientTransformation, params):
    """`optimizer.init(params)`, strongly typed (`strongly_typed`).

    optax starts some counters and scalars of its states weakly typed (L-BFGS'
    line-search value and step size, for example) and its `update` returns
    them strongly typed: without this a jitted update step compiles a second
    time at its second call, a minute for a fit through the stiff solver."""
    # optax mixes int32 and int64 counters, which strict promotion refuses.
    with jax.numpy_dtype_promotion("standard"):
        return strongly_typed(optimizer.init(strongly_typed(params)))


class _Preconditioned(eqx.Module):
    """The loss in coordinates `u` with `theta = theta0 + P u`, where
    `P = L^-T` and `L L^T` is the Gauss-Newton matrix at `theta0`: there the
    loss's curvature is the identity, which is what gradient methods need on
    a problem whose parameters differ by decades in their effect."""

    problem: eqx.Module
    theta0: jax.Array
    transform: jax.Array
    t_end: jax.Array

    def theta(self, u):
        return self.theta0 + self.transform @ u

    def loss(self, u):
        r, ok = self.problem.residuals(self.theta(u), self.t_end)
        value = 0.5 * jnp.sum(jnp.square(r))
        # A failed simulation is an infinite loss: a line search backs off.
        return jnp.where(ok & jnp.isfinite(value), value, jnp.inf)

    def parts(self) -> list["_Preconditioned"]:
        """The loss of each of the problem's parts (`parts()`: an open-loop
        problem's batches of records), in the same coordinates."""
        return [eqx.tree_at(lambda o: o.problem, self, p) for p in self.problem.parts()]


@compiled_ahead
@eqx.filter_jit
def _value_and_grad(objective: _Preconditioned, u):
    return jax.value_and_grad(objective.loss)(u)


def _value_and_grad_by_parts(objective: _Preconditioned, u, clock):
    """The loss and its gradient in `u`, one reverse-mode program per part of
    the problem (compiled side by side, `identification.clock.Clock.timed_parts`),
    summed."""
    outs = clock.timed_parts(_value_and_grad, [(o, u) for o in objective.parts()])
    if len(outs) == 1:
        return outs[0]
    return sum(o[0] for o in outs), sum(o[1] for o in outs)


def _apply(value_fn: HostLoss, optimizer, u, opt_state, loss, grad):
    """One optax update: the trial point and the new state."""
    # optax mixes int32 and int64 counters, which strict promotion refuses.
    with jax.numpy_dtype_promotion("standard"):
        updates, opt_state = optimizer.update(
            grad, opt_state, u, value=loss, grad=grad, value_fn=value_fn
        )
    return optax.apply_updates(u, updates), opt_state


@eqx.filter_jit
def _step(value_fn: HostLoss, optimizer, u, opt_state, loss, grad):
    """`_apply` alone, for a transformation that keeps no loss in its state:
    the loss and gradient at the trial point come after, by parts."""
    return _apply(value_fn, optimizer, u, opt_state, loss, grad)


@eqx.filter_jit
def update_step(value_fn: HostLoss, optimizer, u, opt_state, loss, grad):
    """One optax update of `optimizer` from `u` (a PyTree): the trial point,
    the new state, and the loss and gradient there (from a line search's
    state where it left them, else from `value_fn`). `loss` and `grad` are
    those at `u`. The search's evaluations run on the host (`HostLoss`), so
    this program holds optax's arithmetic alone."""
    trial, opt_state = _apply(value_fn, optimizer, u, opt_state, loss, grad)
    cached_value = optax.tree_utils.tree_get(opt_state, "value")
    cached_grad = optax.tree_utils.tree_get(opt_state, "grad")
    if cached_value is None or cached_grad is None:
        cached_value, cached_grad = jax.value_and_grad(value_fn)(trial)
    return trial, opt_state, cached_value, cached_grad


def compiled_step(clock, fn) -> Callable:
    """`fn` (an `eqx.filter_jit` optax step), compiled ahead at its first
    call for that call's arguments, the compilation counted by `clock`;
    later calls take arguments of the same types. Compiled ahead rather
    than timed by a second call (`Clock.timed`), which would run a line
    search twice."""
    compiled = None

    def step(*args):
        nonlocal compiled
        if compiled is None:
            start = time.perf_counter()
            compiled = fn.lower(*args).compile()
            clock.compile_s += time.perf_counter() - start
        return compiled(*args)

    return step


def _transform(hessian: np.ndarray) -> np.ndarray:
    """`L^-T` for `L L^T = H` (H regularised to be positive definite)."""
    hessian = 0.5 * (hessian + hessian.T)
    diagonal = np.maximum(np.diag(hessian), 1e-300)
    scaled = hessian / np.sqrt(np.outer(diagonal, diagonal))
    eigenvalues, vectors = np.linalg.eigh(scaled)
    eigenvalues = np.maximum(eigenvalues, 1e-12 * max(eigenvalues[-1], 1e-300))
    # scaled = V diag(e) V^T, so P = D^-1/2 V diag(e^-1/2) gives P^T H P = I.
    return (vectors / np.sqrt(eigenvalues)) / np.sqrt(diagonal)[:, None]


@dataclass(frozen=True)
class Optax(AbstractFitter):
    """Any optax transformation on reverse-mode gradients (module docstring).

    Attributes:
        transformation: the optax transformation (made once: `optax.lbfgs()`,
            `optax.adam(...)`, a chain of the user's).
        precondition: run in coordinates of unit curvature at each stage's
            start (one unit = one standard error; what `"lbfgs"` by name
            does); `False` (the default) runs in `theta` itself, where a
            learning rate is a relative change of a log-fitted parameter.
        test: converged where the last step and the gradient, measured in
            the Gauss-Newton metric (the predicted decrease
            `g^T H^-1 g / s^2`, a gradient test in chi-square units), pass it
            (`identification.convergence`; `LOOSE` in intermediate stages).
        refresh: iterations between Gauss-Newton matrix refreshes.
    """

    transformation: optax.GradientTransformation
    precondition: bool = False
    test: ConvergenceTest = FINAL
    refresh: int = 10

    default_max_iterations = 200

    def __hash__(self):
        return id(self)

    def run_stage(self, theta: np.ndarray, context: StageContext) -> StageOutcome:
        return optax_stage(
            context.problem,
            self.transformation,
            theta,
            context.t_end,
            context.max_iterations,
            self.test if context.final else LOOSE,
            context.linearized,
            context.clock,
            context.progress,
            context.history,
            refresh=self.refresh,
            precondition=self.precondition,
            noise_scale=context.noise_scale,
            saved=context.saved,
            save=context.save,
        )


def optax_stage(
    problem,
    optimizer: optax.GradientTransformation,
    theta: np.ndarray,
    t_end: float,
    max_iterations: int,
    test: ConvergenceTest,
    linearized: Callable,
    clock,
    progress=None,
    history: list | None = None,
    refresh: int = 10,
    precondition: bool = True,
    noise_scale: Callable | None = None,
    saved: dict | None = None,
    save: Callable | None = None,
):
    """Run `optimizer` on the loss of `problem` windowed at `t_end` (s).

    Args:
        problem: the residual problem (`residuals(theta, t_end)`).
        optimizer: any optax transformation.
        theta: start, the problem's coordinates.
        t_end: window end, s.
        max_iterations: the most gradient evaluations.
        test: converged where the last step (in standard errors) and the
            gradient in the Gauss-Newton metric (`g^T H^-1 g / s^2`,
            chi-square units) pass it (`identification.convergence`).
        linearized: `theta -> (loss, gradient, J^T J, ok, residuals)` by
            forward mode (the fit's own, timed).
        clock: the fit's compile/run timer (`identification.clock.Clock`).
        progress: a tqdm bar, ticked once per iteration.
        history: accepted losses are appended here.
        refresh: iterations between Gauss-Newton matrix refreshes.
        precondition: run in coordinates of unit curvature (one unit = one
            standard error at the stage's start); `False` runs in
            `log(params)`, where a learning rate is a relative change.
        noise_scale: `loss -> s^2` of the test (default 1).
        saved: a state `save` was given, to continue from instead of
            starting at `theta` (`identification.checkpoint`).
        save: called with the stage's state (iterate, optimizer state,
            preconditioner) after every accepted step.

    Returns:
        A `StageOutcome` with the Gauss-Newton matrix and residuals at its
        end.
    """
    theta = np.asarray(theta, dtype=float)
    if saved is None:
        value, gradient, hessian, ok, residuals = linearized(theta)
        if not ok:
            raise StartFailed("the simulation failed at the starting parameters")
        transform = _transform(hessian) if precondition else np.eye(theta.size)
    else:
        theta, transform = np.asarray(saved["theta0"]), np.asarray(saved["transform"])
        hessian, residuals = np.asarray(saved["hessian"]), saved["residuals"]
    objective = _Preconditioned(
        problem=problem,
        theta0=jnp.asarray(theta, dtype=float),
        transform=jnp.asarray(transform, dtype=float),
        t_end=jnp.asarray(t_end, dtype=float),
    )
    u = jnp.zeros(objective.theta0.shape, dtype=float)
    opt_state = init_state(optimizer, u)
    # A transformation that keeps the loss in its state (optax's line
    # searches) evaluates it inside its update (`update_step`); any other's
    # update is apart from the loss and gradient at its trial point. Either
    # way the loss and gradient come from one program per part of the
    # problem, run on the host (`HostLoss`).
    searches = optax.tree_utils.tree_get(opt_state, "value") is not None
    value_fn = HostLoss(
        lambda at: _value_and_grad_by_parts(objective, jnp.asarray(at), clock), u
    )
    update = compiled_step(clock, update_step if searches else _step)
    # The stage's start: the loss and the gradient in u (g_u = P^T g_theta)
    # from the linearisation already taken, so no reverse pass is compiled
    # for it.
    iterations, evaluations, scale = 1, 0, 1.0
    message, converged = "maximum iterations reached", False
    scale_of = (lambda loss: 1.0) if noise_scale is None else noise_scale
    last_step, lowered = None, np.inf
    if saved is None:
        value = jnp.asarray(value, dtype=float)
        grad = jnp.asarray(transform.T @ gradient, dtype=float)
    else:
        u = jnp.asarray(saved["u"])
        structure = jax.tree.structure(opt_state)
        opt_state = jax.tree.unflatten(
            structure, [jnp.asarray(leaf) for leaf in saved["opt_state"]]
        )
        value, grad = jnp.asarray(saved["value"]), jnp.asarray(saved["grad"])
        iterations, evaluations = int(saved["iterations"]), int(saved["evaluations"])
        scale = float(saved["scale"])
        last_step = None if saved["step"] is None else np.asarray(saved["step"])
        lowered = float(saved["lowered"])
    while True:
        # g_theta = P^-T g_u; the Gauss-Newton matrix is the last refreshed.
        gradient = np.linalg.solve(transform.T, np.asarray(grad))
        where = distance(last_step, gradient, hessian, scale_of(float(value)), lowered)
        if test.met(where):
            converged, message = True, f"converged: {where.text()}"
            break
        if iterations >= max_iterations:
            message = f"{message}; {where.text()}"
            break
        args = (value_fn, optimizer, u, opt_state, value, grad)
        if searches:
            trial, trial_state, trial_value, trial_grad = update(*args)
        else:
            trial, trial_state = update(*args)
        if scale != 1.0:  # after a non-finite trial
            trial = u + scale * (trial - u)
        if scale != 1.0 or not searches:  # evaluated once, where it ends
            trial_value, trial_grad = _value_and_grad_by_parts(objective, trial, clock)
        evaluations += 1
        searched = optax.tree_utils.tree_get(trial_state, "num_linesearch_steps")
        if searched is not None:
            clock.calls["linesearch_steps"] = clock.calls.get(
                "linesearch_steps", 0
            ) + int(searched)
        finite = np.isfinite(float(trial_value)) and bool(
            jnp.all(jnp.isfinite(trial_grad))
        )
        if not finite:
            # A step into a region where the model cannot be simulated (or
            # its gradient overflows) is taken back and shortened.
            scale *= 0.5
            if scale < 1e-6:
                message = "no finite step: the simulation fails around theta"
                break
            continue
        scale = min(1.0, 2.0 * scale)
        last_step = transform @ np.asarray(trial - u)
        lowered = abs(float(value) - float(trial_value))
        u, opt_state, value, grad = trial, trial_state, trial_value, trial_grad
        iterations += 1
        if history is not None:
            history.append(float(value))
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{float(value):.6g}", t_end=f"{t_end:.3g}s")
        if iterations % refresh == 0:
            _, _, hessian, _, residuals = linearized(np.asarray(objective.theta(u)))
        if save is not None:
            save(
                dict(
                    theta0=theta,
                    transform=transform,
                    u=np.asarray(u),
                    opt_state=[np.asarray(x) for x in jax.tree.leaves(opt_state)],
                    value=np.asarray(value),
                    grad=np.asarray(grad),
                    iterations=iterations,
                    evaluations=evaluations,
                    scale=scale,
                    step=last_step,
                    lowered=lowered,
                    hessian=hessian,
                    residuals=np.asarray(residuals),
                )
            )
    theta = np.asarray(objective.theta(u))
    loss, gradient, hessian, _, residuals = linearized(theta)
    where = distance(last_step, gradient, hessian, scale_of(loss), lowered)
    if not converged and test.met(where):
        converged, message = True, f"converged: {where.text()}"
    return StageOutcome(
        theta,
        loss,
        iterations,
        evaluations,
        hessian,
        residuals,
        converged,
        message,
        where,
    )
