"""XLA CPU settings this package applies when it is imported.

XLA's CPU backend (jaxlib 0.5.3 and later) generates code for its fusions by
default with its MLIR "fusion emitters". On this package's programs, which
are thousands of small scalar operations inside a solver's while loop, those
take about twice as long to compile as XLA's older elemental emitters, and
the code they make runs slower, not faster (`benchmarks/compile_time.py`,
benchmarks/README.md, "Compilation"). `--xla_cpu_use_fusion_emitters=false`
selects the older emitters.

XLA reads `XLA_FLAGS` once, when JAX creates its first backend, and it ends
the process on a flag it does not know. So the flag is added only

- where the installed jaxlib is one of the releases known to have it
  (`FLAG_RELEASES`);
- where `XLA_FLAGS` does not set it already (a user's own choice is kept);
- where no JAX backend exists yet (importing `frictionjax` before computing
  anything with JAX; otherwise nothing changes);
- and not where `FRICTIONJAX_XLA_FLAGS=off`.

The flag changes how XLA generates code, not what it computes: results
agree with the default emitters to rounding.
"""

import importlib.metadata
import os

FUSION_EMITTERS_FLAG = "--xla_cpu_use_fusion_emitters=false"

#: jaxlib releases (major, minor) that know `FUSION_EMITTERS_FLAG`: it is in
#: the libraries of 0.5.3, 0.6.2, 0.8.0 and 0.10.2 (and not in 0.4.38).
FLAG_RELEASES = ((0, 5), (0, 11))

#: Set to "off" to leave `XLA_FLAGS` as it is.
OPT_OUT_ENV = "FRICTIONJAX_XLA_FLAGS"


def _release(version: str) -> tuple[int, int, int]:
    parts = []
    for piece in version.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts + [0] * (3 - len(parts)))  # type: ignore[return-value]


def jaxlib_knows_flag(version: str) -> bool:
    """Whether jaxlib `version` (e.g. "0.10.2") has `FUSION_EMITTERS_FLAG`:
    from 0.5.3 up to (not including) the first minor release not yet
    checked, `FLAG_RELEASES[1]`."""
    release = _release(version)
    return (0, 5, 3) <= release and release[:2] < FLAG_RELEASES[1]


def _backends_exist() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:
        return False
    check = getattr(xla_bridge, "backends_are_initialized", None)
    if check is not None:
        return bool(check())
    return bool(getattr(xla_bridge, "_backends", {}))


def cpu_flags_to_add(environ: dict, jaxlib_version: str) -> str:
    """The flags `apply_cpu_flags` would add to `environ["XLA_FLAGS"]` for
    `jaxlib_version` ("" for none), backends aside."""
    if environ.get(OPT_OUT_ENV, "").strip().lower() == "off":
        return ""
    if "xla_cpu_use_fusion_emitters" in environ.get("XLA_FLAGS", ""):
        return ""
    if not jaxlib_knows_flag(jaxlib_version):
        return ""
    return FUSION_EMITTERS_FLAG


def apply_cpu_flags() -> str:
    """Add `FUSION_EMITTERS_FLAG` to `XLA_FLAGS` where that is safe (see the
    module's docstring). Returns the flags added ("" for none)."""
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return ""
    added = cpu_flags_to_add(os.environ, version)
    if not added or _backends_exist():
        return ""
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {added}".strip()
    return added
