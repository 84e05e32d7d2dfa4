"""The flexible friction laws on the EMPS carriage: a spline Stribeck curve
(`spline_lugre`, `spline_lugre_asymmetric`) and LuGre plus a network
correction (`greybox_lugre`), fitted by the general learned fit
(`identification.fit_learned`) through the closed loop; what is the
benchmark's own here is where each law starts and what it fits.

The objective is the input error of the carriage's problem (the simulated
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

Interrupted (Ctrl-C, exit 130, or a kill), the same command with `--resume`
continues from the progress kept in the output folder (`holdout_row`).
"""

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from frictionjax import AbstractFriction, LuGre
from frictionjax.atomic import write_text_atomic
from frictionjax.friction import AsymmetricSplineLuGre, GreyBoxLuGre, SplineLuGre
from frictionjax.friction.greybox import DEFAULT_WIDTH, zero_correction
from frictionjax.friction.spline import inverse_softplus

from ..checkpoint import (
    ResumeRefused,
    check_owner,
    fingerprint,
    interrupt_at_once,
    unreadable,
)
from ..learned import LEARNED_MODELS as LEARNED_MODELS
from ..learned import LearnedFit, fit_learned, learned_objective, structure
from ..learned import template_law as _template_law
from ..problems.closed_loop import closed_loop_problem
from .closed_loop import EMPS_CONSTANTS
from .data import EMPSRecord
from .fit import carriage_experiment, closed_loop_errors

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


@dataclass
class CarriageLearnedFit:
    """A flexible law's fit to the carriage (`fit_learned_carriage`).

    Attributes:
        model: the law's registry name.
        fit: the general learned fit (`identification.LearnedFit`): the law,
            the fitted values, the scores (force errors, percent, of the
            fitted and validation rows), the iterations and times.
        values: every carriage and rig value at the result, SI.
        start: how the starting law was made.
        errors: the closed-loop errors (percent) over the rows handed to the
            fit.
        options: integrator, substeps, delay, regularization, validation,
            stages.
    """

    model: str
    fit: LearnedFit
    values: dict
    start: str
    errors: dict
    options: dict = field(default_factory=dict)

    @property
    def law(self) -> AbstractFriction:
        """The fitted law."""
        return self.fit.law

    @property
    def loop(self):
        """The fitted closed loop."""
        return next(iter(self.fit.systems.values()))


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
    checkpoint: str | Path | None = None,
    resume: bool = False,
) -> CarriageLearnedFit:
    """Fit the flexible law `model` to `record` by input error, from the
    LuGre carriage fit `lugre_values` of the same rows.

    Args:
        record: the rows handed to the fit (its last `validation` fraction
            picks the stopping point and is not fitted).
        model: one of `LEARNED_MODELS`.
        lugre_values: the LuGre + latency fit's values (LuGre's parameters,
            M, offset, latency; the rig constants from `EMPS_CONSTANTS` where
            missing).
        knots: spline knot speeds, m/s.
        width: grey-box hidden units.
        regularization: weight of `roughness` (default `REGULARIZATION`).
        validation: the early-stopping fraction of the rows.
        stages: continuation fractions of the fitted rows.
        max_iterations: L-BFGS steps per stage.
        check_every, patience: early stopping (`minimize_with_early_stopping`).
        delay: controller delay, samples (the LuGre + latency row: 0).
        substeps, integrator: the loop's simulation (LuGre's RK4, 8 steps).
        checkpoint, resume: the fit's progress file and whether to continue
            from it (`identification.fit_learned`).

    Returns:
        A `CarriageLearnedFit`.
    """
    if model not in LEARNED_MODELS:
        raise ValueError(f"model: expected one of {LEARNED_MODELS}, got {model!r}")
    if not 0.0 <= validation < 1.0:
        raise ValueError(f"validation must be in [0, 1), got {validation!r}")
    if regularization is None:
        regularization = REGULARIZATION[model]
    law, how = start_law(model, lugre_values, knots, width)
    problem = carriage_problem(
        record,
        law,
        lugre_values,
        LAW_FIELDS[model],
        CARRIAGE_FIELDS[model],
        delay,
        substeps,
        integrator,
        validation,
    )
    fit = fit_learned(
        problem,
        stages=stages,
        max_iterations=max_iterations,
        regularization=regularization,
        holdout=validation,
        check_every=check_every,
        patience=patience,
        checkpoint=checkpoint,
        resume=resume,
    )
    loop = next(iter(fit.systems.values()))
    from .kind import carriage_values

    return CarriageLearnedFit(
        model=model,
        fit=fit,
        values=carriage_values(loop),
        start=how,
        errors=closed_loop_errors(record, loop),
        options={
            "integrator": integrator,
            "substeps": substeps,
            "delay": delay,
            "regularization": float(regularization),
            "validation": validation,
            "stages": list(stages),
        },
    )


