"""Closed-loop identification of the EMPS carriage by input or output error.

The model's closed loop is simulated over the record (the controller is part
of the model) and its parameters are adjusted by the project's
Levenberg-Marquardt (`identification.levenberg_marquardt`, the engine of every
fit) with forward-mode Jacobians through the whole simulation:

- input error (`loss="input"`, the benchmark authors' recommendation for
  closed-loop data): the simulated controller output against the recorded
  `vir`;
- output error (`loss="output"`): the simulated position against `qm`, which
  is nearly insensitive to the parameters when the loop tracks well;
- `loss="both"`: the two stacked, each as a relative error in percent.

Positive parameters are fitted in log space. Standard errors come from the
Gauss-Newton approximation of the Fisher information at the optimum,
`s^2*(J^T J)^-1` with `s^2 = ||r||^2/(N - P)`; the residuals of a closed-loop
record are correlated in time, so these are lower bounds on the real
uncertainty.

Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019;
A. Janot, P.-O. Vandanjon, M. Gautier, "A generic instrumental variable
approach for industrial robot identification", IEEE TCST 22(1), 2014.
"""

import time
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax.models import (
    FRICTION_MODELS,
    default_parameters,
    friction_parameters,
)

from ..levenberg_marquardt import levenberg_marquardt
from ..uncertainty import gauss_newton_uncertainty
from .closed_loop import (
    EMPS_CONSTANTS,
    LATENCY_PARAMETERS,
    MODEL_PARAMETERS,
    SIGNED_PARAMETERS,
    LoopStart,
    check_model,
    simulate_from,
    simulate_record,
    simulation_errors,
)
from .data import EMPSRecord
from .idim import idim_ls

LOSSES = ("input", "output", "both")


@dataclass
class FitResult:
    """The outcome of one closed-loop fit.

    Attributes:
        model: carriage model name.
        params: fitted values (and the fixed ones), by name, SI units.
        stderr: standard errors of the fitted parameters.
        initial: the starting values.
        loss: final `0.5*||r||^2` with `r` in percent of the measured norm.
        iterations: Levenberg-Marquardt iterations.
        wall_s: wall time of the fit (compile included), s.
        converged: whether the relative cost decrease fell below `tol`.
        errors: relative errors (percent) of position, velocity and force of
            the closed-loop simulation on the fitted rows.
        fitted: the names that were fitted.
        history: cost after each accepted iteration.
    """

    model: str
    params: dict
    stderr: dict
    initial: dict
    loss: float
    iterations: int
    wall_s: float
    converged: bool
    errors: dict
    fitted: tuple
    history: list = field(default_factory=list)

    def to_json(self) -> dict:
        """The `fit.json` contents (the keys every fit writes, docs/file-formats.md,
        plus `errors`)."""
        return {
            "params": {name: self.params[name] for name in self.fitted},
            "stderr": self.stderr,
            "initial": {name: self.initial[name] for name in self.fitted},
            "loss": self.loss,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "converged": self.converged,
            "model": self.model,
            "known": {k: v for k, v in self.params.items() if k not in self.fitted},
            "errors_percent": self.errors,
        }


def fittable(model: str) -> tuple:
    """Names `fit_closed_loop` may fit for `model`: its default parameters
    (`MODEL_PARAMETERS`), the law's shape parameters, `offset` and the
    controller `latency`."""
    check_model(model)
    shape = tuple(
        name
        for name in friction_parameters(model)
        if name not in friction_parameters(model, shape=False)
    )
    extra = ("offset",) if "offset" not in MODEL_PARAMETERS[model] else ()
    return MODEL_PARAMETERS[model] + shape + extra + ("latency",)


def _kind(name: str) -> str:
    if name in SIGNED_PARAMETERS:
        return "linear"
    if name in LATENCY_PARAMETERS:
        return "fraction"
    return "log"


def _to_theta(kind: str, value: float, dt: float) -> float:
    if kind == "log":
        return float(np.log(value))
    if kind == "fraction":
        fraction = float(np.clip(value / dt, 1e-6, 1 - 1e-6))
        return float(np.log(fraction / (1.0 - fraction)))
    return float(value)


