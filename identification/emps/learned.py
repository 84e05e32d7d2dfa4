"""The flexible friction laws on the EMPS carriage: a spline Stribeck curve
(`spline_lugre`, `spline_lugre_asymmetric`) and LuGre plus a network
correction (`greybox_lugre`), fitted by optax through the closed loop.

The objective is the input error of `identification.emps.fit` (the simulated
controller output against the recorded `vir`), as a squared relative error
in percent, `0.5*(100*||vir - u_sim||/||vir||)^2` over the fitted rows, plus
`regularization*roughness(law)` (`identification.learned.roughness`). Its
gradient is one reverse-mode pass (`jax.value_and_grad`) through
`simulate_closed_loop`'s scan, for the dozens of entries of a spline's
increments or a network's weights together. The optimisation is
`identification.learned.minimize_with_early_stopping`: L-BFGS, continuation in
record length (the window end is traced: the scan runs over all fitted rows
at every stage and the rows after the window end get no weight), early
stopping on a validation piece.

The validation piece is the last `validation` fraction (a quarter by
default) of the rows handed to the fit: never fitted, it picks the stopping
point. With the hold-out protocol of `identification.emps.compare` (fit on
`record.window(0, holdout_split(record))`) the scored last third is
therefore never seen by the fit, its stopping rule included.

Every fit starts from the LuGre + latency carriage fit of the same rows
(`start_law`): M, offset and latency from it, and fitted again with the law
(reverse mode makes them free, and a new friction curve moves the offset and
the mass it trades against); the grey-box law is that LuGre exactly (zero
output layer); the spline law goes through its Stribeck curve at the knots
(drops of at least `MIN_DROP`), unless that curve rises (`Fs < Fc`, as on
this record), which a non-increasing spline cannot follow: it then starts
nearly flat at `Fc`.

    python -m identification.emps.learned --out results/emps_learned [--data PATH]
"""

import time
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import AbstractFriction, LuGre, SampledRecord
from frictionjax.friction import AsymmetricSplineLuGre, GreyBoxLuGre, SplineLuGre
from frictionjax.friction.greybox import DEFAULT_WIDTH, zero_correction
from frictionjax.friction.spline import inverse_softplus

from ..learned import (
    EarlyStoppingRun,
    constrained,
    minimize_with_early_stopping,
    roughness,
    scores,
    unconstrained,
)
from .closed_loop import (
    EMPS_CONSTANTS,
    LoopStart,
    simulate_law,
    simulation_errors,
    window_errors,
)
from .data import EMPSRecord
from .fit import _from_theta, _kind, _to_theta

#: Knot speeds of the carriage's spline curves, m/s: dense where the LuGre
#: fit's Stribeck curve bends (Vs = 13 mm/s), up to the record's 0.2 m/s.
CARRIAGE_KNOTS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.045, 0.065, 0.09, 0.13, 0.2)

#: The drop between neighbouring knots of a nearly flat starting curve, N:
#: small against Fc (about 20 N), but with `softplus' = 0.05` its increments
#: still receive a gradient (an exactly flat curve has none).
FLAT_DROP = 0.05

#: The least drop between knots of a start through a LuGre curve, N (where
#: the curve is flat to rounding, beyond a few Vs).
MIN_DROP = 1e-3

#: Velocity scale of the grey-box network's first input, m/s (the record
#: moves at up to about 0.2 m/s).
VELOCITY_SCALE = 0.1

#: The comparison row (`identification.emps.compare.VARIANTS`) whose fit of
#: the same rows every start is made from.
LUGRE_VARIANT = "LuGre + latency"

#: The LuGre values a start is made from.
LUGRE_NAMES = ("sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs")

#: The flexible laws this module fits.
LEARNED_MODELS = ("spline_lugre", "spline_lugre_asymmetric", "greybox_lugre")

#: The law's fields fitted with it (scalars in logs, arrays and networks as
#: they are).
LAW_FIELDS = {
    "spline_lugre": ("sigma0", "sigma1", "sigma2", "Fc", "increments"),
    "spline_lugre_asymmetric": (
        "sigma0",
        "sigma1",
        "sigma2",
        "Fc_pos",
        "Fc_neg",
        "increments_pos",
        "increments_neg",
    ),
    "greybox_lugre": ("sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs", "correction"),
}

