"""`python -m identification.emps EXPERIMENTS.toml --out DIR`: fit a carriage.

The same run as `frictionjax fit` on a `system = "carriage"` file: writes
`fit.json` (SPEC section 8 keys, the closed-loop errors, the hold-out) and
`fit.png` (measured against simulated closed loop).
"""

import argparse
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m identification.emps",
        description="Fit the EMPS carriage model of a system = 'carriage' "
        "EXPERIMENTS.toml to its closed-loop record.",
    )
    parser.add_argument("experiments", type=Path, help="the EXPERIMENTS.toml file")
    parser.add_argument(
        "--params", default=None, help="comma list of parameters to fit"
    )
    parser.add_argument(
        "--max-iterations", type=int, default=40, help="Levenberg-Marquardt limit"
    )
    parser.add_argument("--out", default="results", help="output directory")
    return parser


def main(argv=None) -> int:
    from .cli import CarriageFitError, run_fit

    args = build_parser().parse_args(argv)
    try:
        return run_fit(args)
    except (CarriageFitError, ValueError) as error:
        print(f"python -m identification.emps: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
