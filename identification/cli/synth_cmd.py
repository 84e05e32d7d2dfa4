"""`frictionjax synth EXPERIMENTS.toml`: noisy synthetic records from true
parameters.

Registered in the `frictionjax.commands` entry-point group."""

import argparse
from pathlib import Path

from frictionjax.cli.common import (
    UserError,
    enable_compilation_cache,
    write_text_atomic,
)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth",
        help="write noisy synthetic CSV records for the experiments of a TOML file",
        description="Simulate every [[experiment]] of EXPERIMENTS.toml at the "
        "parameters of its [truth] table (missing ones: [initial], then Table "
        "26.2), sampled every sample_interval s for duration s, add Gaussian "
        "noise of standard deviation noise_sd (m), and write each record to its "
        "`data` path (header t,x).",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="noise seed (default: [synth] seed, or 0)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=1e-10,
        help="solver relative tolerance for the noise-free records (default 1e-10)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from frictionjax import SolverConfig
    from identification import (
        DataError,
        load_experiments,
        record_csv,
        synthesize,
        truth_systems,
    )

    enable_compilation_cache()
    try:
        spec = load_experiments(args.experiments)
        if spec.truth is None:
            raise UserError(f"{args.experiments}: no [truth] table (synth needs one)")
        if not 0 < args.rtol < 1:
            raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
        seed = spec.seed if args.seed is None else args.seed
        if seed < 0:
            raise UserError(f"--seed must be >= 0, got {seed}")
        solver = SolverConfig(
            rtol=args.rtol, atol=args.rtol * 1e-2, max_steps=5_000_000
        )
        records = synthesize(truth_systems(spec), seed=seed, solver=solver)
    except DataError as error:
        raise UserError(str(error))
    for experiment in spec.experiments:
        record = records[experiment.name]
        try:
            experiment.data.parent.mkdir(parents=True, exist_ok=True)
            signals = {c: record.signal(c) for c in experiment.measured}
            write_text_atomic(experiment.data, record_csv(record.t, signals))
        except OSError as error:
            raise UserError(f"{experiment.data}: cannot write: {error.strerror}")
        print(f"wrote {experiment.data} ({record.t.size} samples)")
    return 0
