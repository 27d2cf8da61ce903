"""Cut the Rotterdam courtyard block out of cjio's sample city model.

Source: ``tests/data/rotterdam/rotterdam_subset.json`` of https://github.com/cityjson/cjio at
commit 3572853 (MIT licence, 3D geoinformation group, TU Delft). Kept: every Building whose
bounding box meets x 90 918-91 006, y 435 606-435 694 (docs/benchmarks.md, "imported
courtyard block"), with the vertices they use, re-indexed; attributes and appearances dropped.

Usage: python benchmarks/data/extract_rotterdam_court.py SOURCE.json OUT.json
"""

from __future__ import annotations

import json
import sys

import numpy as np

WINDOW = ((90918.0, 435606.0), (91006.0, 435694.0))


def _flat(b) -> list[int]:
    return [b] if isinstance(b, int) else [i for x in b for i in _flat(x)]


def _remap(b, new):
    return int(new[b]) if isinstance(b, int) else [_remap(x, new) for x in b]


def extract(data: dict) -> dict:
    """The window's buildings as a CityJSON 2.0 document (same transform)."""
    t = data["transform"]
    v = np.asarray(data["vertices"], float) * t["scale"] + t["translate"]
    (x0, y0), (x1, y1) = WINDOW
    keep = {}
    for key, obj in data["CityObjects"].items():
        if obj.get("type") != "Building" or not obj.get("geometry"):
            continue
        idx = sorted({i for g in obj["geometry"] for i in _flat(g["boundaries"])})
        lo, hi = v[idx, :2].min(0), v[idx, :2].max(0)
        if lo[0] <= x1 and hi[0] >= x0 and lo[1] <= y1 and hi[1] >= y0:
            keep[key] = obj
    used = sorted({i for o in keep.values() for g in o["geometry"]
                   for i in _flat(g["boundaries"])})
    new = np.full(len(v), -1, int)
    new[used] = np.arange(len(used))
    objs = {k: {"type": "Building",
                "geometry": [{kk: (_remap(vv, new) if kk == "boundaries" else vv)
                              for kk, vv in g.items() if kk in ("type", "lod", "boundaries")}
                             for g in o["geometry"]]}
            for k, o in sorted(keep.items())}
    return {"type": "CityJSON", "version": "2.0", "transform": t,
            "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
            "CityObjects": objs, "vertices": [data["vertices"][i] for i in used]}


if __name__ == "__main__":
    src, dst = sys.argv[1:3]
    with open(src) as f:
        doc = extract(json.load(f))
    with open(dst, "w") as f:
        json.dump(doc, f, separators=(",", ":"))
    print(f"{len(doc['CityObjects'])} buildings, {len(doc['vertices'])} vertices -> {dst}")
