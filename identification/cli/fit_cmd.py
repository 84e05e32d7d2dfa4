"""`frictionjax fit EXPERIMENTS.toml`: identify the parameters of any system.

Registered in the `frictionjax.commands` entry-point group."""

import argparse
import json
import sys
from pathlib import Path

from frictionjax.cli.common import (
    UserError,
    enable_compilation_cache,
    prepare_out_dir,
    save_figure_atomic,
    write_text_atomic,
)

from .options import add_output_options, parse_names, parse_stages

#: The fit's progress file in the output folder (`identification.checkpoint`).
PROGRESS_NAME = "fit.progress.npz"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fit",
        help="fit parameters to the experiments of a TOML file",
        description="Fit parameters (friction, mechanism, input, initial state; "
        "shared or per experiment) jointly to every [[experiment]] of "
        "EXPERIMENTS.toml (the chapter's systems, the EMPS carriage, or a "
        "system = 'module:Class' of your own) by gradient through the solver "
        "(Levenberg-Marquardt "
        "on forward-mode Jacobians, or optax L-BFGS / Adam on reverse-mode "
        "gradients), starting "
        "from [initial] (default: Table 26.2), with a continuation in record "
        "length. Writes fit.json (values, standard errors, correlations, "
        "identifiability) and fit.png (data against the fitted model). A fit "
        "that does not converge writes fit.unconverged.json instead and exits "
        "with status 1, leaving an earlier fit.json in place.",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--params",
        default=None,
        help="comma list of parameters to fit, any float of the experiments' "
        "systems by name (friction, mechanism, input, initial state; default: "
        "[fit] params, else sigma0,sigma1,Fs,Vs); the others stay at their "
        "[initial] or known values",
    )
    parser.add_argument(
        "--per-experiment",
        default=None,
        help="comma list of parameters fitted once per experiment (a per-record "
        "offset or initial angle), reported as name[experiment] (default: [fit] "
        "per_experiment)",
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
        help="record-length continuation: comma list of fractions of the "
        "longest record, ending in 1 (default 0.125,0.25,0.5,1; '1' fits "
        "the full records at once)",
    )
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=None,
        help="most iterations per stage (default 50 for lm, 200 for lbfgs and "
        "adam; the carriage's 40 steps)",
    )
    parser.add_argument(
        "--optimizer",
        default=None,
        help="lm (Levenberg-Marquardt, default), gauss-newton (optimistix), "
        "lbfgs or adam (optax); "
        "default: [fit] optimizer, else lm",
    )
    parser.add_argument(
        "--strategy",
        default=None,
        help="continuation (the record-length stages), multiple-shooting "
        "(windows with fitted start states, then the full records), or auto: "
        "the continuation, switching to multiple shooting where its residuals "
        "decorrelate (stick-slip records without releases); "
        "default: [fit] strategy, else auto",
    )
    parser.add_argument(
        "--window-samples",
        type=int,
        default=None,
        help="samples per multiple-shooting window (default: [fit] "
        "window_samples, else 200)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted fit from its progress file "
        f"(OUT/{PROGRESS_NAME}, written after every accepted iterate): the "
        "same command with --resume ends where an uninterrupted fit ends",
    )
    add_output_options(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from identification import STRATEGIES, DataError, FitFailed, load_experiments
    from identification.checkpoint import ResumeRefused, stopping_at_next_iterate
    from identification.fitters import OPTIMIZER_NAMES
    from identification.pipeline import fit_experiments, solver_from
    from identification.plots import report_figure

    stages = parse_stages(args.stages)
    if args.optimizer is not None and args.optimizer not in OPTIMIZER_NAMES:
        raise UserError(
            f"--optimizer must be one of {','.join(OPTIMIZER_NAMES)}, "
            f"got {args.optimizer!r}"
        )
    if args.strategy is not None and args.strategy not in STRATEGIES:
        raise UserError(
            f"--strategy must be one of {','.join(STRATEGIES)}, got {args.strategy!r}"
        )
    if args.window_samples is not None and args.window_samples < 2:
        raise UserError(f"--window-samples must be >= 2, got {args.window_samples}")
    if args.max_iterations is not None and args.max_iterations < 1:
        raise UserError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    if args.rtol is not None and not 0 < args.rtol < 1:
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    out = None
    try:
        spec = load_experiments(args.experiments)
        solver = solver_from(spec, args.rtol)
        out = prepare_out_dir(args.out)
        enable_compilation_cache()
        # Ctrl-C stops the fit once its next accepted iterate is kept (a
        # second Ctrl-C stops it at once).
        with stopping_at_next_iterate():
            report = fit_experiments(
                spec,
                params=parse_names(args.params),
                per_experiment=parse_names(args.per_experiment),
                solver=solver,
                stages=stages,
                progress=not args.no_progress,
                max_iterations=args.max_iterations,
                optimizer=args.optimizer,
                strategy=args.strategy,
                window_samples=args.window_samples,
                checkpoint=out / PROGRESS_NAME,
                resume=args.resume,
            )
    except KeyboardInterrupt:
        if out is None:
            raise
        print(
            f"\nfrictionjax fit: interrupted; the progress is in "
            f"{out / PROGRESS_NAME}: the same command with --resume "
            "continues from its last accepted iterate",
            file=sys.stderr,
        )
        return 130
    except ResumeRefused as error:
        raise UserError(str(error))
    except DataError as error:
        raise UserError(str(error))
    except FitFailed as error:
        raise UserError(f"{args.experiments}: {error}")
    except ValueError as error:  # a strategy the file's kind cannot run
        raise UserError(str(error).splitlines()[0])
    content = report.to_json()
    converged = content["converged"]
    name = "fit.json" if converged else "fit.unconverged.json"
    figure = report_figure(
        report,
        title=f"{spec.path.name}: data against fitted model"
        + ("" if converged else " (NOT CONVERGED)"),
    )
    figure_name = "fit.png" if converged else "fit.unconverged.png"
    save_figure_atomic(figure, out / figure_name, dpi=110)
    write_text_atomic(out / name, json.dumps(content, indent=2) + "\n")
    r = report.result
    for param in r.names:
        value, error = content["params"][param], content["stderr"][param]
        print(f"{param:>7} = {value:.6g} +- {error:.3g}")
    errors = content.get("errors_percent")
    if errors:
        print(
            f"closed-loop errors: position {errors['position']:.4f} %, velocity "
            f"{errors['velocity']:.3f} %, force {errors['force']:.2f} %"
        )
    held = (content.get("holdout") or {}).get("errors_percent_held_out")
    if held:
        print(
            f"hold-out (rows {content['holdout']['first_row']}..): position "
            f"{held['position']:.4f} %, velocity {held['velocity']:.3f} %, "
            f"force {held['force']:.2f} %"
        )
    print(
        f"{report.optimizer}: loss {r.loss:.6g}, {r.iterations} iterations, "
        f"{r.wall_s:.1f} s "
        f"(+ {r.compile_s:.1f} s compile), converged: {converged}"
    )
    print(f"strategy: {r.strategy} ({r.strategy_reason})")
    print(f"wrote {out / name} and {out / figure_name}")
    if not converged:
        print(
            f"frictionjax fit: not converged ({r.message}); fit.json left unchanged",
            file=sys.stderr,
        )
        return 1
    return 0
