"""KML 2.2 preview (one per sortie file, and the fleet overview) writer and reader.

A Document with one Folder per mission (drone, sortie in ExtendedData), each holding the
flight path (LineString) and one Point Placemark per take-off, waypoint and landing, with the
heading, gimbal pitch, speed, viewpoint id and shots ("id:heading:pitch" per photo, ";"
separated) in ExtendedData. Coordinates are "lon,lat,alt".
Altitudes: ``absolute`` (above sea level, as KML defines it) when AMSL heights are known (origin
height given as AMSL, or a geoid undulation set); otherwise ``relativeToGround`` with the height
above the workspace origin (the site's ground level). Elements follow the OGC schema's order.
"""

from __future__ import annotations

from pathlib import Path

from lxml import etree

from skyplan.errors import InputError
from skyplan.missions.geodesy import AMSL, ORIGIN
from skyplan.missions.model import Mission, MissionItem, MissionPlan, Shot

NS = "http://www.opengis.net/kml/2.2"
K = f"{{{NS}}}"
STYLES = {"path": ("LineStyle", "ff00a5ff"), "photo": ("IconStyle", "ff00ff00"),
          "transit": ("IconStyle", "ffaaaaaa"), "airport": ("IconStyle", "ff0000ff")}


def _sub(parent: etree._Element, tag: str, text: str | None = None) -> etree._Element:
    el = etree.SubElement(parent, K + tag)
    if text is not None:
        el.text = text
    return el


def _data(parent: etree._Element, fields: dict) -> None:
    ext = _sub(parent, "ExtendedData")
    for k, v in fields.items():
        d = _sub(ext, "Data")
        d.set("name", k)
        _sub(d, "value", "" if v is None else str(v))


def _height_ref(plan: MissionPlan) -> str:
    return AMSL if plan.frame.knows(AMSL) else ORIGIN


def _coord(lon: float, lat: float, alt: float) -> str:
    return f"{lon:.9f},{lat:.9f},{alt:.3f}"


def _point(folder: etree._Element, name: str, style: str, fields: dict, mode: str,
           coord: str, description: str | None = None) -> None:
    pm = _sub(folder, "Placemark")
    _sub(pm, "name", name)
    if description:
        _sub(pm, "description", description)
    _sub(pm, "styleUrl", f"#{style}")
    _data(pm, fields)
    pt = _sub(pm, "Point")
    _sub(pt, "altitudeMode", mode)
    _sub(pt, "coordinates", coord)