#: Carriage parameters fitted with the law. The asymmetric curve's two levels
#: are collinear with a constant force, so its offset stays at the start's.
CARRIAGE_FIELDS = {
    "spline_lugre": ("M", "offset", "latency"),
    "spline_lugre_asymmetric": ("M", "latency"),
    "greybox_lugre": ("M", "offset", "latency"),
}

#: Weight of the roughness penalty per law: a smoothness penalty on the
#: spline's knot values, weight decay on the network (chosen once, not tuned
#: on the scored part).
REGULARIZATION = {
    "spline_lugre": 1.0,
    "spline_lugre_asymmetric": 1.0,
    "greybox_lugre": 1e-3,
}


def _curve_increments(lugre: dict, knots) -> tuple[tuple[float, ...], float, str]:
    # The increments and floor of a spline through LuGre's curve, or of a
    # nearly flat curve at Fc where that curve rises.
    if float(lugre["Fs"]) > float(lugre["Fc"]):
        law = LuGre(**{k: float(lugre[k]) for k in LUGRE_NAMES})
        g = np.asarray(law.stribeck(jnp.asarray(knots, dtype=float)))
        # The Gaussian curve is flat to rounding a few Vs out: a drop of
        # MIN_DROP keeps a gradient on those knots' increments.
        drops = np.maximum(g[:-1] - g[1:], MIN_DROP)
        increments = tuple(float(x) for x in inverse_softplus(drops))
        return increments, float(g[-1]), "through the LuGre Stribeck curve"
    flat = float(inverse_softplus(FLAT_DROP))
    return (
        (flat,) * (len(knots) - 1),
        float(lugre["Fc"]),
        f"nearly flat at Fc (Fs < Fc: drops of {FLAT_DROP} N per knot)",
    )


def start_law(
    model: str,
    lugre: dict,
    knots=CARRIAGE_KNOTS,
    width: int = DEFAULT_WIDTH,
    seed: int = 0,
) -> tuple[AbstractFriction, str]:
    """The starting law of `model` from a LuGre carriage fit's values and how
    it was made.

    Args:
        model: one of `LEARNED_MODELS`.
        lugre: `sigma0` (N/m), `sigma1`, `sigma2` (N s/m), `Fc`, `Fs` (N),
            `Vs` (m/s) of the LuGre fit.
        knots: the spline's knot speeds, m/s.
        width: hidden units of the grey-box network.
        seed: its hidden layer's random initialisation.

    Returns:
        `(law, description)`. The grey-box law is the LuGre law exactly; a
        spline goes through its Stribeck curve at the knots where `Fs > Fc`
        and is nearly flat at `Fc` otherwise (a non-increasing curve cannot
        rise towards `Fc`).
    """
    bristles = {k: jnp.asarray(float(lugre[k])) for k in ("sigma0", "sigma1", "sigma2")}
    if model == "greybox_lugre":
        law = GreyBoxLuGre(
            **bristles,
            Fc=jnp.asarray(float(lugre["Fc"])),
            Fs=jnp.asarray(float(lugre["Fs"])),
            Vs=jnp.asarray(float(lugre["Vs"])),
            correction=zero_correction(width=width, seed=seed),
            velocity_scale=VELOCITY_SCALE,
            deflection_scale=max(float(lugre["Fs"]), float(lugre["Fc"]))
            / float(lugre["sigma0"]),
            force_scale=float(lugre["Fc"]),
        )
        return law, "LuGre exactly (zero output layer)"
    increments, floor, how = _curve_increments(lugre, knots)
    knots = tuple(float(k) for k in knots)
    if model == "spline_lugre":
        law = SplineLuGre(
            **bristles,
            Fc=jnp.asarray(floor),
            increments=jnp.asarray(increments),
            knots=knots,
        )
    elif model == "spline_lugre_asymmetric":
        law = AsymmetricSplineLuGre(
            **bristles,
            Fc_pos=jnp.asarray(floor),
            Fc_neg=jnp.asarray(floor),
            increments_pos=jnp.asarray(increments),
            increments_neg=jnp.asarray(increments),
            knots=knots,
        )
    else:
        raise ValueError(f"model: expected one of {LEARNED_MODELS}, got {model!r}")
    return law, how


