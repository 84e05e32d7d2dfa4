"""`frictionjax design EXPERIMENTS.toml --n 4 --criterion D`: choose the
experiments that pin the friction parameters down best.

Registered in the `frictionjax.commands` entry-point group."""

import argparse
import json
import math
from pathlib import Path

from frictionjax.cli.common import (
    UserError,
    enable_compilation_cache,
    prepare_out_dir,
    write_text_atomic,
)

from .options import add_output_options, parse_names

#: The TOML of the chosen experiments, written beside design.json.
DESIGN_TOML = "DESIGN.toml"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "design",
        help="choose N experiments that minimise a criterion of the predicted "
        "covariance (optimal experiment design)",
        description="Choose N experiments from the families of EXPERIMENTS.toml "
        "(its [[design.family]] tables, else one per system: linkage release "
        "time 0.05-2 s, drag speed 0.002-0.2 m/s, everything else as the "
        "file's first experiment of that system) that minimise a criterion of "
        "the Gauss-Newton covariance of log(params), linearised at [initial] "
        "or at an earlier fit (--prior): D (-log det of the information), "
        "A (trace of the relative covariance) or max-rse (the largest "
        "relative standard error of --targets). A grid search, then the "
        "gradient of the criterion with respect to the settings (projected "
        "Adam from several starts). Writes design.json (chosen settings, "
        "predicted standard errors against those of the file's own "
        f"experiments) and {DESIGN_TOML} (the chosen experiments, data in "
        "data/, for synth and fit).",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--n", type=int, default=4, help="number of experiments to choose (>= 1)"
    )
    parser.add_argument("--criterion", default="D", help="D (default), A or max-rse")
    parser.add_argument(
        "--families",
        default=None,
        help="comma list of the families to choose from (default all)",
    )
    parser.add_argument(
        "--params",
        default=None,
        help="comma list of the parameters the design is for (default: "
        "[fit] params, else sigma0,sigma1,Fs,Vs)",
    )
    parser.add_argument(
        "--targets",
        default=None,
        help="max-rse only: comma list of parameters whose largest relative "
        "standard error is minimised (default all of --params)",
    )
    parser.add_argument(
        "--prior",
        type=Path,
        default=None,
        help="fit.json of an earlier fit: linearise at its parameters",
    )
    parser.add_argument(
        "--add-prior-information",
        action="store_true",
        help="with --prior: add the fit's information (inverse covariance) to "
        "that of the designed and of the file's experiments",
    )
    parser.add_argument(
        "--starts", type=int, default=4, help="grid designs refined by gradient (4)"
    )
    parser.add_argument(
        "--iterations", type=int, default=40, help="gradient steps per start (40)"
    )
    parser.add_argument(
        "--grid-points",
        type=int,
        default=9,
        help="grid settings per family for the first search (9)",
    )
    parser.add_argument(
        "--setting-derivative",
        default="central",
        help="how each experiment's information is differentiated in its "
        "setting: central (a central difference of forward-mode Jacobians, "
        "default) or forward (one more forward-mode tangent; misses the "
        "jumps of the Jacobian at LuGre's |v| kink, see docs/design.md)",
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=None,
        help="total record length, s: also choose how long each chosen "
        "experiment runs, within its family's duration bounds (default: each "
        "keeps its template's length)",
    )
    add_output_options(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tqdm.auto import tqdm

    from identification import DataError, experiments_toml, load_experiments
    from identification.design import (
        CRITERIA,
        design_families,
        plan_design,
        read_prior,
    )
    from identification.design.families import select_families
    from identification.design.plan import check_budget

    if args.n < 1:
        raise UserError(f"--n must be >= 1, got {args.n}")
    if args.criterion not in CRITERIA:
        raise UserError(
            f"--criterion must be one of {', '.join(CRITERIA)}, got {args.criterion!r}"
        )
    for name in ("starts", "iterations"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.grid_points < 2:
        raise UserError(f"--grid-points must be >= 2, got {args.grid_points}")
    if args.setting_derivative not in ("central", "forward"):
        raise UserError(
            "--setting-derivative must be central or forward, got "
            f"{args.setting_derivative!r}"
        )
    if args.budget is not None and not (math.isfinite(args.budget) and args.budget > 0):
        raise UserError(f"--budget must be > 0 s, got {args.budget}")
    if args.add_prior_information and args.prior is None:
        raise UserError("--add-prior-information needs --prior FIT.json")
    try:
        spec = load_experiments(args.experiments)
        prior = None if args.prior is None else read_prior(args.prior)
        families = parse_names(args.families)
        # Every family and bound is checked before anything is written.
        check_budget(
            select_families(design_families(spec), families), args.n, args.budget
        )
        out = prepare_out_dir(args.out)
        enable_compilation_cache()
        bar = tqdm(
            total=None,
            desc="design",
            unit="step",
            disable=args.no_progress,
            leave=False,
        )
        try:
            report = plan_design(
                spec,
                args.n,
                args.criterion,
                families=families,
                params=parse_names(args.params),
                prior=prior,
                add_prior_information=args.add_prior_information,
                targets=parse_names(args.targets),
                grid_points=args.grid_points,
                starts=args.starts,
                iterations=args.iterations,
                derivative=args.setting_derivative,
                progress=bar.update,
                budget=args.budget,
            )
        finally:
            bar.close()
    except DataError as error:
        raise UserError(str(error))
    content = report.to_json()
    title = (
        f"Experiments chosen by `frictionjax design {args.experiments.name} "
        f"--n {args.n} --criterion {args.criterion}`\n"
        f"(families {', '.join(f.name for f in report.families)}; "
        f"linearised at {report.point_source}). "
        "Data: `frictionjax synth` this file."
    )
    toml_text = experiments_toml(spec, report.experiments(), title)
    write_text_atomic(out / DESIGN_TOML, toml_text)
    write_text_atomic(out / "design.json", json.dumps(content, indent=2) + "\n")
    for entry in content["design"]:
        family = report.families[
            [f.name for f in report.families].index(entry["family"])
        ]
        print(
            f"{entry['name']:>14}: {family.setting} = {entry[family.setting]:.6g} "
            f"{family.unit}, {entry['duration']:.6g} s long"
        )
    own = content["own_experiments"]
    print(
        f"criterion {args.criterion}: {content['predicted']['criterion_value']:.6g} "
        f"(the file's {len(own['experiments'])} experiments: "
        f"{own['criterion_value']:.6g})"
    )
    predicted = content["predicted"]["relative_stderr"]
    for name in report.names:
        print(
            f"{name:>7}: relative stderr {predicted[name]:.3g}"
            f" (file's own {own['relative_stderr'][name]:.3g})"
        )
    budget = content["budget"]
    if budget is not None:
        print(
            f"budget {budget['budget_s']:g} s: criterion "
            f"{content['predicted']['criterion_value']:.6g} with these lengths, "
            f"{budget['equal_split']['criterion_value']:.6g} split equally"
        )
    print(f"wrote {out / 'design.json'} and {out / DESIGN_TOML}")
    return 0
