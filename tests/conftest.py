"""Test configuration: float64 and strict dtype promotion, headless plotting,
reproducible property tests, compiled programs released after each file."""

import gc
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
    """Drop every compiled program after each test file.

    Each XLA CPU executable holds memory mappings (about 400 for one
    `simulate`), and Linux allows a process 65,530 (`vm.max_map_count`): a
    single process running the whole suite kept every program it compiled
    and crashed inside XLA's compiler once the mappings ran out. JAX's caches
    and the programs this project keeps per process are released here."""
    yield
    from frictionjax.sweep import _compiled
    from identification.fit import _PROGRAMS

    _compiled.cache_clear()
    _PROGRAMS.clear()
    jax.clear_caches()
    gc.collect()
