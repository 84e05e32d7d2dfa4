"""`frictionjax fit` on a `system = "carriage"` file: the closed-loop fit of the
EMPS carriage (files and figures here only)."""

import argparse
import json

from frictionjax.cli.common import (
    UserError,
    prepare_out_dir,
    save_figure_atomic,
    write_text_atomic,
)


def run_fit(args: argparse.Namespace, params: tuple[str, ...] | None) -> int:
    """Fit `args.experiments` and write `fit.json` and `fit.png` in `args.out`.

    `params` are the names to fit (`None`: the model's); `args` carries
    `experiments` (path), `optimizer`, `max_iterations` and `out`. Returns
    the exit status (0, or 1 if the fit did not converge, in which case
    `fit.unconverged.json` is written).
    """
    from identification.emps.closed_loop import simulate_record
    from identification.emps.experiment import (
        load_carriage_experiment,
        run_carriage_experiment,
    )
    from identification.emps.fit import fittable
    from identification.emps.plots import closed_loop_figure

    if args.optimizer not in (None, "lm"):
        raise UserError(
            f"--optimizer: the carriage fit runs Levenberg-Marquardt only, "
            f"got {args.optimizer!r}"
        )
    if args.strategy is not None or args.window_samples is not None:
        # The closed loop's inverse-model start (IDIM) plays the part that
        # multiple shooting plays for open-loop stick-slip records.
        raise UserError(
            "--strategy/--window-samples: the carriage fit starts from the "
            "inverse-model estimate and has no strategy to choose"
        )
    if args.max_iterations is None:
        args.max_iterations = 40
    if args.max_iterations < 1:
        raise UserError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    experiment = load_carriage_experiment(args.experiments)
    out = prepare_out_dir(args.out)
    if params is not None:
        for name in params:
            if name not in fittable(experiment.model):
                raise UserError(
                    f"--params: {name!r} cannot be fitted for model "
                    f"{experiment.model!r}"
                )
    run = run_carriage_experiment(
        experiment, max_iterations=args.max_iterations, params=params
    )
    content = run.to_json()
    converged = content["converged"]
    name = "fit.json" if converged else "fit.unconverged.json"
    record = experiment.load_record()
    simulated = simulate_record(
        experiment.model, run.fit.params, record, experiment.delay
    )
    figure = closed_loop_figure(
        record,
        simulated,
        run.fit.params["gtau"],
        title=f"{experiment.name}: {experiment.model}, closed-loop simulation",
    )
    save_figure_atomic(figure, out / "fit.png", dpi=110)
    write_text_atomic(out / name, json.dumps(content, indent=2) + "\n")
    for param in run.fit.fitted:
        value, error = run.fit.params[param], run.fit.stderr[param]
        print(f"{param:>8} = {value:.6g} +- {error:.3g}")
    errors = run.fit.errors
    print(
        f"closed-loop errors: position {errors['position']:.4f} %, velocity "
        f"{errors['velocity']:.3f} %, force {errors['force']:.2f} %"
    )
    if run.holdout_errors is not None:
        h = run.holdout_errors
        print(
            f"hold-out (rows {run.holdout_row}..): position {h['position']:.4f} %, "
            f"velocity {h['velocity']:.3f} %, force {h['force']:.2f} %"
        )
    print(
        f"{run.fit.iterations} iterations, {run.fit.wall_s:.1f} s; wrote {out / name}"
    )
    return 0 if converged else 1
