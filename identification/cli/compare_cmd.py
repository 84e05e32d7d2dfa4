"""`frictionjax compare EXPERIMENTS.toml --models ...`: which friction law do
the records support?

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

from .options import add_output_options, parse_stages


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "compare",
        help="fit several friction models to the same experiments and rank them",
        description="Fit each friction model of --models to every [[experiment]] "
        "of EXPERIMENTS.toml (the file's model keys are overridden) on the first "
        "part of each record, simulate the whole record with the fitted values "
        "and score the held-out rest. Writes compare.json and compare.md "
        "(parameters with standard errors, loss, reduced chi-square, AIC, BIC, "
        "hold-out error) and compare.png (residuals side by side). A model "
        "whose fit fails is reported as failed in its row.",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--models",
        default=None,
        help="comma list of friction models "
        "(default lugre,elastoplastic,gms,dahl,coulomb)",
    )
    parser.add_argument(
        "--holdout",
        type=float,
        default=None,
        help="fraction of each record held out of the fit, its last samples, "
        "in (0, 1) (default 1/3)",
    )
    parser.add_argument(
        "--params",
        action="append",
        metavar="MODEL=a,b",
        help="parameters to fit for one model (repeatable; default: each "
        "model's stiffness, damping and Stribeck levels, docs/commands/compare.md)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="solver relative tolerance (default: [solver] rtol, else 1e-8)",
    )
    parser.add_argument(
        "--stages",
        default=None,
        help="record-length continuation, as for fit (default 0.125,0.25,0.5,1)",
    )
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=None,
        help="most iterations per stage (default 50; the carriage's 40 steps)",
    )
    add_output_options(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from identification import DataError, load_experiments
    from identification.compare import (
        DEFAULT_HOLDOUT,
        check_holdout,
        compare_models,
        parse_models,
        parse_params,
    )
    from identification.observables import signal_unit
    from identification.pipeline import solver_from
    from identification.plots import residuals_figure

    if args.max_iterations is not None and args.max_iterations < 1:
        raise UserError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    if args.rtol is not None and not 0 < args.rtol < 1:
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    stages = parse_stages(args.stages)
    try:
        models = parse_models(args.models)
        holdout = check_holdout(
            DEFAULT_HOLDOUT if args.holdout is None else args.holdout
        )
        params = parse_params(args.params)
        spec = load_experiments(args.experiments)
        solver = solver_from(spec, args.rtol)
        out = prepare_out_dir(args.out)
        enable_compilation_cache()

        def report(score):
            detail = f", BIC {score.bic:.6g}" if score.status != "failed" else ""
            print(f"{score.model}: {score.status}{detail}", flush=True)

        comparison = compare_models(
            spec,
            models,
            holdout=holdout,
            params=params,
            solver=solver,
            stages=stages,
            max_iterations=args.max_iterations,
            progress=not args.no_progress,
            on_model=report,
        )
    except DataError as error:
        raise UserError(str(error))
    figure = residuals_figure(
        {s.model: s.curves for s in comparison.scores},
        comparison.split_times,
        title=f"{spec.path.name}: residuals by model",
        unit=signal_unit(spec.experiments[0]),
        labels={
            s.model: s.model
            + (" (failed)" if s.status == "failed" else f", BIC {s.bic:.6g}")
            for s in comparison.scores
        },
    )
    save_figure_atomic(figure, out / "compare.png", dpi=110)
    table = comparison.table()
    write_text_atomic(out / "compare.md", table)
    content = comparison.to_json()
    write_text_atomic(out / "compare.json", json.dumps(content, indent=2) + "\n")
    print(table, end="")
    print(f"best by BIC: {', '.join(content['ranking']['bic']) or '(none)'}")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'}, {out / 'compare.png'}")
    return 0
