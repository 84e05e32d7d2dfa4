"""The documentation site builds without a warning and documents the whole API.

`mkdocs build --strict` fails on any warning: a broken link or anchor, an API
entry (`::: path`) that names no object, a docstring griffe cannot parse. The
public API is computed here from the imported packages, not read from the
pages, so a new public function or class without an API entry fails too.
"""

import importlib
import inspect
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("frictionjax", "identification")
#: Public modules that are not packages but whose names are API (the release
#: profiles live in a module of their own).
EXTRA_NAMESPACES = ("frictionjax.forcing",)
#: Subpackages that are not Python API: the command line has its own pages.
NOT_API = {"cli"}
_HEADING_ID = re.compile(r'<h[1-6] id="([^"]+)" class="doc doc-heading')


def _namespaces():
    """The packages, their public subpackages, and `EXTRA_NAMESPACES`."""
    modules = []
    for name in PACKAGES:
        package = importlib.import_module(name)
        modules.append(package)
        for info in pkgutil.iter_modules(package.__path__, f"{name}."):
            last = info.name.rsplit(".", 1)[-1]
            if info.ispkg and not last.startswith("_") and last not in NOT_API:
                modules.append(importlib.import_module(info.name))
    modules += [importlib.import_module(name) for name in EXTRA_NAMESPACES]
    return modules


def public_api() -> dict[str, object]:
    """`{public path: object}` for every public function and class.

    Public: a name of a namespace's `dir()` (and `__all__`, for lazily
    loaded packages) that does not start with an underscore and is a function
    or class defined in `frictionjax` or `identification` (a jitted function
    counts by what it wraps). A package's names count wherever they are
    defined (its `__init__` re-exports them on purpose); a plain module's only
    where it defines them itself (its other names are its imports). An object
    public under several paths is listed once, under its shortest.
    """
    paths: dict[int, str] = {}
    objects: dict[int, object] = {}
    for module in _namespaces():
        is_package = hasattr(module, "__path__")
        names = set(dir(module)) | set(getattr(module, "__all__", ()))
        for name in sorted(names):
            if name.startswith("_"):
                continue
            obj = inspect.unwrap(getattr(module, name))
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            home = getattr(obj, "__module__", "") or ""
            if home.split(".")[0] not in PACKAGES:
                continue
            if not is_package and home != module.__name__:
                continue
            path = f"{module.__name__}.{name}"
            if id(obj) not in paths or len(path) < len(paths[id(obj)]):
                paths[id(obj)] = path
            objects[id(obj)] = obj
    return {paths[key]: objects[key] for key in sorted(paths, key=paths.get)}


def _resolve(path: str):
    """The object an API entry's identifier names (`None` if none): its
    longest importable prefix, then attributes."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for part in parts[i:]:
                obj = getattr(obj, part)
        except AttributeError:
            return None
        return inspect.unwrap(obj)
    return None


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built by `mkdocs build --strict` into a temporary folder."""
    site_dir = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site_dir),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    return site_dir


def test_site_builds_strict(site):
    for page in ("index.html", "api/friction/index.html", "metrics/index.html"):
        assert (site / page).is_file(), page
    # The notebooks are rendered from their stored outputs.
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        assert (site / "notebooks" / notebook.stem / "index.html").is_file()


def test_every_public_function_and_class_is_documented(site):
    identifiers = set()
    for page in (site / "api").rglob("*.html"):
        identifiers |= set(_HEADING_ID.findall(page.read_text(encoding="utf-8")))
    # An entry documents an object under whichever path it names: a module
    # that re-exports it, or the one that defines it.
    documented = {id(_resolve(path)) for path in identifiers}
    api = public_api()
    assert len(api) > 50  # the collection itself works
    missing = [path for path, obj in api.items() if id(obj) not in documented]
    assert not missing, f"public API without an entry in docs/api/: {missing}"
