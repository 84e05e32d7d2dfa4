"""Test configuration: float64 and strict dtype promotion, headless plotting,
reproducible property tests, the command line's compilation settings,
compiled programs released after each file."""

import os
import tempfile
import uuid
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")


def _session_cache() -> Path:
    """The run's persistent compilation cache: `$FRICTIONJAX_CACHE_DIR`
    where set, else a folder of this run's own, shared by its xdist workers
    (and the command lines and notebook kernels they start, which inherit
    the environment)."""
    global _OWN_CACHE
    if "FRICTIONJAX_CACHE_DIR" not in os.environ:
        run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or uuid.uuid4().hex
        folder = Path(tempfile.gettempdir()) / f"frictionjax-tests-{run}"
        os.environ["FRICTIONJAX_CACHE_DIR"] = str(folder)
        _OWN_CACHE = folder
    return Path(os.environ["FRICTIONJAX_CACHE_DIR"])


#: The cache folder this process made (removed when its session ends).
_OWN_CACHE: Path | None = None


# As the command line runs (`frictionjax.cli.common.configure_runtime`):
# equinox's runtime checks return NaN rather than calling back into Python,
# so that a program can be kept in JAX's persistent compilation cache, and
# the cache on. The suite compiles many programs more than once (each file
# releases its programs; workers and subprocesses compile the same ones): on
# eight of its heaviest files this took 580 s against 695 s. Set before JAX
# and equinox are imported, which read them then.
if os.environ.get("FRICTIONJAX_CACHE_DIR") != "off":
    _cache = _session_cache()
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_cache))
    # (frictionjax.compilation_cache.MIN_COMPILE_TIME_S, for the kernels
    # and subprocesses, which read it at JAX's import)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

from frictionjax.compilation_cache import enable_compilation_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
# (where a plugin imported JAX before the environment was set; "off" keeps
# it off)
enable_compilation_cache()

from hypothesis import settings  # noqa: E402

# The property tests draw the same examples on every run ("ci", the default),
# so a result depends on the code alone; `--hypothesis-profile explore` draws
# new ones each run to search further.
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")


@pytest.fixture(autouse=True, scope="module")
def release_compiled_programs():
    """Release every compiled program after each test file
    (`frictionjax.clear_caches`): a single process running the whole suite
    kept them all and crashed inside XLA's compiler once their memory
    mappings reached Linux's limit per process (`vm.max_map_count`)."""
    yield
    import frictionjax

    frictionjax.clear_caches()


def pytest_sessionfinish(session, exitstatus):
    """Remove the run's own cache folder (in the process that made it: the
    controller of an xdist run, after its workers)."""
    if _OWN_CACHE is not None:
        import shutil

        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