class CarriageObjective(eqx.Module):
    """Input error of the carriage closed loop as a function of a flexible
    law's coordinates (`identification.learned.EarlyStoppingObjective`).

    The coordinates are `{"law": unconstrained(law, fields), "carriage":
    {name: theta}}`, `theta` as `identification.emps.fit` moves M (log),
    offset (linear) and latency (`dt*sigmoid`).

    Attributes:
        law: the starting law; its fields not in the coordinates stay.
        base: every carriage and rig value (`M`, `offset`, `latency`, `gtau`,
            `kp`, `kv`, `vmax`), SI.
        carriage_fields: the carriage values in the coordinates.
        start: the loop's start (`LoopStart.from_record`).
        vir: the recorded controller output, V.
        ts: sample times from the first row, s.
        split: the first validation time, s (rows from it are not fitted).
        regularization: weight of `roughness`.
        delay, substeps, integrator: the loop's simulation.
    """

    law: AbstractFriction
    base: dict
    carriage_fields: tuple = eqx.field(static=True)
    start: LoopStart
    vir: Float[Array, " n"]
    ts: Float[Array, " n"]
    split: float = eqx.field(static=True)
    regularization: Float[Array, ""]
    delay: int = eqx.field(static=True, default=0)
    substeps: int = eqx.field(static=True, default=8)
    integrator: str = eqx.field(static=True, default="rk4")

    def values(self, u: dict) -> dict:
        """The carriage values at `u`, SI."""
        values = dict(self.base)
        for name in self.carriage_fields:
            values[name] = _from_theta(_kind(name), u["carriage"][name], self.start.dt)
        return values

    def simulate(self, u: dict) -> SampledRecord:
        """The closed loop over the rows at `u`."""
        law = constrained(self.law, u["law"])
        return simulate_law(
            law, self.values(u), self.start, self.delay, self.substeps, self.integrator
        )

    def _squared_fraction(self, voltage, mask) -> Float[Array, ""]:
        # ||vir - voltage||^2/||vir||^2 over the rows of `mask`.
        r = jnp.where(mask, self.vir - voltage, 0.0)
        reference = jnp.sum(jnp.where(mask, jnp.square(self.vir), 0.0))
        return jnp.sum(jnp.square(r)) / reference

    def loss(self, u: dict, t_end) -> Float[Array, ""]:
        """`0.5*(force error %)^2` over the fitted rows up to `t_end` (s from
        the first row) plus the penalty; infinite where the loop diverged."""
        mask = (self.ts <= t_end) & (self.ts < self.split)
        voltage = self.simulate(u).voltage
        value = 0.5 * 1e4 * self._squared_fraction(voltage, mask)
        value = value + self.regularization * roughness(constrained(self.law, u["law"]))
        return jnp.where(jnp.isfinite(value), value, jnp.inf)

    def scores(self, u: dict) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """The force errors (percent) of the fitted and validation rows;
        without validation rows (`split` infinite) the fitted rows' twice,
        so that the fitted error picks the parameters."""
        voltage = self.simulate(u).voltage
        fitted = self.ts < self.split
        out = [
            100.0 * jnp.sqrt(self._squared_fraction(voltage, mask))
            for mask in (fitted, ~fitted)
        ]
        if not np.isfinite(self.split):
            out[1] = out[0]
        return tuple(jnp.where(jnp.isfinite(s), s, jnp.nan) for s in out)