def build(plans: list[MissionPlan], title: str) -> bytes:
    kml = etree.Element(K + "kml", nsmap={None: NS})
    doc = _sub(kml, "Document")
    _sub(doc, "name", title)
    for sid, (kind, color) in STYLES.items():
        st = _sub(doc, "Style")
        st.set("id", sid)
        s = _sub(st, kind)
        _sub(s, "color", color)
        if kind == "LineStyle":
            _sub(s, "width", "2")
    for plan in plans:
        ref = _height_ref(plan)
        mode = "absolute" if ref == AMSL else "relativeToGround"
        alts = plan.heights(ref)
        a_alt = plan.airport_height(ref)
        folder = _sub(doc, "Folder")
        _sub(folder, "name", plan.name)
        _sub(folder, "description", f"{plan.title}: {len(plan.points)} waypoints, "
                                    f"{plan.n_photos} photos")
        _data(folder, {"drone": plan.drone, "sortie": plan.sortie, "n_sorties": plan.n_sorties,
                       "height_ref": ref,
                       "finish": plan.finish})
        path = _sub(folder, "Placemark")
        _sub(path, "name", f"{plan.name} path")
        _sub(path, "styleUrl", "#path")
        ls = _sub(path, "LineString")
        _sub(ls, "altitudeMode", mode)
        coords = [_coord(p.lon, p.lat, a) for p, a in zip(plan.points, alts, strict=True)]
        coords.insert(0, _coord(plan.airport_lon, plan.airport_lat, a_alt))
        if plan.finish == "land":
            coords.append(_coord(plan.airport_lon, plan.airport_lat, a_alt))
        _sub(ls, "coordinates", " ".join(coords))
        airport = _coord(plan.airport_lon, plan.airport_lat, a_alt)
        _point(folder, "take-off", "airport", {"kind": "takeoff"}, mode, airport)
        for i, (p, a) in enumerate(zip(plan.points, alts, strict=True)):
            fields = {"kind": "waypoint", "index": i, "viewpoint_id": p.viewpoint_id,
                      "photo": int(p.photo),
                      "shots": ";".join(f"{s.viewpoint_id}:{s.heading_deg:.3f}:{s.pitch_deg:.3f}"
                                        for s in p.shots),
                      "heading_deg": round(p.heading_deg, 3),
                      "gimbal_pitch_deg": round(p.pitch_deg, 3),
                      "speed_mps": round(p.speed_mps, 3)}
            name = f"{i} vp {p.viewpoint_id}" if p.photo else f"{i} transit"
            desc = f"heading {p.heading_deg:.1f} deg, gimbal pitch {p.pitch_deg:.1f} deg"
            _point(folder, name, "photo" if p.photo else "transit", fields, mode,
                   _coord(p.lon, p.lat, a), desc)
        if plan.finish in ("land", "rth"):
            _point(folder, "landing" if plan.finish == "land" else "return home", "airport",
                   {"kind": plan.finish}, mode, airport)
    return etree.tostring(kml, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def write(plans: list[MissionPlan], path: Path, title: str) -> None:
    Path(path).write_bytes(build(plans, title))


def _fields(el: etree._Element) -> dict:
    return {d.get("name"): d.findtext(K + "value") or ""
            for d in el.iterfind(f"{K}ExtendedData/{K}Data")}


def _opt(v: str) -> float | None:
    return float(v) if v not in ("", "None") else None


def _shots(text: str) -> list[Shot]:
    out = []
    for part in filter(None, text.split(";")):
        vp, h, p = part.split(":")
        out.append(Shot(None if vp in ("", "None") else int(vp), float(h), float(p)))
    return out


def read(path: Path) -> list[Mission]:
    """Read a skyplan KML preview back: one Mission per Folder."""
    path = Path(path)
    try:
        root = etree.parse(str(path), etree.XMLParser(resolve_entities=False,
                                                      no_network=True)).getroot()
    except (OSError, etree.XMLSyntaxError) as err:
        raise InputError(f"unreadable KML ({err})", str(path), "check the file") from err
    missions = []
    try:
        for folder in root.iter(K + "Folder"):
            meta = _fields(folder)
            items = []
            ref = meta.get("height_ref", ORIGIN)
            for pm in folder.iterfind(K + "Placemark"):
                f = _fields(pm)
                coord = pm.findtext(f"{K}Point/{K}coordinates")
                if coord is None or "kind" not in f:
                    continue
                mode = pm.findtext(f"{K}Point/{K}altitudeMode") or "clampToGround"
                ref = {"absolute": AMSL, "relativeToGround": ORIGIN}.get(mode, ref)
                lon, lat, alt = (float(v) for v in coord.strip().split(","))
                items.append(MissionItem(
                    f["kind"], lat, lon, alt, heading_deg=_opt(f.get("heading_deg", "")),
                    gimbal_pitch_deg=_opt(f.get("gimbal_pitch_deg", "")),
                    speed_mps=_opt(f.get("speed_mps", "")), shots=_shots(f.get("shots", "")),
                    viewpoint_id=(int(f["viewpoint_id"]) if f.get("viewpoint_id")
                                  not in (None, "", "None") else None)))
            missions.append(Mission(
                format="kml", drone=meta.get("drone"),
                sortie=int(meta["sortie"]) if meta.get("sortie") else None,
                n_sorties=int(meta["n_sorties"]) if meta.get("n_sorties") else None,
                height_ref=ref, items=items, finish=meta.get("finish")))
    except (ValueError, KeyError) as err:
        raise InputError(f"malformed KML ({err})", str(path), "re-export the mission") from err
    if not missions:
        raise InputError("no mission folder in KML", str(path), "is this a skyplan KML?")
    return missions

