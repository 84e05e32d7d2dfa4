"""The `frictionjax` command line: one entry point, one module per command."""

import argparse
import os
import sys

from ._common import UserError

# Each module exposes `add_parser(subparsers)` and `run(args) -> int`.
_COMMAND_MODULES = [
    "frictionjax.cli.simulate_cmd",
    "frictionjax.cli.sweep_cmd",
    "frictionjax.cli.reproduce_cmd",
    "frictionjax.cli.synth_cmd",
    "frictionjax.cli.fit_cmd",
]


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option as one line and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available command."""
    import importlib

    parser = _Parser(
        prog="frictionjax",
        description="Simulate mechanical linkages with friction, sweep them and "
        "identify friction parameters (JAX, float64).",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show full tracebacks on errors"
    )
    subparsers = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, metavar="COMMAND"
    )
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name == name:
                continue
            raise
        module.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = args.debug or bool(os.environ.get("FRICTIONJAX_DEBUG"))
    try:
        status = args.run(args)
    except UserError as error:
        if debug:
            raise
        print(f"frictionjax {args.command}: error: {error}", file=sys.stderr)
        return 2
    except ValueError as error:
        # Configuration errors raised by the library name their field.
        if debug:
            raise
        print(f"frictionjax {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"frictionjax {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())