def carriage_problem(
    record: EMPSRecord,
    law: AbstractFriction,
    values: dict,
    fields,
    carriage_fields=("M", "offset", "latency"),
    delay: int = 0,
    substeps: int = 8,
    integrator: str = "rk4",
    validation: float = 0.0,
):
    """The closed-loop problem of `record` with the law `law` at the carriage
    `values` (`EMPS_CONSTANTS` completing them), fitting the law's `fields`
    and the carriage's `carriage_fields` (what `fit_learned_carriage`
    fits); its residuals are scaled by the record's norm over the rows
    before the last `validation` fraction (which the fit holds out)."""
    experiment = carriage_experiment(
        record,
        None,
        {**EMPS_CONSTANTS, **values},
        delay,
        substeps,
        law=law,
        integrator=integrator,
    )
    return closed_loop_problem(
        [experiment],
        tuple(fields) + tuple(carriage_fields),
        norm_fraction=1.0 - validation,
    )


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
):
    """The learned fit's objective over `record` (`identification.learned.
    LearnedObjective` of `carriage_problem`, its last `validation` fraction
    held out) and its starting coordinates."""
    if not 0.0 <= validation < 1.0:
        raise ValueError(f"validation must be in [0, 1), got {validation!r}")
    problem = carriage_problem(
        record,
        law,
        values,
        fields,
        carriage_fields,
        delay,
        substeps,
        integrator,
        validation,
    )
    objective, _ = learned_objective(problem, validation, regularization)
    return objective, jnp.asarray(problem.start())


def template_law(model: str, shape: dict) -> AbstractFriction:
    """A law of `model` with the structure `shape` (`structure`'s dict) and
    placeholder parameters; a spline without knots takes `CARRIAGE_KNOTS`."""
    return _template_law(model, {"knots": CARRIAGE_KNOTS, **shape})


def fit_json(fit: CarriageLearnedFit, holdout: dict | None = None) -> dict:
    """The fit.json of a flexible carriage fit (`frictionjax score` reads
    `model`, `params`, `known`, `structure`, `delay_samples`, `substeps`,
    `integrator`): every law parameter by the registry's names
    (`frictionjax.models.parameter_values`: `increments_1`, `correction_17`,
    ...) with M, offset, latency; and the scores and times."""
    from frictionjax.models import parameter_values

    carriage = ("M", "offset", "latency")
    run = fit.fit
    return {
        "model": fit.model,
        "params": {**parameter_values(fit.law), **{k: fit.values[k] for k in carriage}},
        "known": {k: fit.values[k] for k in ("gtau", "kp", "kv", "vmax")},
        "structure": structure(fit.law),
        "fields": list(LAW_FIELDS[fit.model]) + list(CARRIAGE_FIELDS[fit.model]),
        "size": run.size,
        "start": fit.start,
        "delay_samples": fit.options["delay"],
        "substeps": fit.options["substeps"],
        "integrator": fit.options["integrator"],
        "options": fit.options,
        "start_force_percent": {
            "fitted": run.start_scores[0],
            "validation": run.start_scores[1],
        },
        "force_percent": {"fitted": run.train_rms, "validation": run.holdout_rms},
        "errors_percent": fit.errors,
        "iterations": run.iterations,
        "best_iteration": run.best_iteration,
        "message": run.message,
        "wall_s": run.wall_s,
        "compile_s": run.compile_s,
        "checks": run.checks,
        "holdout": holdout,
    }


def holdout_row(
    record: EMPSRecord,
    models=LEARNED_MODELS,
    progress: str | Path | None = None,
    resume: bool = False,
    **options,
) -> list[dict]:
    """The hold-out rows of the comparison table for the flexible laws.

    Each law is fitted on the first two thirds (`holdout_split`), from the
    LuGre + latency fit of those rows, with early stopping on their last
    quarter; the whole record is simulated with the result and scored on
    the last third (as `identification.emps.compare` scores the parametric
    rows). `options` go to `fit_learned_carriage`.

    With `progress` (a folder), the run keeps what it has done there: the
    LuGre start and every finished row in `LEARNED_PROGRESS`, and the running
    law's fit in its own progress file (`identification.checkpoint`, after
    every accepted step). With `resume`, a run continues from them: the start
    and the finished rows are not fitted again, the running fit goes on from
    its last kept step, and the rows are those of an uninterrupted run (times
    aside). The files are removed when the rows are complete; files of
    another record or other options are refused (`ResumeRefused`).

    Returns:
        One dict per model (label, size, errors, holdout_errors, times,
        the fit.json contents) after the LuGre start's.
    """
    from .compare import fit_variant, variant
    from .fit import holdout_split

    row = holdout_split(record)
    head, tail = slice(0, row), slice(row, None)
    part = record.window(0, row)
    kept = _RowProgress(progress, record, options, resume)
    if kept.lugre is None:
        started = time.perf_counter()
        # a fit that keeps no progress: Ctrl-C stops it at once
        with interrupt_at_once():
            lugre = fit_variant(part, variant(LUGRE_VARIANT))
        kept.keep_lugre(lugre.params, time.perf_counter() - started)
    lugre_params, lugre_s = kept.lugre["params"], kept.lugre["wall_s"]
    rows = []
    for model in models:
        if model in kept.rows:
            rows.append(kept.rows[model])
            continue
        started = time.perf_counter()
        fit = fit_learned_carriage(
            part,
            model,
            lugre_params,
            checkpoint=kept.fit_file(model),
            resume=resume,
            **options,
        )
        total = time.perf_counter() - started
        held = closed_loop_errors(record, fit.loop, tail)
        holdout = {
            "first_row": row,
            "errors_percent_fit_part": closed_loop_errors(record, fit.loop, head),
            "errors_percent_held_out": held,
            "errors_percent_whole_record": closed_loop_errors(record, fit.loop),
            "lugre_start_params": lugre_params,
            "lugre_start_wall_s": lugre_s,
        }
        entry = {
            "label": model,
            "model": model,
            "size": fit.fit.size,
            "fit_errors": holdout["errors_percent_fit_part"],
            "holdout_errors": held,
            "whole_errors": holdout["errors_percent_whole_record"],
            "compile_s": fit.fit.compile_s,
            "iterations_s": fit.fit.wall_s,
            "total_s": total,
            "lugre_start_s": lugre_s,
            "iterations": fit.fit.iterations,
            "best_iteration": fit.fit.best_iteration,
            "message": fit.fit.message,
            "fit_json": fit_json(fit, holdout),
        }
        rows.append(kept.keep_row(model, entry))
    kept.discard()
    return rows


