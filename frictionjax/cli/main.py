"""The `frictionjax` command line: one entry point, one module per command.

The simulator's own commands are listed here. Other installed packages add
theirs through the `frictionjax.commands` entry-point group (the
`identification` package adds `synth` and `fit`): each entry names a module
with `add_parser(subparsers)` and `run(args) -> int`, so this package imports
none of them by name.
"""

import argparse
import importlib
import os
import sys
from importlib.metadata import entry_points

from .common import UserError, configure_runtime

COMMAND_GROUP = "frictionjax.commands"

_CORE_COMMANDS = {
    "simulate": "frictionjax.cli.simulate_cmd",
    "sweep": "frictionjax.cli.sweep_cmd",
    "reproduce": "frictionjax.cli.reproduce_cmd",
}


def command_modules() -> dict[str, str]:
    """Every command's name and module: the core ones, then the entry points."""
    modules = dict(_CORE_COMMANDS)
    for entry in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        modules.setdefault(entry.name, entry.value)
    return modules


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option as one line and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available command."""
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
    for module_name in command_modules().values():
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    configure_runtime()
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