def _from_theta(kind: str, theta, dt: float):
    if kind == "log":
        return jnp.exp(theta)
    if kind == "fraction":
        return dt * jax.nn.sigmoid(theta)
    return theta


def _dvalue_dtheta(kind: str, value: float, dt: float) -> float:
    if kind == "log":
        return value
    if kind == "fraction":
        fraction = value / dt
        return dt * fraction * (1.0 - fraction)
    return 1.0


def initial_guess(record: EMPSRecord, model: str, gain: float) -> dict:
    """A start from the data alone: IDIM-LS, and for dynamic laws a static map
    near it.

    A direction-dependent law starts from the asymmetric IDIM-LS estimate,
    every other law from the symmetric one: `Fc`, `Fv`, `M`, `offset`, with
    `sigma2 = Fv`, `Fs = 1.2*Fc`, `Vs = 10 mm/s` and soft bristles,
    `sigma0 = 1e5 N/m` (about 0.2 mm of presliding at Fc), damped at 0.1 of
    critical against the mass (`sigma1 = 0.2*sqrt(sigma0*M)`). GMS's element
    stiffnesses keep their defaults, which sum to the same 1e5 N/m (the
    comparison table starts GMS from the LuGre fit instead, `nested_start`).
    Other parameters keep the law's defaults.
    """
    check_model(model)
    if FRICTION_MODELS[model].direction_dependent:
        return dict(idim_ls(record, "coulomb_viscous_asymmetric", gain=gain).params)
    symmetric = idim_ls(record, "coulomb_viscous", gain=gain).params
    sigma0 = 1e5
    start = {
        **symmetric,
        "sigma0": sigma0,
        "sigma1": 0.2 * np.sqrt(sigma0 * symmetric["M"]),
        "sigma2": symmetric["Fv"],
        "Fs": 1.2 * symmetric["Fc"],
        "Vs": 1e-2,
    }
    allowed = set(MODEL_PARAMETERS[model]) | {"M", "offset"}
    return {name: value for name, value in start.items() if name in allowed}


def nested_start(model: str, values: dict) -> dict:
    """A start for `model` from the fit of a law it contains (`values`, a
    `FitResult.params`), the continuation the flexible laws also start from
    (`identification.emps.learned`): every name `model` may fit
    (`fittable`) that `values` has (M, offset, latency and the shared
    friction parameters), and for GMS the element stiffnesses
    `k_i = alpha_i*sigma0` from a LuGre (or elasto-plastic) fit.

    Why GMS from LuGre: with `k_i = alpha_i*sigma0` and fractions summing to
    1, the elements' total stiffness `sum(k_i)` is LuGre's bristle stiffness
    and the shared damper `sigma1` LuGre's, so the presliding contact (an
    exact spring and damper while the elements stick) is LuGre's; `sigma2`,
    `Fc`, `Fs`, `Vs` give the same Stribeck map, and every element slips at
    LuGre's steady deflection `g(v)/sigma0`. The fit thus starts where the
    nested law's fit ended (a force error within a few thousandths of a
    percent of LuGre's on the EMPS record), not at `initial_guess`'s
    element stiffnesses (the class defaults, summing to 1e5 N/m against the
    EMPS LuGre fit's 1.37e6 N/m). At this start the three elements act as
    one (each `k_i` is seen, to first order, only through their sum), so
    its Jacobian is singular there; the damped steps leave that line.

    Args:
        model: the law to start (a carriage model).
        values: the fitted values of the nested law's carriage fit.

    Returns:
        Starting values by name, for `fit_closed_loop`'s `initial`.
    """
    check_model(model)
    allowed = fittable(model)
    start = {name: float(values[name]) for name in allowed if name in values}
    if model == "gms":
        defaults = default_parameters(model)
        elements = [name for name in allowed if name.startswith("k_")]
        for i, name in enumerate(elements, start=1):
            alpha = float(values.get(f"alpha_{i}", defaults[f"alpha_{i}"]))
            start[name] = alpha * float(values["sigma0"])
    return start


