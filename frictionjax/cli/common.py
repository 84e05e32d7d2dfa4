"""What every command shares: user errors, output folders, atomic writes
(from `frictionjax.atomic`), the persistent compilation cache. Commands of
other packages (the `frictionjax.commands` entry-point group) use it too."""

import os
import sys
from pathlib import Path

from ..atomic import atomic_path, save_figure_atomic, write_text_atomic
from ..compilation_cache import enable_compilation_cache

__all__ = [
    "UserError",
    "atomic_path",
    "configure_runtime",
    "enable_compilation_cache",
    "parse_range",
    "prepare_out_dir",
    "save_figure_atomic",
    "write_text_atomic",
]


class UserError(Exception):
    """A bad input from the user: printed as one line, exit status 2."""


def configure_runtime() -> None:
    """Settings every command wants, applied before any JAX program is built.

    equinox's runtime checks (diffrax's checks of its inputs among them)
    compile to host callbacks by default, and JAX never stores a program with
    host callbacks in its persistent cache. Set to return NaN instead, a check
    that fires makes that run fail (a nonzero result or NaN values), which is
    how every command reports solver failures anyway. equinox reads
    `EQX_ON_ERROR` when it is imported, so this takes effect only before the
    first import of equinox (the console script and `python -m frictionjax`
    import it later); an `EQX_ON_ERROR` already set is kept.
    """
    if "equinox" not in sys.modules:
        os.environ.setdefault("EQX_ON_ERROR", "nan")


def prepare_out_dir(out: str | os.PathLike) -> Path:
    """Create `out` (and parents) or raise `UserError` naming it."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserError(f"--out: cannot create directory {path}: {error.strerror}")
    if not os.access(path, os.W_OK):
        raise UserError(f"--out: directory {path} is not writable")
    return path


def parse_range(text: str, field: str) -> list[float]:
    """Parse `A:B:N` (N points from A to B) or a comma list `a,b,c`."""
    try:
        if ":" in text:
            a, b, n = text.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            if n == 1:
                return [float(a)]
            a, b = float(a), float(b)
            return [a + (b - a) * i / (n - 1) for i in range(n)]
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise UserError(
            f"{field}: expected A:B:N or a comma list of numbers, got {text!r}"
        )