def carriage_objective(
    record: EMPSRecord,
    law: AbstractFriction,
    values: dict,
    fields,
    carriage_fields=("M", "offset", "latency"),
    validation: float = 0.25,
    regularization: float = 0.0,
    delay: int = 0,
    substeps: int = 8,
    integrator: str = "rk4",
) -> tuple[CarriageObjective, dict]:
    """The objective over `record` and its starting coordinates.

    Args:
        record: the rows handed to the fit; its last `validation` fraction
            is not fitted (early stopping only).
        law: the starting law.
        fields: its fitted fields (`LAW_FIELDS`).
        values: M, offset, latency (s) and the rig constants (missing ones
            from `EMPS_CONSTANTS`).
        carriage_fields: the carriage values fitted with the law.
        validation: fraction of the rows at their end kept for early
            stopping (0 <= validation < 1).
        regularization: weight of `roughness`.
        delay, substeps, integrator: the loop's simulation.
    """
    if not 0.0 <= validation < 1.0:
        raise ValueError(f"validation must be in [0, 1), got {validation!r}")
    values = {**EMPS_CONSTANTS, **values}
    ts = record.t - record.t[0]
    split = np.inf
    if validation:
        split = float(ts[int(round((1.0 - validation) * len(record)))])
    objective = CarriageObjective(
        law=law,
        base={k: jnp.asarray(float(v)) for k, v in values.items()},
        carriage_fields=tuple(carriage_fields),
        start=LoopStart.from_record(record, values, delay),
        vir=jnp.asarray(record.vir),
        ts=jnp.asarray(ts),
        split=float(split),
        regularization=jnp.asarray(float(regularization)),
        delay=delay,
        substeps=substeps,
        integrator=integrator,
    )
    u = {
        "law": unconstrained(law, tuple(fields)),
        "carriage": {
            n: jnp.asarray(_to_theta(_kind(n), float(values[n]), record.dt))
            for n in carriage_fields
        },
    }
    return objective, u


@dataclass
class CarriageLearnedFit:
    """Outcome of `fit_learned_carriage`.

    Attributes:
        model: the law's registry name.
        law: the fitted law (the early-stopping choice).
        values: the carriage and rig values of the fit, SI.
        fields: the law's fitted fields; carriage_fields: the carriage's.
        size: the number of fitted scalars.
        start: how the starting law was made.
        start_scores, scores: force errors (percent) of the fitted and
            validation rows at the start and at the end.
        errors: `simulation_errors` over the rows handed to the fit.
        run: the optimizer's record (`EarlyStoppingRun`: iterations,
            history, wall_s of the iterations and compile_s apart).
        options: integrator, substeps, delay, regularization, validation.
    """

    model: str
    law: AbstractFriction
    values: dict
    fields: tuple
    carriage_fields: tuple
    size: int
    start: str
    start_scores: tuple
    scores: tuple
    errors: dict
    run: EarlyStoppingRun
    options: dict = field(default_factory=dict)


def fitted_size(u) -> int:
    """The number of scalars in the coordinates `u`."""
    return int(sum(np.size(leaf) for leaf in jax.tree.leaves(u)))


def fit_learned_carriage(
    record: EMPSRecord,
    model: str,
    lugre_values: dict,
    knots=CARRIAGE_KNOTS,
    width: int = DEFAULT_WIDTH,
    regularization: float | None = None,
    validation: float = 0.25,
    stages=(0.5, 1.0),
    max_iterations: int = 60,
    check_every: int = 5,
    patience: int = 4,
    delay: int = 0,
    substeps: int = 8,
    integrator: str = "rk4",
) -> CarriageLearnedFit:
    """Fit the flexible law `model` to `record` by input error, from the
    LuGre carriage fit `lugre_values` of the same rows.

    Args:
        record: the rows handed to the fit (its last `validation` fraction
            picks the stopping point and is not fitted).
        model: one of `LEARNED_MODELS`.
        lugre_values: the LuGre + latency fit's values (`FitResult.params`:
            LuGre's parameters, M, offset, latency and the rig constants).
        knots: spline knot speeds, m/s.
        width: grey-box hidden units.
        regularization: weight of `roughness` (default `REGULARIZATION`).
        validation: the early-stopping fraction of the rows.
        stages: continuation fractions of the fitted rows.
        max_iterations: L-BFGS steps per stage.
        check_every, patience: early stopping (`minimize_with_early_stopping`).
        delay: controller delay, samples (the LuGre + latency row: 0).
        substeps, integrator: the loop's simulation (LuGre's RK4, 8 steps).

    Returns:
        A `CarriageLearnedFit`.
    """
    if model not in LEARNED_MODELS:
        raise ValueError(f"model: expected one of {LEARNED_MODELS}, got {model!r}")
    if regularization is None:
        regularization = REGULARIZATION[model]
    law, how = start_law(model, lugre_values, knots, width)
    objective, u = carriage_objective(
        record,
        law,
        lugre_values,
        LAW_FIELDS[model],
        CARRIAGE_FIELDS[model],
        validation,
        regularization,
        delay,
        substeps,
        integrator,
    )
    # (the loop's own compiled scores: the start costs no second compile)
    start_scores = tuple(float(s) for s in scores(objective, u))
    fitted_end = float(objective.ts[-1]) if not validation else objective.split
    run = minimize_with_early_stopping(
        objective,
        u,
        fitted_end,
        stages=stages,
        max_iterations=max_iterations,
        check_every=check_every,
        patience=patience,
    )
    values = {k: float(v) for k, v in objective.values(run.u).items()}
    fitted_law = constrained(law, run.u["law"])
    simulated = simulate_law(
        fitted_law, values, objective.start, delay, substeps, integrator
    )
    return CarriageLearnedFit(
        model=model,
        law=fitted_law,
        values=values,
        fields=LAW_FIELDS[model],
        carriage_fields=CARRIAGE_FIELDS[model],
        size=fitted_size(u),
        start=how,
        start_scores=start_scores,
        scores=(run.train, run.held),
        errors=simulation_errors(
            record, simulated.position, simulated.voltage, values["gtau"]
        ),
        run=run,
        options={
            "integrator": integrator,
            "substeps": substeps,
            "delay": delay,
            "regularization": float(regularization),
            "validation": validation,
            "stages": list(stages),
        },
    )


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
        knots = tuple(float(k) for k in shape.get("knots", CARRIAGE_KNOTS))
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