class _Problem(eqx.Module):
    """The residual of one fit as a function of the transformed parameters."""

    model: str = eqx.field(static=True)
    names: tuple = eqx.field(static=True)
    kinds: tuple = eqx.field(static=True)
    dt: float = eqx.field(static=True)
    loss: str = eqx.field(static=True)
    delay: int = eqx.field(static=True)
    substeps: int | None = eqx.field(static=True)
    base: dict
    start: LoopStart
    vir: Float[Array, " n"]
    qm: Float[Array, " n"]
    vir_norm: float = eqx.field(static=True)
    qm_norm: float = eqx.field(static=True)

    def values(self, theta):
        values = dict(self.base)
        for i, (name, kind) in enumerate(zip(self.names, self.kinds)):
            values[name] = _from_theta(kind, theta[i], self.dt)
        return values

    def __call__(self, theta):
        simulated = simulate_from(
            self.model, self.values(theta), self.start, self.delay, self.substeps
        )
        parts = []
        if self.loss in ("input", "both"):
            parts.append(100.0 * (self.vir - simulated.voltage) / self.vir_norm)
        if self.loss in ("output", "both"):
            parts.append(100.0 * (self.qm - simulated.position) / self.qm_norm)
        return jnp.concatenate(parts)


@eqx.filter_jit
def _residual(problem: _Problem, theta):
    return problem(theta)


@eqx.filter_jit
def _residual_and_jacobian(problem: _Problem, theta):
    def with_aux(theta):
        r = problem(theta)
        return r, r

    jacobian, residual = jax.jacfwd(with_aux, has_aux=True)(theta)
    return residual, jacobian


def fit_closed_loop(
    record: EMPSRecord,
    model: str = "coulomb_viscous",
    initial: dict | None = None,
    known: dict | None = None,
    names: tuple | None = None,
    loss: str = "input",
    delay: int = 1,
    substeps: int | None = None,
    max_iterations: int = 40,
    tol: float = 1e-6,
) -> FitResult:
    """Fit the carriage model to a closed-loop record.

    Args:
        record: the measured record (rows used for the fit).
        model: a carriage model (`MODEL_PARAMETERS`): "coulomb_viscous",
            "coulomb_viscous_asymmetric", "lugre", "elastoplastic" or "gms".
        initial: starting values by name; missing ones from `initial_guess`.
        known: rig constants and fixed parameters (`gtau`, `kp`, `kv`,
            `vmax`, `n`, ...); missing ones from `EMPS_CONSTANTS`.
        names: parameters to fit (default: the model's, `MODEL_PARAMETERS`).
        loss: "input" (controller output), "output" (position) or "both".
        delay: controller output delay, samples.
        substeps: integrator steps per period (default by model).
        max_iterations: Levenberg-Marquardt iteration limit.
        tol: stop when the relative cost decrease of an accepted step is below.

    Returns:
        A `FitResult`.
    """
    started = time.perf_counter()
    check_model(model)
    if loss not in LOSSES:
        raise ValueError(f"loss: expected one of {LOSSES}, got {loss!r}")
    names = tuple(MODEL_PARAMETERS[model] if names is None else names)
    allowed = fittable(model)
    for name in names:
        if name not in allowed:
            raise ValueError(
                f"params: {name!r} cannot be fitted for model {model!r} "
                f"(choose from {list(allowed)})"
            )
    constants = {**EMPS_CONSTANTS, **(known or {})}
    start = {**initial_guess(record, model, constants["gtau"]), **(initial or {})}
    base = {**constants, **start}
    if "latency" in names and "latency" not in base:
        base["latency"] = 0.5 * record.dt
    defaults = default_parameters(model)
    base |= {name: defaults[name] for name in names if name not in base}
    kinds = tuple(_kind(name) for name in names)
    for name, kind in zip(names, kinds):
        if kind == "log" and not base[name] > 0:
            raise ValueError(f"initial: {name} must be > 0, got {base[name]!r}")
        if kind == "fraction" and not 0 <= base[name] <= record.dt:
            raise ValueError(f"initial: {name} must be in [0, dt], got {base[name]!r}")
    problem = _Problem(
        model=model,
        names=names,
        kinds=kinds,
        dt=record.dt,
        loss=loss,
        delay=delay,
        substeps=substeps,
        base={k: jnp.asarray(float(v)) for k, v in base.items()},
        start=LoopStart.from_record(record, base, delay),
        vir=jnp.asarray(record.vir),
        qm=jnp.asarray(record.qm),
        vir_norm=float(np.linalg.norm(record.vir)),
        qm_norm=float(np.linalg.norm(record.qm)),
    )
    theta = jnp.asarray(
        [_to_theta(kind, base[n], record.dt) for n, kind in zip(names, kinds)]
    )
    theta, iterations, converged, history, jacobian, residual = _levenberg_marquardt(
        problem, theta, max_iterations, tol
    )
    values = {k: float(v) for k, v in problem.values(theta).items()}
    derivative = [_dvalue_dtheta(k, values[n], record.dt) for n, k in zip(names, kinds)]
    stderr = _standard_errors(names, derivative, jacobian, residual)
    simulated = simulate_record(model, values, record, delay, substeps)
    return FitResult(
        model=model,
        params=values,
        stderr=stderr,
        initial={k: float(v) for k, v in base.items()},
        loss=float(0.5 * residual @ residual),
        iterations=iterations,
        wall_s=time.perf_counter() - started,
        converged=bool(converged),
        errors=simulation_errors(
            record, simulated.position, simulated.voltage, values["gtau"]
        ),
        fitted=names,
        history=history,
    )


