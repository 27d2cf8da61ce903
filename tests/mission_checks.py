"""Independent structural checks of mission files (not using skyplan's own readers).

WPML: the element tables of the DJI Cloud API "DJI WPML" docs (template.kml, waylines.wpml,
common elements). .plan: the loader rules of QGroundControl's MissionController /
MissionItem.cc. Each check returns a list of problems (empty = valid).
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile

from lxml import etree

KML = "http://www.opengis.net/kml/2.2"
WPML_RE = re.compile(r"^http://www\.dji\.com/wpmz/1\.0\.\d+$")

ENUMS = {
    "flyToWaylineMode": {"safely", "pointToPoint"},
    "finishAction": {"goHome", "noAction", "autoLand", "gotoFirstWaypoint"},
    "exitOnRCLost": {"goContinue", "executeLostAction"},
    "executeRCLostAction": {"goBack", "landing", "hover"},
    "executeHeightMode": {"WGS84", "relativeToStartPoint", "realTimeFollowSurface"},
    "heightMode": {"EGM96", "relativeToStartPoint", "aboveGroundLevel", "realTimeFollowSurface"},
    "coordinateMode": {"WGS84"},
    "templateType": {"waypoint", "mapping2d", "mapping3d", "mappingStrip"},
    "waypointHeadingMode": {"followWayline", "manually", "fixed", "smoothTransition",
                            "towardPOI"},
    "waypointHeadingPathMode": {"clockwise", "counterClockwise", "followBadArc"},
    "waypointTurnMode": {"coordinateTurn", "toPointAndStopWithDiscontinuityCurvature",
                         "toPointAndStopWithContinuityCurvature",
                         "toPointAndPassWithContinuityCurvature"},
    "actionGroupMode": {"sequence"},
    "actionTriggerType": {"reachPoint", "betweenAdjacentPoints", "multipleTiming",
                          "multipleDistance"},
    "actionActuatorFunc": {"takePhoto", "startRecord", "stopRecord", "focus", "zoom",
                           "customDirName", "gimbalRotate", "rotateYaw", "hover",
                           "gimbalEvenlyRotate", "accurateShoot", "orientedShoot"},
    "gimbalRotateMode": {"relativeAngle", "absoluteAngle"},
    "gimbalHeadingYawBase": {"north"},
    "aircraftPathMode": {"clockwise", "counterClockwise"},
    "gimbalPitchMode": {"manual", "usePointSetting"},
}
MISSION_CONFIG_REQUIRED = ["flyToWaylineMode", "finishAction", "exitOnRCLost",
                           "takeOffSecurityHeight", "globalTransitionalSpeed", "droneInfo",
                           "payloadInfo"]
ACTION_PARAMS = {
    "takePhoto": ["payloadPositionIndex", "fileSuffix"],
    "gimbalRotate": ["payloadPositionIndex", "gimbalHeadingYawBase", "gimbalRotateMode",
                     "gimbalPitchRotateEnable", "gimbalPitchRotateAngle",
                     "gimbalRollRotateEnable", "gimbalRollRotateAngle",
                     "gimbalYawRotateEnable", "gimbalYawRotateAngle",
                     "gimbalRotateTimeEnable", "gimbalRotateTime"],
    "rotateYaw": ["aircraftHeading", "aircraftPathMode"],
    "hover": ["hoverTime"],
}


def _check_enums(root: etree._Element, ns: str, errs: list[str], where: str) -> None:
    for el in root.iter(f"{{{ns}}}*"):
        name = etree.QName(el).localname
        if name in ENUMS and (el.text or "").strip() not in ENUMS[name]:
            errs.append(f"{where}: {name}={el.text!r} not in {sorted(ENUMS[name])}")


def _num(text: str | None) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _check_doc(root: etree._Element, where: str, template: bool, errs: list[str]) -> None:
    if root.tag != f"{{{KML}}}kml":
        errs.append(f"{where}: root is {root.tag}, not KML kml")
        return
    ns = root.nsmap.get("wpml", "")
    if not WPML_RE.match(ns):
        errs.append(f"{where}: wpml namespace {ns!r}")
        return
    q = {"k": KML, "w": ns}
    doc = root.find("k:Document", q)
    if doc is None:
        errs.append(f"{where}: no Document")
        return
    mc = doc.find("w:missionConfig", q)
    if mc is None:
        errs.append(f"{where}: no wpml:missionConfig")
        return
    for tag in MISSION_CONFIG_REQUIRED:
        if mc.find(f"w:{tag}", q) is None:
            errs.append(f"{where}: missionConfig lacks {tag}")
    if mc.findtext("w:exitOnRCLost", namespaces=q) == "executeLostAction" and \
            mc.find("w:executeRCLostAction", q) is None:
        errs.append(f"{where}: executeLostAction without executeRCLostAction")
    tosh = _num(mc.findtext("w:takeOffSecurityHeight", namespaces=q))
    if tosh is None or not 2 <= tosh <= 1500:
        errs.append(f"{where}: takeOffSecurityHeight {tosh} outside [2, 1500]")
    gts = _num(mc.findtext("w:globalTransitionalSpeed", namespaces=q))
    if gts is None or gts <= 0:
        errs.append(f"{where}: globalTransitionalSpeed {gts}")
    if mc.findtext("w:droneInfo/w:droneEnumValue", namespaces=q) is None:
        errs.append(f"{where}: droneInfo lacks droneEnumValue")
    for tag in ("payloadEnumValue", "payloadPositionIndex"):
        if mc.findtext(f"w:payloadInfo/w:{tag}", namespaces=q) is None:
            errs.append(f"{where}: payloadInfo lacks {tag}")
    ref = mc.findtext("w:takeOffRefPoint", namespaces=q)
    if ref is not None:
        parts = [_num(v) for v in ref.split(",")]
        if len(parts) != 3 or None in parts or not -90 <= parts[0] <= 90:
            errs.append(f"{where}: takeOffRefPoint {ref!r} is not 'lat,lon,alt'")
    folders = doc.findall("k:Folder", q)
    if not folders:
        errs.append(f"{where}: no Folder")
    group_ids: list[int] = []
    for folder in folders:
        need = (["templateType", "templateId", "waylineCoordinateSysParam", "autoFlightSpeed"]
                if template else ["templateId", "executeHeightMode", "waylineId",
                                  "autoFlightSpeed"])
        for tag in need:
            if folder.find(f"w:{tag}", q) is None:
                errs.append(f"{where}: Folder lacks {tag}")
        pms = folder.findall("k:Placemark", q)
        idx = [int(p.findtext("w:index", default="-1", namespaces=q)) for p in pms]
        if idx != list(range(len(pms))):
            errs.append(f"{where}: wpml:index not contiguous from 0: {idx[:10]}...")
        for p, i in zip(pms, idx, strict=True):
            coords = (p.findtext("k:Point/k:coordinates", namespaces=q) or "").strip()
            vals = [_num(v) for v in coords.split(",")]
            if len(vals) != 2 or None in vals or not (-180 <= vals[0] <= 180
                                                       and -90 <= vals[1] <= 90):
                errs.append(f"{where}: waypoint {i} coordinates {coords!r} not 'lon,lat'")
            hreq = (["height", "ellipsoidHeight", "useGlobalHeight", "useGlobalSpeed",
                     "useGlobalHeadingParam", "useGlobalTurnParam"] if template
                    else ["executeHeight", "waypointSpeed", "waypointHeadingParam",
                          "waypointTurnParam"])
            for tag in hreq:
                if p.find(f"w:{tag}", q) is None:
                    errs.append(f"{where}: waypoint {i} lacks {tag}")
            if template:
                if p.findtext("w:useGlobalSpeed", namespaces=q) == "0" and \
                        p.find("w:waypointSpeed", q) is None:
                    errs.append(f"{where}: waypoint {i} useGlobalSpeed 0 without waypointSpeed")
                if p.findtext("w:useGlobalHeadingParam", namespaces=q) == "0" and \
                        p.find("w:waypointHeadingParam", q) is None:
                    errs.append(f"{where}: waypoint {i} lacks waypointHeadingParam")
                if p.findtext("w:useGlobalTurnParam", namespaces=q) == "0" and \
                        p.find("w:waypointTurnParam", q) is None:
                    errs.append(f"{where}: waypoint {i} lacks waypointTurnParam")
                if folder.findtext("w:gimbalPitchMode", namespaces=q) == "usePointSetting" \
                        and p.find("w:gimbalPitchAngle", q) is None:
                    errs.append(f"{where}: waypoint {i} lacks gimbalPitchAngle")
            speed = _num(p.findtext("w:waypointSpeed", namespaces=q))
            if speed is not None and speed <= 0:
                errs.append(f"{where}: waypoint {i} speed {speed}")
            hp = p.find("w:waypointHeadingParam", q)
            if hp is not None and hp.findtext("w:waypointHeadingMode", namespaces=q) == \
                    "smoothTransition":
                ang = hp.findtext("w:waypointHeadingAngle", namespaces=q)
                if ang is None or not re.fullmatch(r"-?\d+", ang) or not -180 <= int(ang) <= 180:
                    errs.append(f"{where}: waypoint {i} waypointHeadingAngle {ang!r} not an "
                                "int in [-180, 180]")
            for ag in p.findall("w:actionGroup", q):
                gid = int(ag.findtext("w:actionGroupId", default="-1", namespaces=q))
                group_ids.append(gid)
                s = int(ag.findtext("w:actionGroupStartIndex", default="-1", namespaces=q))
                e = int(ag.findtext("w:actionGroupEndIndex", default="-1", namespaces=q))
                if not (0 <= gid <= 65535 and s == i and e >= s):
                    errs.append(f"{where}: action group {gid} range {s}..{e} at waypoint {i}")
                for tag in ("actionGroupMode", "actionTrigger/w:actionTriggerType"):
                    if ag.find(f"w:{tag}", q) is None:
                        errs.append(f"{where}: action group {gid} lacks {tag}")
                aids = []
                for act in ag.findall("w:action", q):
                    aids.append(act.findtext("w:actionId", namespaces=q))
                    func = act.findtext("w:actionActuatorFunc", namespaces=q)
                    par = act.find("w:actionActuatorFuncParam", q)
                    for tag in ACTION_PARAMS.get(func, []):
                        if par is None or par.find(f"w:{tag}", q) is None:
                            errs.append(f"{where}: {func} at waypoint {i} lacks {tag}")
                    if func == "rotateYaw":
                        h = _num(par.findtext("w:aircraftHeading", namespaces=q))
                        if h is None or not -180 <= h <= 180:
                            errs.append(f"{where}: aircraftHeading {h} outside [-180, 180]")
                if len(set(aids)) != len(aids) or not aids:
                    errs.append(f"{where}: action ids {aids} in group {gid} not unique")
    if len(set(group_ids)) != len(group_ids):
        errs.append(f"{where}: duplicate actionGroupId")
    _check_enums(root, ns, errs, where)


def check_wpml(path) -> list[str]:
    """Problems of a DJI KMZ (empty list = structurally valid)."""
    errs: list[str] = []
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for need in ("wpmz/template.kml", "wpmz/waylines.wpml"):
            if need not in names:
                errs.append(f"missing {need}")
        extra = {n for n in names if not n.startswith("wpmz/")}
        if extra:
            errs.append(f"unexpected entries {sorted(extra)}")
        if errs:
            return errs
        tpl = etree.parse(io.BytesIO(zf.read("wpmz/template.kml"))).getroot()
        wl = etree.parse(io.BytesIO(zf.read("wpmz/waylines.wpml"))).getroot()
    _check_doc(tpl, "template.kml", True, errs)
    _check_doc(wl, "waylines.wpml", False, errs)
    if tpl.nsmap.get("wpml") != wl.nsmap.get("wpml"):
        errs.append("template and waylines use different WPML versions")
    return errs


def _reject_constant(name: str):
    raise ValueError(f"non-JSON constant {name}")


def check_plan(path) -> list[str]:
    """Problems of a QGroundControl .plan, per MissionController / MissionItem.cc."""
    errs: list[str] = []
    try:
        data = json.loads(open(path).read(), parse_constant=_reject_constant)
    except ValueError as err:
        return [f"not JSON: {err}"]
    if data.get("fileType") != "Plan":
        errs.append("fileType must be 'Plan'")
    if not isinstance(data.get("version"), int | float) or data["version"] != 1:
        errs.append("version must be 1")
    for key in ("geoFence", "rallyPoints", "mission"):
        if not isinstance(data.get(key), dict):
            errs.append(f"missing object {key}")
    if errs:
        return errs
    m = data["mission"]
    if m.get("version") != 2:
        errs.append("mission.version must be 2")
    for key, typ in (("firmwareType", int | float), ("items", list),
                     ("plannedHomePosition", list)):
        if not isinstance(m.get(key), typ):
            errs.append(f"mission.{key} missing or wrong type")
    for key in ("vehicleType", "cruiseSpeed", "hoverSpeed"):
        if key in m and not isinstance(m[key], int | float):
            errs.append(f"mission.{key} must be a number")
    home = m.get("plannedHomePosition", [])
    if len(home) != 3 or not all(isinstance(v, int | float) for v in home):
        errs.append("plannedHomePosition must be [lat, lon, alt]")
    fence = data["geoFence"]
    if fence.get("version") != 2 or not isinstance(fence.get("polygons"), list) or \
            not isinstance(fence.get("circles"), list):
        errs.append("geoFence needs version 2, polygons and circles lists")
    for k, poly in enumerate(fence.get("polygons") or []):
        pts = poly.get("polygon") if isinstance(poly, dict) else None
        if not isinstance(poly.get("inclusion"), bool) or not isinstance(pts, list) or \
                len(pts) < 3 or not all(isinstance(p, list) and len(p) == 2 and
                                        -90 <= p[0] <= 90 and -180 <= p[1] <= 180 for p in pts):
            errs.append(f"geoFence polygon {k}: needs inclusion (bool) and >= 3 [lat, lon]")
    rally = data["rallyPoints"]
    if rally.get("version") != 2 or not all(
            isinstance(p, list) and len(p) == 3 and all(isinstance(x, int | float) for x in p)
            for p in rally.get("points", [])):
        errs.append("rallyPoints needs version 2 and points of [lat, lon, alt]")
    for n, it in enumerate(m.get("items", [])):
        where = f"item {n}"
        if it.get("type") != "SimpleItem":
            errs.append(f"{where}: type {it.get('type')!r} must be SimpleItem")
            continue
        for key, typ in (("frame", int | float), ("command", int | float),
                         ("params", list), ("autoContinue", bool)):
            if not isinstance(it.get(key), typ) or (typ is not bool
                                                    and isinstance(it.get(key), bool)):
                errs.append(f"{where}: {key} missing or wrong type")
        if "doJumpId" in it and not isinstance(it["doJumpId"], int | float):
            errs.append(f"{where}: doJumpId must be a number")
        params = it.get("params", [])
        if len(params) != 7:
            errs.append(f"{where}: params must contain 7 values, has {len(params)}")
        for k, v in enumerate(params):
            if v is not None and (not isinstance(v, int | float) or isinstance(v, bool)):
                errs.append(f"{where}: param {k + 1} must be double or null")
    return errs


def check_wpl_text(path) -> list[str]:
    """Problems of a WPL 110 file's layout (TABs, 12 fields, line 0 home)."""
    errs: list[str] = []
    lines = open(path).read().splitlines()
    if not lines or lines[0] != "QGC WPL 110":
        return ["first line must be 'QGC WPL 110'"]
    for n, ln in enumerate(lines[1:]):
        f = ln.split("\t")
        if len(f) != 12:
            errs.append(f"line {n + 1}: {len(f)} TAB fields")
            continue
        if int(f[0]) != n:
            errs.append(f"line {n + 1}: index {f[0]} != {n}")
        if n == 0 and (f[1] != "1" or f[2] != "0"):
            errs.append("home line must have current 1, frame 0")
        if n > 0 and f[1] != "0":
            errs.append(f"line {n + 1}: current must be 0")
        if any("e" in v.lower() and v.lower() not in ("nan",) for v in f):
            errs.append(f"line {n + 1}: exponent notation")
    return errs
