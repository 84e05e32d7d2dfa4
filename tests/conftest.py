"""Test configuration: float64 and strict dtype promotion, headless plotting,
reproducible property tests, compiled programs released after each file."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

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
