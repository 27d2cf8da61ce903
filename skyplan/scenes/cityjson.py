"""CityJSON city models (``.json``) as a triangle mesh, with the file's CRS.

Structure is checked first, at the level of the CityJSON schema (type, version 1.0 / 1.1 / 2.0,
``transform``, ``vertices`` as integer or number triplets, ``CityObjects`` with geometries whose
``boundaries`` nest as their type says and index existing vertices), so a bad file gives one
clear error. cjio then applies the transform and triangulates every surface (mapbox-earcut);
of each city object the geometry with the highest LoD is kept. The CRS comes from
``metadata.referenceSystem`` (e.g. EPSG:7415, RD New + NAP heights): ``init`` georeferences
the model with it unless ``--crs`` says otherwise.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np

from skyplan.errors import InputError

VERSIONS = ("1.0", "1.1", "2.0")
DEPTH = {"MultiPoint": 1, "MultiLineString": 2, "MultiSurface": 3, "CompositeSurface": 3,
         "Solid": 4, "MultiSolid": 5, "CompositeSolid": 5, "GeometryInstance": 1}
SURFACES = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3,
            "CompositeSolid": 3}  # list levels above one surface


def _fail(what: str, path: Path) -> InputError:
    return InputError(f"invalid CityJSON: {what}", str(path),
                      "check the file against the CityJSON schema (cjio FILE validate)")


def _depth_ok(b, depth: int) -> bool:
    if depth == 0:
        return isinstance(b, int) and not isinstance(b, bool)
    return isinstance(b, list) and all(_depth_ok(x, depth - 1) for x in b)


def _flat(b) -> list[int]:
    return [b] if isinstance(b, int) else [i for x in b for i in _flat(x)]


def check_structure(data: object, path: Path) -> None:
    """Schema-level checks (see module docstring); InputError on the first problem."""
    if not isinstance(data, dict) or data.get("type") != "CityJSON":
        raise _fail("top-level 'type' is not 'CityJSON'", path)
    if str(data.get("version")) not in VERSIONS:
        raise _fail(f"version {data.get('version')!r} is not one of {VERSIONS}", path)
    t = data.get("transform")
    if t is not None and not (isinstance(t, dict) and all(
            isinstance(t.get(k), list) and len(t[k]) == 3
            and all(isinstance(x, int | float) for x in t[k]) for k in ("scale", "translate"))):
        raise _fail("'transform' needs 'scale' and 'translate' of 3 numbers", path)
    v = data.get("vertices")
    if not isinstance(v, list) or not v or not all(
            isinstance(p, list) and len(p) == 3 and all(isinstance(x, int | float) for x in p)
            for p in v):
        raise _fail("'vertices' must be a non-empty list of [x, y, z]", path)
    objs = data.get("CityObjects")
    if not isinstance(objs, dict) or not objs:
        raise _fail("'CityObjects' must be a non-empty object", path)
    n = len(v)
    for oid, obj in objs.items():
        if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
            raise _fail(f"city object {oid!r} has no 'type'", path)
        for k, g in enumerate(obj.get("geometry", [])):
            gt = g.get("type") if isinstance(g, dict) else None
            if gt not in DEPTH:
                raise _fail(f"{oid} geometry {k}: unknown type {gt!r}", path)
            if gt == "GeometryInstance":
                continue
            if "lod" not in g or not _depth_ok(g.get("boundaries"), DEPTH[gt]):
                raise _fail(f"{oid} geometry {k}: {gt} boundaries must nest {DEPTH[gt]} "
                            "levels of vertex indices (and a 'lod')", path)
            idx = _flat(g["boundaries"])
            if idx and (min(idx) < 0 or max(idx) >= n):
                raise _fail(f"{oid} geometry {k}: vertex index outside 0..{n - 1}", path)


def _surfaces(boundaries, levels: int) -> list:
    out = [boundaries]
    for _ in range(levels):
        out = [s for group in out for s in group]
    return out


def read_cityjson(path: str | Path) -> tuple[np.ndarray, np.ndarray, str | None]:
    """Vertices (N, 3, real coordinates), triangles (M, 3) and 'EPSG:XXXX' (or None)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _fail(f"not readable JSON ({err})", path) from err
    check_structure(data, path)
    cityjson = _cjio()

    with contextlib.redirect_stdout(io.StringIO()) as out, open(path) as fh:
        cm = cityjson.CityJSON(file=fh)
        epsg = cm.get_epsg()
        cm.decompress()
        n_before = sum(len(_surfaces(g["boundaries"], SURFACES[g["type"]]))
                       for o in cm.j["CityObjects"].values() for g in o.get("geometry", [])
                       if g.get("type") in SURFACES)
        cm.triangulate(True)  # mapbox-earcut
    tris = []
    for obj in cm.j["CityObjects"].values():
        geoms = [g for g in obj.get("geometry", []) if g.get("type") in SURFACES]
        if not geoms:
            continue
        top = max(float(g["lod"]) for g in geoms)
        for g in geoms:
            if float(g["lod"]) == top:
                tris += [s[0] for s in _surfaces(g["boundaries"], SURFACES[g["type"]])]
    if "problem" in out.getvalue().lower() or (n_before and not tris):
        raise _fail(f"cjio could not triangulate its surfaces ({out.getvalue().strip()[:80]})",
                    path)
    if not tris:
        raise _fail("no surface geometry (MultiSurface, Solid, ...) in any city object", path)
    v = np.asarray(cm.j["vertices"], float)
    return v, np.asarray(tris, np.int64).reshape(-1, 3), (f"EPSG:{epsg}" if epsg else None)


def _cjio():
    """cjio's ``cityjson`` module, imported without its side effect: on import cjio replaces
    the stdlib JSON encoder's float formatting process-wide (``json.encoder.float``, no C
    encoder), which would round every JSON file skyplan writes later in the same process."""
    import json.encoder as enc

    saved = dict(vars(enc))
    try:
        from cjio import cityjson
    finally:
        for name in set(vars(enc)) - set(saved):
            delattr(enc, name)           # cjio adds a module-level ``float`` shadowing the type
        for name, value in saved.items():
            setattr(enc, name, value)
    return cityjson

