"""GeoJSON (RFC 7946) preview writer and reader, built with the ``geojson`` package.

A FeatureCollection: per mission one LineString (the flight path) and one Point per take-off,
waypoint and landing. Positions are [lon, lat, height] with 9 decimals of degrees. RFC 7946
heights are ellipsoidal: skyplan writes ellipsoidal heights when it knows them (origin height
ellipsoidal, or a geoid undulation set) and otherwise the origin's AMSL-based heights, saying
so in each feature's ``height_ref`` property. Properties: drone, sortie, n_sorties, kind,
index, viewpoint_id, photo, shots ([viewpoint_id, heading_deg, gimbal_pitch_deg] per photo),
heading_deg, gimbal_pitch_deg, speed_mps, height_above_takeoff_m. The reader takes positions
from plain JSON: the geojson package's loader rounds coordinates to 6 decimals (11 cm); it is
used for the validity check.
"""

from __future__ import annotations

import json
from pathlib import Path

import geojson as gj

from skyplan.errors import InputError
from skyplan.missions.geodesy import AMSL, ELLIPSOID, ORIGIN, TAKEOFF
from skyplan.missions.model import Mission, MissionItem, MissionPlan, Shot

PRECISION = 9


def _height_ref(plan: MissionPlan) -> str:
    return ELLIPSOID if plan.frame.knows(ELLIPSOID) else AMSL


def build(plans: list[MissionPlan]) -> gj.FeatureCollection:
    feats = []
    for plan in plans:
        ref = _height_ref(plan)
        alts = (plan.heights(ELLIPSOID) if ref == ELLIPSOID
                else plan.heights(ORIGIN) + plan.frame.h0)
        a_alt = (plan.airport_height(ELLIPSOID) if ref == ELLIPSOID
                 else plan.airport_height(ORIGIN) + plan.frame.h0)
        rel = plan.heights(TAKEOFF)
        base = {"drone": plan.drone, "sortie": plan.sortie, "n_sorties": plan.n_sorties,
                "height_ref": ref, "mission": plan.name}
        airport = (round(plan.airport_lon, PRECISION), round(plan.airport_lat, PRECISION),
                   round(a_alt, 3))
        line = [(p.lon, p.lat, round(float(a), 3)) for p, a in zip(plan.points, alts, strict=True)]
        line.insert(0, airport)
        if plan.finish == "land":
            line.append(airport)
        if len(line) >= 2:
            feats.append(gj.Feature(geometry=gj.LineString(line, precision=PRECISION),
                                    properties={**base, "kind": "path",
                                                "finish": plan.finish}))
        feats.append(gj.Feature(geometry=gj.Point(airport, precision=PRECISION),
                                properties={**base, "kind": "takeoff",
                                            "height_above_takeoff_m": 0.0}))
        for i, (p, a, r) in enumerate(zip(plan.points, alts, rel, strict=True)):
            feats.append(gj.Feature(
                geometry=gj.Point((p.lon, p.lat, round(float(a), 3)), precision=PRECISION),
                properties={**base, "kind": "waypoint", "index": i,
                            "viewpoint_id": p.viewpoint_id, "photo": p.photo,
                            "shots": [[s.viewpoint_id, round(s.heading_deg, 3),
                                       round(s.pitch_deg, 3)] for s in p.shots],
                            "heading_deg": round(p.heading_deg, 3),
                            "gimbal_pitch_deg": round(p.pitch_deg, 3),
                            "speed_mps": round(p.speed_mps, 3),
                            "height_above_takeoff_m": round(float(r), 3)}))
        if plan.finish in ("land", "rth"):
            feats.append(gj.Feature(geometry=gj.Point(airport, precision=PRECISION),
                                    properties={**base, "kind": plan.finish,
                                                "height_above_takeoff_m": 0.0}))
    return gj.FeatureCollection(feats)


def write(plans: list[MissionPlan], path: Path) -> None:
    fc = build(plans)
    if not fc.is_valid:
        raise ValueError(f"invalid GeoJSON built: {fc.errors()}")
    Path(path).write_text(gj.dumps(fc, allow_nan=False) + "\n")


def read(path: Path) -> list[Mission]:
    """Read a skyplan GeoJSON back: one Mission per (drone, sortie)."""
    path = Path(path)
    try:
        text = path.read_text()
        obj = gj.loads(text)
        if not isinstance(obj, gj.FeatureCollection) or not obj.is_valid:
            raise ValueError("not a valid FeatureCollection")
        fc = json.loads(text)  # geojson.loads rounds positions to 6 decimals (11 cm)
        missions: dict[str, Mission] = {}
        for f in fc["features"]:
            pr = f["properties"]
            key = pr.get("mission", "")
            m = missions.get(key)
            if m is None:
                m = missions[key] = Mission(
                    format="geojson", drone=pr.get("drone"), sortie=pr.get("sortie"),
                    n_sorties=pr.get("n_sorties"), height_ref=pr.get("height_ref", ELLIPSOID))
            kind = pr.get("kind")
            if kind == "path":
                m.finish = pr.get("finish")
                continue
            lon, lat, *alt = f["geometry"]["coordinates"]
            m.items.append(MissionItem(
                kind, float(lat), float(lon), float(alt[0]) if alt else float("nan"),
                heading_deg=pr.get("heading_deg"), gimbal_pitch_deg=pr.get("gimbal_pitch_deg"),
                speed_mps=pr.get("speed_mps"), viewpoint_id=pr.get("viewpoint_id"),
                shots=[Shot(v, float(h), float(p)) for v, h, p in pr.get("shots") or []]))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed GeoJSON ({err})", str(path), "check the file") from err
    if not missions:
        raise InputError("no mission features in GeoJSON", str(path), "is this a skyplan file?")
    return list(missions.values())
