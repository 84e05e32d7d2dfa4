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
        "whole record with the parameters of a fit.json (any model, the "
        "flexible ones included; the TOML's values for the rest) and write "
        "score.json and score.md (the relative error 100*||y - y_sim||/||y|| "
        "in percent of each recorded signal: x, and v where the CSV has it; a "
        "carriage's position, velocity and force) and score.png. Nothing is "
        "fitted.",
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
    from identification.formats.fit_json import read_fit_json
    from identification.pipeline import solver_from
    from identification.plots import score_figure
    from identification.score import score_experiments, score_json, score_table

    if args.rtol is not None and not 0 < args.rtol < 1:
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    try:
        spec = load_experiments(args.experiments)
        fit = read_fit_json(args.params)
        solver = solver_from(spec, args.rtol)
        out = prepare_out_dir(args.out)
        enable_compilation_cache()
        scores = score_experiments(spec, fit, solver)
    except DataError as error:
        raise UserError(str(error))
    figure = score_figure(scores, title=f"{spec.path.name} with {args.params.name}")
    table = score_table(scores)
    save_figure_atomic(figure, out / "score.png", dpi=110)
    write_text_atomic(out / "score.md", table)
    content = score_json(scores, args.params)
    write_text_atomic(out / "score.json", json.dumps(content, indent=2) + "\n")
    print(table, end="")
    print(f"wrote {out / 'score.json'}, {out / 'score.md'}, {out / 'score.png'}")
    return 0
