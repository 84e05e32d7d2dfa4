"""Closed-loop identification of the EMPS carriage by input or output error.

The carriage's closed loop (`frictionjax.ClosedLoop`, the controller part of
the model) is simulated over the record and its parameters are adjusted by
the general engine (`identification.fit` on an
`identification.problems.ClosedLoopProblem`), with Levenberg-Marquardt on
forward-mode Jacobians through the whole simulation:

- input error (`loss="input"`, the benchmark authors' recommendation for
  closed-loop data): the simulated controller output against the recorded
  `vir`;
- output error (`loss="output"`): the simulated position against `qm`, which
  is nearly insensitive to the parameters when the loop tracks well;
- `loss="both"`: the two stacked, each as a relative error in percent.

Each parameter moves in the coordinate its field declares: log for the mass
and the friction levels, none for the signed `offset`, `dt*sigmoid` for the
latency in `[0, dt]` (`identification.transforms`). Standard errors come
from the Gauss-Newton approximation of the Fisher information at the
optimum, `s^2*(J^T J)^-1` with `s^2 = ||r||^2/(N - P)`; the residuals of a
closed-loop record are correlated in time, so these are lower bounds on the
real uncertainty.

Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019;
A. Janot, P.-O. Vandanjon, M. Gautier, "A generic instrumental variable
approach for industrial robot identification", IEEE TCST 22(1), 2014.
"""

import math

import numpy as np

from frictionjax.models import (
    FRICTION_MODELS,
    default_parameters,
    friction_parameters,
)

from .._fit import fit
from ..convergence import ConvergenceTest
from ..experiment import Experiment
from ..fitters import LevenbergMarquardt
from ..problems.closed_loop import LOSSES as LOSSES
from ..problems.closed_loop import closed_loop_problem
from ..solution import FitSolution
from .closed_loop import (
    EMPS_CONSTANTS,
    MODEL_PARAMETERS,
    build_friction,
    carriage_loop,
    check_model,
    default_integrator,
    default_substeps,
    simulation_errors,
)
from .data import EMPSRecord
from .idim import idim_ls


def fittable(model: str) -> tuple:
    """The carriage names a fit of `model` is commonly asked for: its default
    parameters (`MODEL_PARAMETERS`), the law's shape parameters, `offset`
    and the controller `latency` (any other float of the loop may be fitted
    too, by its full path)."""
    check_model(model)
    shape = tuple(
        name
        for name in friction_parameters(model)
        if name not in friction_parameters(model, shape=False)
    )
    extra = ("offset",) if "offset" not in MODEL_PARAMETERS[model] else ()
    return MODEL_PARAMETERS[model] + shape + extra + ("latency",)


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


def carriage_fitter(tol: float = 1e-6) -> LevenbergMarquardt:
    """The Levenberg-Marquardt of the carriage fit (`fit_closed_loop`):
    converged by the statistical test (`identification.convergence`, the
    noise level estimated from the residuals, which are percent of the
    signal, not weighted by a noise level) or where an accepted step lowers
    the loss by less than `tol` (relative), the tolerance the README's
    figures were stated at; no bound on a step."""
    return LevenbergMarquardt(
        test=ConvergenceTest(loss_rtol=tol),
        loose=ConvergenceTest(step_se=math.inf, decrease_chi2=1.0, loss_rtol=1e-4),
        max_step=None,
    )


def carriage_experiment(
    record: EMPSRecord,
    model: str,
    values: dict,
    delay: int = 1,
    substeps: int | None = None,
    name: str = "emps",
    law=None,
    integrator: str | None = None,
) -> Experiment:
    """The `identification.Experiment` of `record` with the carriage model
    `model` (or the friction law `law` itself) at `values` (the carriage's
    names, `EMPS_CONSTANTS` completing them)."""
    values = {**EMPS_CONSTANTS, **values}
    if law is None and model is None:
        raise ValueError("model: give a carriage model or the law itself")
    if law is None:
        law = build_friction(model, values)
        substeps = default_substeps(model) if substeps is None else substeps
        integrator = default_integrator(model) if integrator is None else integrator
    loop = carriage_loop(
        law, values, delay, record.dt, substeps or 8, integrator or "rk4"
    )
    return Experiment(
        name=name,
        system=loop,
        record=record,
        measured=("vir",),
        noise_sd=1.0,
        noise_sd_given=False,
        kind="carriage",
        model=model,
    )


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
    progress: bool = False,
) -> FitSolution:
    """Fit the carriage model to a closed-loop record.

    Args:
        record: the measured record (rows used for the fit).
        model: a carriage model (`MODEL_PARAMETERS`): "coulomb_viscous",
            "coulomb_viscous_asymmetric", "lugre", "elastoplastic" or "gms".
        initial: starting values by name; missing ones from `initial_guess`.
        known: rig constants and fixed parameters (`gtau`, `kp`, `kv`,
            `vmax`, `n`, ...); missing ones from `EMPS_CONSTANTS`.
        names: parameters to fit (default: the model's, `MODEL_PARAMETERS`);
            any float of the loop by name.
        loss: "input" (controller output), "output" (position) or "both".
        delay: controller output delay, samples.
        substeps: integrator steps per period (default by model).
        max_iterations: the most Levenberg-Marquardt steps.
        tol: stop when the relative cost decrease of an accepted step is below.
        progress: show the fit's progress bar.

    Returns:
        A `FitSolution`; its `systems[0]` is the fitted closed loop
        (`closed_loop_errors` scores it on any record).
    """
    check_model(model)
    if loss not in LOSSES:
        raise ValueError(f"loss: expected one of {LOSSES}, got {loss!r}")
    names = tuple(MODEL_PARAMETERS[model] if names is None else names)
    constants = {**EMPS_CONSTANTS, **(known or {})}
    start = {**initial_guess(record, model, constants["gtau"]), **(initial or {})}
    base = {**constants, **start}
    if "latency" in names and "latency" not in base:
        base["latency"] = 0.5 * record.dt
    defaults = default_parameters(model)
    base |= {
        name: defaults[name] for name in names if name in defaults and name not in base
    }
    experiment = carriage_experiment(record, model, base, delay, substeps)
    try:
        problem = closed_loop_problem([experiment], names, loss=loss)
    except ValueError as error:
        raise ValueError(f"params: {error}") from None
    return fit(
        problem,
        carriage_fitter(tol),
        stages=(1.0,),
        max_iterations=max_iterations + 1,
        strategy="continuation",
        progress=progress,
        optimizer_name="lm",
    )


def closed_loop_errors(record: EMPSRecord, loop, rows=slice(None)) -> dict:
    """The relative errors (percent) of position, velocity and force of the
    closed loop `loop` (a fitted `frictionjax.ClosedLoop`, e.g.
    `FitSolution.systems[0]`) simulated over the whole `record`, scored on
    its rows `rows`."""
    from ..problems.closed_loop import LoopStart

    start = LoopStart.from_record(record, loop.controller, float(loop.carriage.gain))
    simulated = start.simulate(loop)
    part = record.window(rows.start or 0, rows.stop or len(record))
    return simulation_errors(
        part,
        np.asarray(simulated.position)[rows],
        np.asarray(simulated.voltage)[rows],
        float(loop.carriage.gain),
    )


def holdout_split(record: EMPSRecord, fraction: float = 2.0 / 3.0) -> int:
    """The first row of the hold-out part: the last `1 - fraction` is held out."""
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    return int(round(fraction * len(record)))
