"""JAX's persistent compilation cache, where the command line keeps it.

Kept apart from `frictionjax.programs` so that the command line can import it
before equinox (which reads `EQX_ON_ERROR` when it is imported)."""

import os
from pathlib import Path

#: Programs that compile in at least this long are kept (JAX's default is
#: 1 s). Every one is: a command's warm start still compiled some thirty
#: small programs (eager array operations, short solves) at 10-300 ms each,
#: and loading them measured faster than compiling them (five test files run
#: twice against a warm cache: 54.3 s at 0 against 58.2 s at 0.5, the cold
#: run no slower).
MIN_COMPILE_TIME_S = 0.0


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache.

    The folder is `$FRICTIONJAX_CACHE_DIR`, else `$XDG_CACHE_HOME/frictionjax/jax`,
    else `~/.cache/frictionjax/jax`; `FRICTIONJAX_CACHE_DIR=off` disables it.
    JAX decides at a process's first compilation whether it uses a cache, so
    this must run before anything is compiled (importing `frictionjax`
    compiles nothing; the commands call this before they build a program).

    Returns:
        The cache folder, or `None` where the cache is off or the folder
        cannot be created.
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
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
