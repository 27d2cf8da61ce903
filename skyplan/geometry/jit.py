"""numba, set up once for every compiled module of skyplan: ``from skyplan.geometry.jit import nb``.

The TBB threading layer of the installed numba wants a newer TBB than the system's;
workqueue is numba's own, always present, and enough for the few cores used here. (It may not
be entered from two Python threads at once: Dask workers run one task thread each.)

Compiled kernels (``cache=True``) are kept by :class:`KernelCacheLocator` in one cache per
user (``$SKYPLAN_NUMBA_CACHE``, else ``$XDG_CACHE_HOME/skyplan/numba``, else
``~/.cache/skyplan/numba``), filed under each module's package path and a digest of its
source and of the skyplan modules it imports — not, as numba's own locator does, in a
``__pycache__`` beside the source, which a fresh checkout or install starts without (every
kernel compiled again: 110–230 CPU s on a district block). So a second checkout of the same
code, a reinstall, or the workers of a cluster sharing a home directory find the kernels
compiled. ``NUMBA_CACHE_DIR`` or ``NUMBA_CACHE_LOCATOR_CLASSES``, when set, take precedence.
"""

from __future__ import annotations

import ast
import hashlib
import os
from functools import cache
from pathlib import Path

import numba as nb
from numba.core import caching

nb.config.THREADING_LAYER = "workqueue"

__all__ = ["KernelCacheLocator", "cache_root", "default_threads", "nb", "source_digest"]

PACKAGE = Path(__file__).resolve().parents[1]   # .../skyplan


def cache_root() -> Path:
    """The per-user folder of compiled kernels (see the module's docstring)."""
    if os.environ.get("SKYPLAN_NUMBA_CACHE"):
        return Path(os.environ["SKYPLAN_NUMBA_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "skyplan" / "numba"


@cache
def _skyplan_imports(path: Path) -> tuple[Path, ...]:
    """Source files of the skyplan modules ``path`` imports (any import statement in it)."""
    names = []
    for node in ast.walk(ast.parse(path.read_bytes())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    out = set()
    for m in names:
        if m.split(".")[0] != PACKAGE.name:
            continue
        rel = PACKAGE.parent.joinpath(*m.split("."))
        for f in (rel.with_suffix(".py"), rel / "__init__.py"):
            if f.is_file():
                out.add(f.resolve())
    return tuple(sorted(out))


@cache
def source_digest(path: Path) -> str:
    """SHA-256 (20 hex digits) of a module's source, of every skyplan module it imports (a
    kernel freezes the constants and compiled callees it takes from them), and recursively
    of the imports of those that hold kernels themselves (compiled callees of callees)."""
    seen: set[Path] = set()
    todo = [Path(path).resolve()]
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for q in _skyplan_imports(p):
            if q == p or q in seen:
                continue
            if b"skyplan.geometry.jit import" in q.read_bytes():
                todo.append(q)
            else:
                seen.add(q)
    h = hashlib.sha256()
    for p in sorted(seen):
        h.update(str(p.relative_to(PACKAGE.parent)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:20]


class KernelCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba cache locator for skyplan's own modules: ``cache_root()/<package path of the
    module>/<module>-<source_digest>/`` (numba's index inside still checks the source)."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        f = Path(py_file).resolve()
        rel = f.relative_to(PACKAGE.parent)
        self._cache_path = str(cache_root() / rel.parent / f"{f.stem}-{source_digest(f)}")

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if not Path(py_file).resolve().is_relative_to(PACKAGE):
            return None
        return super().from_function(py_func, py_file)   # None when it cannot write there


if getattr(nb.config, "CACHE_LOCATOR_CLASSES", None) == "":  # NUMBA_CACHE_LOCATOR_CLASSES
    # unset (numba < 0.68 has no such setting: there its own __pycache__ locator stays)
    nb.config.CACHE_LOCATOR_CLASSES = (
        "UserProvidedCacheLocator,skyplan.geometry.jit.KernelCacheLocator,"
        "InTreeCacheLocator,UserWideCacheLocator,IPythonCacheLocator,ZipCacheLocator")


def default_threads() -> int:
    """Worker threads of skyplan's parallel kernels and Open3D's ray casts: OMP_NUM_THREADS
    when set (as Open3D's own kernels; a Dask worker's share of the cores), else the CPUs."""
    try:
        n = int(os.environ.get("OMP_NUM_THREADS", "0"))
    except ValueError:
        n = 0
    return max(1, n or (os.cpu_count() or 1))

