"""`frictionjax fit EXPERIMENTS.toml`: identify friction parameters.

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


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fit",
        help="fit friction parameters to the experiments of a TOML file",
        description="Fit friction parameters jointly to every [[experiment]] of "
        "EXPERIMENTS.toml by gradient through the solver (Levenberg-Marquardt "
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
        help="comma list of parameters to fit (default: [fit] params, else "
        "sigma0,sigma1,Fs,Vs); the others stay at their [initial] values",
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
        help="most iterations per stage (default 50 for lm, 200 for lbfgs and adam)",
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
        "--out", default="results", help="output directory (default results/)"
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="hide the progress bar"
    )
    parser.set_defaults(run=run)


def _stages(text):
    if text is None:
        return None
    try:
        stages = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise UserError(f"--stages: expected a comma list of numbers, got {text!r}")
    if (
        not stages
        or any(not 0 < s <= 1 for s in stages)
        or list(stages) != sorted(stages)
        or stages[-1] != 1.0
    ):
        raise UserError(
            f"--stages: fractions must increase in (0, 1] and end in 1, got {text!r}"
        )
    return stages


def _params(text):
    if text is None:
        return None
    return tuple(part.strip() for part in text.split(",") if part.strip())


def run(args: argparse.Namespace) -> int:
    from identification.emps import is_carriage_file

    if is_carriage_file(args.experiments):  # system = "carriage": closed-loop fit
        from .carriage_fit import run_fit

        return run_fit(args, _params(args.params))
    from identification import DataError, load_experiments
    from identification.experiments import OPTIMIZER_NAMES, STRATEGIES
    from identification.fit import DEFAULT_STAGES, FitFailed
    from identification.pipeline import fit_experiments, solver_from
    from identification.plots import fit_figure

    stages = _stages(args.stages) or DEFAULT_STAGES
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
    try:
        spec = load_experiments(args.experiments)
        solver = solver_from(spec, args.rtol)
        out = prepare_out_dir(args.out)
        enable_compilation_cache()
        optimizer = args.optimizer or spec.optimizer
        max_iterations = args.max_iterations or (
            50 if optimizer in ("lm", "gauss-newton") else 200
        )
        report = fit_experiments(
            spec,
            params=_params(args.params),
            solver=solver,
            stages=stages,
            progress=not args.no_progress,
            max_iterations=max_iterations,
            optimizer=optimizer,
            strategy=args.strategy,
            window_samples=args.window_samples,
        )
    except DataError as error:
        raise UserError(str(error))
    except FitFailed as error:
        raise UserError(f"{args.experiments}: {error}")
    content = report.to_json()
    converged = content["converged"]
    name = "fit.json" if converged else "fit.unconverged.json"
    figure = fit_figure(
        report.curves,
        params=content["params"],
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
