"""`frictionjax score EXPERIMENTS.toml --params fit.json`: how well do a fit's
parameters reproduce these records? No fitting.

Registered in the `frictionjax.commands` entry-point group."""

import argparse
import json
from pathlib import Path

from frictionjax.cli.common import (
    UserError,
    enable_compilation_cache,
    prepare_out_dir,
    save_figure_atomic,
    write_text_atomic,
)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "score",
        help="simulate experiments with a fit's parameters and report the errors",
        description="Simulate every [[experiment]] of EXPERIMENTS.toml over its "
        "whole record with the friction parameters of a fit.json (any model, "
        "the flexible ones included; the TOML's [initial] values for the rest) "
        "and write score.json and score.md (the relative error "
        "100*||y - y_sim||/||y|| in percent of each recorded signal: x, and v "
        "where the CSV has it) and score.png. Nothing is fitted.",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--params",
        type=Path,
        required=True,
        help="a fit.json whose 'params' table holds the friction parameters",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="solver relative tolerance (default: [solver] rtol, else 1e-8)",
    )
    parser.add_argument(
        "--out", default="results", help="output directory (default results/)"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from identification import DataError, load_experiments
    from identification.pipeline import solver_from
    from identification.score import (
        check_scorable,
        read_fit_params,
        score_experiments,
        score_figure,
        score_json,
        score_table,
    )

    if args.rtol is not None and not 0 < args.rtol < 1:
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    from identification.emps import is_carriage_file

    if is_carriage_file(args.experiments):
        return run_carriage(args)
    try:
        spec = load_experiments(args.experiments)
        params = read_fit_params(args.params)
        check_scorable(spec, params, args.params)
        solver = solver_from(spec, args.rtol)
        out = prepare_out_dir(args.out)
        enable_compilation_cache()
        scores = score_experiments(spec, params, solver)
    except DataError as error:
        raise UserError(str(error))
    figure = score_figure(scores, title=f"{spec.path.name} with {args.params.name}")
    return _write_outputs(
        out, figure, score_table(scores), score_json(scores, args.params)
    )


def _write_outputs(out, figure, table: str, content: dict) -> int:
    """Write score.png, score.md and score.json into `out`; print the table."""
    save_figure_atomic(figure, out / "score.png", dpi=110)
    write_text_atomic(out / "score.md", table)
    write_text_atomic(out / "score.json", json.dumps(content, indent=2) + "\n")
    print(table, end="")
    print(f"wrote {out / 'score.json'}, {out / 'score.md'}, {out / 'score.png'}")
    return 0


def run_carriage(args: argparse.Namespace) -> int:
    """`score` on a `system = "carriage"` file: the closed loop of its record
    with the fit.json's parameters (`identification.emps.score`)."""
    from identification.emps.data import EMPSDataError
    from identification.emps.experiment import load_carriage_experiment
    from identification.emps.plots import closed_loop_figure
    from identification.emps.score import (
        carriage_score_json,
        carriage_score_table,
        score_carriage,
    )

    try:
        experiment = load_carriage_experiment(args.experiments)
        out = prepare_out_dir(args.out)
        score = score_carriage(experiment, args.params)
    except EMPSDataError as error:
        raise UserError(str(error))
    figure = closed_loop_figure(
        score.record,
        score.simulated,
        score.gain,
        title=f"{experiment.name} ({score.model}) with {args.params.name}: force "
        f"error {score.errors['force']:.3g} %",
    )
    table = carriage_score_table(score)
    return _write_outputs(out, figure, table, carriage_score_json(score, args.params))
