"""The layers point one way: the simulator (`frictionjax`) imports nothing of
the identification package built on it, and the command line finds the
identification commands through entry points; library modules never import
the command line, nor a private name of another module, nor a private module
of the other package."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_simulator_package_imports_nothing_of_identification():
    offenders = {
        str(path.relative_to(ROOT)): sorted(
            n for n in _imported_modules(path) if n.split(".")[0] == "identification"
        )
        for path in sorted((ROOT / "frictionjax").rglob("*.py"))
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def _imports(path: Path):
    """`(module, names)` of every import of `path`, relative ones resolved."""
    relative = path.relative_to(ROOT).with_suffix("")
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                parts = list(relative.parts)
                if relative.name == "__init__":
                    parts = parts[:-1] + ["__init__"]
                base = parts[: len(parts) - node.level]
                module = ".".join(base + ([module] if module else []))
            yield module, tuple(alias.name for alias in node.names)


def _library_modules():
    for package in ("frictionjax", "identification"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).parts
            if "cli" in parts or path.name == "__main__.py" or "examples" in parts:
                continue
            yield package, path


def test_library_modules_never_import_the_command_line():
    offenders = {
        str(path.relative_to(ROOT)): module
        for _, path in _library_modules()
        for module, _ in _imports(path)
        if ".cli" in f".{module}"
        and module.split(".")[0] in ("frictionjax", "identification")
    }
    assert offenders == {}


#: The one module whose job is to patch a dependency's private function
#: (diffrax's `loop`), guarded by an exact match of its source.
PATCHES_A_DEPENDENCY = {("frictionjax/diffrax_fixes.py", "diffrax")}


def test_no_module_imports_a_private_name_of_another():
    offenders = []
    for package, path in _library_modules():
        for module, names in _imports(path):
            if (str(path.relative_to(ROOT)), module) in PATCHES_A_DEPENDENCY:
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                offenders.append((str(path.relative_to(ROOT)), module, private))
            other = module.split(".")[0] in ("frictionjax", "identification")
            if other and module.split(".")[0] != package:
                if any(part.startswith("_") for part in module.split(".")[1:]):
                    offenders.append((str(path.relative_to(ROOT)), module, "module"))
    assert offenders == []


def test_every_command_module_is_short():
    commands = [
        *(ROOT / "frictionjax/cli").glob("*_cmd.py"),
        *(ROOT / "identification/cli").glob("*_cmd.py"),
    ]
    assert len(commands) == 8
    lengths = {p.name: len(p.read_text().splitlines()) for p in commands}
    assert max(lengths.values()) < 250, lengths


def test_python_m_frictionjax_lists_every_command_sets_checks_to_nan_and_is_light():
    # equinox's runtime checks must return NaN under the command line (host
    # callbacks would keep programs out of the persistent cache); equinox reads
    # EQX_ON_ERROR at its import, which the command line must precede.
    code = (
        "import os, runpy, sys\n"
        "os.environ.pop('EQX_ON_ERROR', None)\n"
        "sys.argv = ['frictionjax', '--help']\n"
        "try:\n"
        "    runpy.run_module('frictionjax', run_name='__main__')\n"
        "except SystemExit as exit:\n"
        "    assert exit.code == 0, exit.code\n"
        "from identification.formats.toml import INITIAL_VALUES\n"
        "print('built at start:', bool(INITIAL_VALUES._defaults),"
        " 'scipy' in sys.modules)\n"
        "import equinox as eqx, jax, jax.numpy as jnp\n"
        "checked = jax.jit(lambda x: eqx.error_if(x, x > 0, 'fired'))(jnp.ones(()))\n"
        "print('check returns', float(checked))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    commands = ("simulate", "sweep", "reproduce", "synth", "fit", "compare", "score")
    commands += ("design",)
    for command in commands:
        assert f"    {command}" in done.stdout
    assert "check returns nan" in done.stdout
    # Building every law's defaults (JAX builds the grey-box law's network)
    # and importing SciPy took seconds of each command's start; neither is
    # needed to parse a command line.
    assert "built at start: False False" in done.stdout