def _levenberg_marquardt(problem, theta, max_iterations, tol):
    """The project's Levenberg-Marquardt (`identification.levenberg_marquardt`)
    on the carriage residuals: converged when an accepted step lowers the
    cost by less than `tol` (relative), or when no step lowers it."""

    history: list = []

    def linearize(th):
        residual, jacobian = (
            np.asarray(a) for a in _residual_and_jacobian(problem, jnp.asarray(th))
        )
        value = 0.5 * float(residual @ residual)
        gradient, hessian = jacobian.T @ residual, jacobian.T @ jacobian
        ok = bool(np.isfinite(value)) and bool(np.all(np.isfinite(jacobian)))
        if not history:  # the starting cost (the engine appends accepted ones)
            history.append(value)
        return value, gradient, hessian, ok, (residual, jacobian)

    def trial_loss(th):
        residual = np.asarray(_residual(problem, jnp.asarray(th)))
        value = 0.5 * float(residual @ residual)
        return value, bool(np.isfinite(value))

    theta, value, iterations, _, state, converged, _ = levenberg_marquardt(
        linearize,
        trial_loss,
        np.asarray(theta),
        max_iterations + 1,
        loss_rtol=tol,
        param_atol=np.inf,
        decrement_tol=None,
        history=history,
    )
    residual, jacobian = state["residuals"]
    return theta, iterations - 1, converged, history, jacobian, residual


def _standard_errors(names, derivative, jacobian, residual) -> dict:
    """Standard errors from the Gauss-Newton Fisher information with the noise
    variance estimated from the residuals, `s^2 = |r|^2/(N - P)`
    (`identification.gauss_newton_uncertainty`)."""
    rows, columns = jacobian.shape
    variance = float(residual @ residual) / max(rows - columns, 1)
    # Only dp/dtheta enters the standard errors; the values are placeholders.
    uncertainty = gauss_newton_uncertainty(
        names,
        {n: 1.0 for n in names},
        jacobian.T @ jacobian,
        noise_scale=variance,
        value_derivative=dict(zip(names, derivative)),
    )
    return uncertainty.stderr


def holdout_split(record: EMPSRecord, fraction: float = 2.0 / 3.0) -> int:
    """The first row of the hold-out part: the last `1 - fraction` is held out."""
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    return int(round(fraction * len(record)))