def fit_json(fit: CarriageLearnedFit, holdout: dict | None = None) -> dict:
    """The fit.json of a flexible carriage fit (`frictionjax score` reads
    `model`, `params`, `known`, `structure`, `delay_samples`, `substeps`,
    `integrator`): every law parameter by the registry's names
    (`frictionjax.models.parameter_values`: `increments_1`, `correction_17`,
    ...) with M, offset, latency; and the scores and times."""
    from frictionjax.models import parameter_values

    carriage = ("M", "offset", "latency")
    return {
        "model": fit.model,
        "params": {**parameter_values(fit.law), **{k: fit.values[k] for k in carriage}},
        "known": {k: fit.values[k] for k in ("gtau", "kp", "kv", "vmax")},
        "structure": structure(fit.law),
        "fields": list(fit.fields) + list(fit.carriage_fields),
        "size": fit.size,
        "start": fit.start,
        "delay_samples": fit.options["delay"],
        "substeps": fit.options["substeps"],
        "integrator": fit.options["integrator"],
        "options": fit.options,
        "start_force_percent": {
            "fitted": fit.start_scores[0],
            "validation": fit.start_scores[1],
        },
        "force_percent": {"fitted": fit.scores[0], "validation": fit.scores[1]},
        "errors_percent": fit.errors,
        "iterations": fit.run.iterations,
        "best_iteration": fit.run.best_iteration,
        "message": fit.run.message,
        "wall_s": fit.run.wall_s,
        "compile_s": fit.run.compile_s,
        "checks": fit.run.checks,
        "holdout": holdout,
    }


