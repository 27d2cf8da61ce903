"""Compiled kernels survive a fresh checkout: numba's cache keyed by source content, per user."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from skyplan.geometry import jit

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, sys
from skyplan.geometry import jit, sampling
sampling._hash(1, 2, 3, 1023)                       # a compiled kernel of skyplan
d = sampling._hash
print(json.dumps({"file": sampling.__file__, "hits": sum(d.stats.cache_hits.values()),
                  "misses": sum(d.stats.cache_misses.values()),
                  "path": d._cache._cache_path}))
"""


def _probe(checkout: Path, cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout), SKYPLAN_NUMBA_CACHE=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_CACHE_LOCATOR_CLASSES", None)
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=checkout, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_second_checkout_finds_the_kernels_compiled(tmp_path):
    for name in ("a", "b"):  # two checkouts of the same sources, without any __pycache__
        shutil.copytree(ROOT / "skyplan", tmp_path / name / "skyplan",
                        ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first = _probe(tmp_path / "a", cache)
    assert first["file"].startswith(str(tmp_path / "a"))
    assert (first["hits"], first["misses"]) == (0, 1)
    # filed by package path and content, not under the checkout
    geo = tmp_path / "a" / "skyplan" / "geometry"   # sampling imports only jit of skyplan
    assert Path(first["path"]).parent == cache / "skyplan" / "geometry"
    assert Path(first["path"]).name == \
        f"sampling-{_digest([geo / 'jit.py', geo / 'sampling.py'], tmp_path / 'a')}"
    assert list(Path(first["path"]).glob("sampling._hash-*.nbi"))
    assert not list((tmp_path / "a").rglob("*.nbi"))            # nothing beside the source
    second = _probe(tmp_path / "b", cache)
    assert second["file"].startswith(str(tmp_path / "b"))
    assert (second["hits"], second["misses"]) == (1, 0)
    assert second["path"] == first["path"]
    # an edited source (here: jit.py, which the kernel's module imports) is another
    # cache: the kernel compiles again
    dep = tmp_path / "b" / "skyplan" / "geometry" / "jit.py"
    dep.write_text(dep.read_text() + "\n# edited\n")
    third = _probe(tmp_path / "b", cache)
    assert (third["hits"], third["misses"]) == (0, 1)
    assert third["path"] != first["path"]


def _digest(files: list[Path], root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(files):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:20]


def test_source_digest_covers_the_module_and_its_skyplan_imports():
    pkg = ROOT / "skyplan"
    f = pkg / "geometry" / "occupancy.py"
    # occupancy imports formats.voxels (constants), edt and jit (kernel modules, whose own
    # skyplan imports are only jit): the digest is over exactly these four files
    parts = [f, pkg / "formats" / "voxels.py", pkg / "geometry" / "edt.py",
             pkg / "geometry" / "jit.py"]
    assert jit.source_digest(f) == _digest(parts, ROOT)
