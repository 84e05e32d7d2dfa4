"""Options the identification commands share, parsed with one message each."""

import argparse

from frictionjax.cli.common import UserError


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """`--out DIR` (default `results/`) and `--no-progress`."""
    parser.add_argument(
        "--out", default="results", help="output directory (default results/)"
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="hide the progress bar"
    )


def parse_stages(text: str | None) -> tuple[float, ...] | None:
    """`--stages`: a comma list of fractions increasing in (0, 1] and ending
    in 1, or `None` where not given."""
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


def parse_names(text: str | None) -> tuple[str, ...] | None:
    """A comma list of names (`--params`, `--families`), or `None`."""
    if text is None:
        return None
    return tuple(part.strip() for part in text.split(",") if part.strip())