def holdout_row(record: EMPSRecord, models=LEARNED_MODELS, **options) -> list[dict]:
    """The hold-out rows of the comparison table for the flexible laws.

    Each law is fitted on the first two thirds (`holdout_split`), from the
    LuGre + latency fit of those rows, with early stopping on their last
    quarter; the whole record is simulated with the result and scored on
    the last third (as `identification.emps.compare` scores the parametric
    rows). `options` go to `fit_learned_carriage`.

    Returns:
        One dict per model (label, size, errors, holdout_errors, times,
        the fit.json contents) after the LuGre start's.
    """
    from .compare import fit_variant, variant
    from .fit import holdout_split

    row = holdout_split(record)
    head, tail = slice(0, row), slice(row, None)
    part = record.window(0, row)
    started = time.perf_counter()
    lugre = fit_variant(part, variant(LUGRE_VARIANT))
    lugre_s = time.perf_counter() - started
    rows = []
    for model in models:
        started = time.perf_counter()
        fit = fit_learned_carriage(part, model, lugre.params, **options)
        total = time.perf_counter() - started
        whole = simulate_law(
            fit.law,
            fit.values,
            LoopStart.from_record(record, fit.values, fit.options["delay"]),
            fit.options["delay"],
            fit.options["substeps"],
            fit.options["integrator"],
        )
        gain = fit.values["gtau"]
        held = window_errors(record, whole, gain, tail)
        holdout = {
            "first_row": row,
            "errors_percent_fit_part": window_errors(record, whole, gain, head),
            "errors_percent_held_out": held,
            "errors_percent_whole_record": simulation_errors(
                record, whole.position, whole.voltage, gain
            ),
            "lugre_start_params": lugre.params,
            "lugre_start_wall_s": lugre_s,
        }
        rows.append(
            {
                "label": model,
                "model": model,
                "size": fit.size,
                "fit_errors": holdout["errors_percent_fit_part"],
                "holdout_errors": held,
                "whole_errors": holdout["errors_percent_whole_record"],
                "compile_s": fit.run.compile_s,
                "iterations_s": fit.run.wall_s,
                "total_s": total,
                "lugre_start_s": lugre_s,
                "iterations": fit.run.iterations,
                "best_iteration": fit.run.best_iteration,
                "message": fit.run.message,
                "fit_json": fit_json(fit, holdout),
            }
        )
    return rows


def markdown_rows(rows: list[dict]) -> str:
    """The flexible laws' rows as a Markdown table (errors in percent)."""
    lines = [
        "| model | fitted | position % (rows 0..row) | velocity % | force % | "
        "hold-out position % | hold-out velocity % | hold-out force % | "
        "compile s | iterations s (steps) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in rows:
        e, h = entry["fit_errors"], entry["holdout_errors"]
        lines.append(
            f"| {entry['label']} | {entry['size']} | {e['position']:.4f} | "
            f"{e['velocity']:.3f} | {e['force']:.2f} | {h['position']:.4f} | "
            f"{h['velocity']:.3f} | {h['force']:.2f} | {entry['compile_s']:.0f} | "
            f"{entry['iterations_s']:.0f} ({entry['iterations']}) |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """`python -m identification.emps.learned`: the flexible laws' hold-out
    rows, written as learned.md, learned.json and one fit.json per law."""
    import argparse
    import json
    import sys

    from frictionjax.cli.common import write_text_atomic

    from .data import DATA_ENV, record_and_output
    from .fit import holdout_split

    parser = argparse.ArgumentParser(
        prog="python -m identification.emps.learned",
        description="Fit the flexible friction laws on the first two thirds of "
        "the EMPS record and score them on the last third.",
    )
    parser.add_argument("--data", default=None, help=f"DATA_EMPS.csv (or ${DATA_ENV})")
    parser.add_argument(
        "--out", default="results/emps_learned", help="output directory"
    )
    parser.add_argument(
        "--models", nargs="+", default=list(LEARNED_MODELS), choices=LEARNED_MODELS
    )
    parser.add_argument("--max-iterations", type=int, default=60)
    args = parser.parse_args(argv)
    try:
        record, path, out = record_and_output(args.data, args.out)
    except ValueError as error:
        print(f"identification.emps.learned: error: {error}", file=sys.stderr)
        return 2
    if args.max_iterations < 1:
        print(
            "identification.emps.learned: error: --max-iterations must be >= 1",
            file=sys.stderr,
        )
        return 2
    started = time.perf_counter()
    rows = holdout_row(
        record, models=args.models, max_iterations=args.max_iterations, stages=(1.0,)
    )
    wall = time.perf_counter() - started
    for entry in rows:
        write_text_atomic(
            out / f"fit_{entry['model']}.json",
            json.dumps(entry["fit_json"], indent=2) + "\n",
        )
    text = (
        "# EMPS: flexible friction laws, hold-out\n\n"
        f"Data: {path}. Fitted on rows 0..{holdout_split(record) - 1} "
        "(early stopping on their last quarter), scored on the rest. "
        f"Total wall time {wall:.0f} s.\n\n" + markdown_rows(rows)
    )
    write_text_atomic(out / "learned.md", text)
    write_text_atomic(
        out / "learned.json",
        json.dumps(
            {"rows": [{k: v for k, v in r.items()} for r in rows], "wall_s": wall},
            indent=2,
            default=float,
        ),
    )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