#: The hold-out run's own progress file (`holdout_row`): the LuGre start and
#: the finished rows.
LEARNED_PROGRESS = "learned.progress.json"

#: Its format, checked on reading.
ROWS_FORMAT = "frictionjax learned rows 1"


class _RowProgress:
    """What a `holdout_row` run has finished, kept in a folder (nothing kept
    where the folder is `None`)."""

    def __init__(self, folder, record: EMPSRecord, options: dict, resume: bool):
        self.folder = None if folder is None else Path(folder)
        self.key = _run_key(record, options)
        self.lugre: dict | None = None
        self.rows: dict = {}
        path = self._path()
        if resume and path is not None and path.exists():
            try:
                meta = json.loads(path.read_text())
            except (OSError, ValueError) as error:
                raise unreadable(path, "progress file", error) from None
            check_owner(
                path,
                meta,
                ROWS_FORMAT,
                self.key,
                "a run on another record or with other options",
            )
            self.lugre, self.rows = meta["lugre"], meta["rows"]

    def _path(self) -> Path | None:
        return None if self.folder is None else self.folder / LEARNED_PROGRESS

    def fit_file(self, model: str) -> Path | None:
        """The progress file of `model`'s fit."""
        if self.folder is None:
            return None
        return self.folder / f"learned_{model}.progress.npz"

    def keep_lugre(self, params: dict, wall_s: float) -> None:
        self.lugre = {"params": {k: float(v) for k, v in params.items()}}
        self.lugre["wall_s"] = float(wall_s)
        self._write()

    def keep_row(self, model: str, entry: dict) -> dict:
        """Keep `entry` (as JSON gives it back, so that a resumed run's rows
        are the same objects) and return it."""
        entry = json.loads(json.dumps(entry, default=float))
        self.rows[model] = entry
        self._write()
        return entry

    def _write(self) -> None:
        path = self._path()
        if path is None:
            return
        meta = {"format": ROWS_FORMAT, "key": self.key, "lugre": self.lugre}
        meta["rows"] = self.rows
        write_text_atomic(path, json.dumps(meta, default=float) + "\n")

    def discard(self) -> None:
        path = self._path()
        if path is not None:
            path.unlink(missing_ok=True)


def _run_key(record: EMPSRecord, options: dict) -> str:
    """A digest of the record's samples and the fits' options
    (`identification.checkpoint.fingerprint`)."""
    samples = {
        name: getattr(record, name)
        for name in ("t", "qm", "qg", "vir", "pulses")
        if getattr(record, name) is not None
    }
    return fingerprint(
        samples, None, dt=record.dt, pulses_unit=record.pulses_unit, options=options
    )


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
    import sys

    from ..checkpoint import stopping_at_next_iterate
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
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its progress files in OUT "
        f"({LEARNED_PROGRESS} and the running fit's, written after every "
        "accepted step): it ends where an uninterrupted run ends",
    )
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
    try:
        # Ctrl-C stops the running fit once its next accepted step is kept
        # (a second Ctrl-C stops it at once).
        with stopping_at_next_iterate():
            rows = holdout_row(
                record,
                models=args.models,
                progress=out,
                resume=args.resume,
                max_iterations=args.max_iterations,
                stages=(1.0,),
            )
    except KeyboardInterrupt:
        print(
            "\nidentification.emps.learned: interrupted; the progress is in "
            f"{out}: the same command with --resume continues from the last "
            "kept step",
            file=sys.stderr,
        )
        return 130
    except ResumeRefused as error:
        print(f"identification.emps.learned: error: {error}", file=sys.stderr)
        return 2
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
