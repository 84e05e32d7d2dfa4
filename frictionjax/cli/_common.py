"""What every command shares: user errors, output folders, atomic writes, the
persistent compilation cache."""

import contextlib
import os
import tempfile
from pathlib import Path


class UserError(Exception):
    """A bad input from the user: printed as one line, exit status 2."""


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache.

    The folder is `$FRICTIONJAX_CACHE_DIR`, else `$XDG_CACHE_HOME/frictionjax/jax`,
    else `~/.cache/frictionjax/jax`; `FRICTIONJAX_CACHE_DIR=off` disables it.
    """
    import jax

    setting = os.environ.get("FRICTIONJAX_CACHE_DIR")
    if setting == "off":
        return None
    if setting:
        path = Path(setting)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
        path = base / "frictionjax" / "jax"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if "EQX_ON_ERROR" not in os.environ:
        # equinox's runtime checks compile to host callbacks by default, and
        # JAX never stores a program with host callbacks in its persistent
        # cache. As NaN instead, a check that fires makes that run fail (a
        # nonzero result or NaN values), which is how every command reports
        # solver failures anyway. Set EQX_ON_ERROR to choose.
        try:
            from equinox import _errors
        except ImportError:
            _errors = None
        if _errors is not None and hasattr(_errors, "EQX_ON_ERROR"):
            _errors.EQX_ON_ERROR = "nan"
    # Importing the package already compiles small conversions, and JAX decides
    # at its first compilation whether a cache is in use; reset that decision
    # (a JAX-internal call, skipped if missing) so later programs are stored.
    try:
        from jax._src import compilation_cache
    except ImportError:
        return path
    reset = getattr(compilation_cache, "reset_cache", None)
    if reset is not None:
        reset()
    return path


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


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike):
    """Yield a temporary path beside `target`; rename it onto `target` on success.

    An interrupted or failed write leaves the old file (or none), never half of
    a new one.
    """
    target = Path(target)
    fd, tmp = tempfile.mkstemp(
        dir=target.parent, prefix=f".{target.name}.", suffix=target.suffix
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text_atomic(target: str | os.PathLike, text: str) -> None:
    """Write `text` to `target` atomically."""
    with atomic_path(target) as tmp:
        Path(tmp).write_text(text)


def save_figure_atomic(figure, target: str | os.PathLike, **kwargs) -> None:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(target) as tmp:
        figure.savefig(tmp, format="png", **kwargs)
    plt.close(figure)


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
