"""DJI WPML mission (KMZ: ``wpmz/template.kml`` + ``wpmz/waylines.wpml``) writer and reader.

Follows the DJI Cloud API "DJI WPML" element tables. One waypoint template (templateId 0) and
one executable wayline (waylineId 0) per file; waypoints fly straight and stop at each point
(toPointAndStopWithDiscontinuityCurvature); the aircraft heading transitions smoothly between
waypoints (smoothTransition). A waypoint with photos has one action group (reachPoint) that
runs, per photo, rotateYaw to the exact heading, gimbalRotate to the absolute pitch and yaw
(north based), then takePhoto (fileSuffix vpID) - several photos where co-located viewpoints
were merged into one waypoint; transit waypoints carry no action group.
"""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path

import numpy as np
from lxml import etree

from skyplan.config.export import ExportConfig
from skyplan.errors import InputError
from skyplan.geometry.angles import angle_diff_deg
from skyplan.missions.geodesy import AMSL, ELLIPSOID, ORIGIN, TAKEOFF
from skyplan.missions.model import Mission, MissionItem, MissionPlan, parse_name

KML_NS = "http://www.opengis.net/kml/2.2"
WPML_NS_RE = re.compile(r"^http://www\.dji\.com/wpmz/1\.0\.\d+$")
TEMPLATE_NAME = "wpmz/template.kml"
WAYLINES_NAME = "wpmz/waylines.wpml"
FINISH = {"land": "autoLand", "rth": "goHome", "hover": "noAction"}
FINISH_BACK = {v: k for k, v in FINISH.items()}


def _signed(heading: float) -> float:
    """Heading [0, 360) -> DJI's [-180, 180]."""
    h = float(np.mod(heading + 180.0, 360.0) - 180.0)
    return 180.0 if h == -180.0 else h


def _num(x: float, nd: int = 3) -> str:
    s = f"{float(x):.{nd}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


class _Builder:
    def __init__(self, version: str):
        self.ns = f"http://www.dji.com/wpmz/{version}"
        self.nsmap = {None: KML_NS, "wpml": self.ns}

    def root(self) -> tuple[etree._Element, etree._Element]:
        kml = etree.Element(f"{{{KML_NS}}}kml", nsmap=self.nsmap)
        doc = etree.SubElement(kml, f"{{{KML_NS}}}Document")
        return kml, doc

    def kml(self, parent: etree._Element, tag: str, text: str | None = None) -> etree._Element:
        el = etree.SubElement(parent, f"{{{KML_NS}}}{tag}")
        if text is not None:
            el.text = text
        return el

    def w(self, parent: etree._Element, tag: str, text: str | float | int | None = None
          ) -> etree._Element:
        el = etree.SubElement(parent, f"{{{self.ns}}}{tag}")
        if text is not None:
            el.text = text if isinstance(text, str) else _num(text, 7)
        return el


def _heights(plan: MissionPlan, cfg: ExportConfig) -> dict:
    """Executed heights (waylines) and template heights for the configured height mode."""
    frame = plan.frame
    raw = plan.heights(ORIGIN) + frame.h0  # heights in the origin's own reference
    if cfg.height_mode == "relative":
        rel = plan.heights(TAKEOFF)
        ell = plan.heights(ELLIPSOID) if frame.knows(ELLIPSOID) else raw
        return {"exec_mode": "relativeToStartPoint", "exec": rel,
                "tpl_mode": "relativeToStartPoint", "tpl": rel, "ell": ell, "ref": TAKEOFF}
    return {"exec_mode": "WGS84", "exec": plan.heights(ELLIPSOID, "DJI WPML (WGS84 heights)"),
            "tpl_mode": "EGM96", "tpl": plan.heights(AMSL, "DJI WPML (EGM96 template heights)"),
            "ell": plan.heights(ELLIPSOID, "DJI WPML"), "ref": ELLIPSOID}


def _mission_config(b: _Builder, doc: etree._Element, plan: MissionPlan, cfg: ExportConfig,
                    template: bool) -> None:
    mc = b.w(doc, "missionConfig")
    b.w(mc, "flyToWaylineMode", "pointToPoint")
    b.w(mc, "finishAction", FINISH[plan.finish])
    b.w(mc, "exitOnRCLost", "executeLostAction")
    b.w(mc, "executeRCLostAction", cfg.rc_lost_action)
    b.w(mc, "takeOffSecurityHeight", _num(np.clip(plan.takeoff_alt_rel(), 2.0, 1500.0), 2))
    if template:
        frame = plan.frame
        ah = (plan.airport_height(ELLIPSOID) if frame.knows(ELLIPSOID)
              else plan.airport_height(ORIGIN) + frame.h0)
        b.w(mc, "takeOffRefPoint",
            f"{plan.airport_lat:.8f},{plan.airport_lon:.8f},{_num(ah, 3)}")
    b.w(mc, "globalTransitionalSpeed", _num(min(cfg.transitional_speed_mps, 15.0), 2))
    if not template:
        b.w(mc, "globalRTHHeight", _num(plan.rth_height_rel, 2))
    di = b.w(mc, "droneInfo")
    b.w(di, "droneEnumValue", str(cfg.dji_drone_enum))
    b.w(di, "droneSubEnumValue", str(cfg.dji_drone_sub_enum))
    pi = b.w(mc, "payloadInfo")
    b.w(pi, "payloadEnumValue", str(cfg.dji_payload_enum))
    b.w(pi, "payloadPositionIndex", str(cfg.dji_payload_position))


def _heading_param(b: _Builder, parent: etree._Element, heading: float, tag: str) -> None:
    hp = b.w(parent, tag)
    b.w(hp, "waypointHeadingMode", "smoothTransition")
    b.w(hp, "waypointHeadingAngle", str(int(round(_signed(heading)))))
    b.w(hp, "waypointPoiPoint", "0.000000,0.000000,0.000000")
    b.w(hp, "waypointHeadingPathMode", "followBadArc")


def _turn_param(b: _Builder, parent: etree._Element) -> None:
    tp = b.w(parent, "waypointTurnParam")
    b.w(tp, "waypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
    b.w(tp, "waypointTurnDampingDist", "0")


def _action_group(b: _Builder, parent: etree._Element, group_id: int, index: int,
                  pt, prev_heading: float, cfg: ExportConfig) -> None:
    ag = b.w(parent, "actionGroup")
    b.w(ag, "actionGroupId", str(group_id))
    b.w(ag, "actionGroupStartIndex", str(index))
    b.w(ag, "actionGroupEndIndex", str(index))
    b.w(ag, "actionGroupMode", "sequence")
    trig = b.w(ag, "actionTrigger")
    b.w(trig, "actionTriggerType", "reachPoint")
    pos = str(cfg.dji_payload_position)
    aid = 0

    def action(func: str) -> etree._Element:
        nonlocal aid
        a = b.w(ag, "action")
        b.w(a, "actionId", str(aid))
        b.w(a, "actionActuatorFunc", func)
        aid += 1
        return b.w(a, "actionActuatorFuncParam")

    for shot in pt.shots:
        heading = shot.heading_deg
        p = action("rotateYaw")
        b.w(p, "aircraftHeading", _num(_signed(heading), 3))
        turn = float(angle_diff_deg(heading, prev_heading))
        b.w(p, "aircraftPathMode", "clockwise" if turn >= 0 else "counterClockwise")
        prev_heading = heading

        p = action("gimbalRotate")
        b.w(p, "gimbalHeadingYawBase", "north")
        b.w(p, "gimbalRotateMode", "absoluteAngle")
        b.w(p, "gimbalPitchRotateEnable", "1")
        b.w(p, "gimbalPitchRotateAngle", _num(shot.pitch_deg, 3))
        b.w(p, "gimbalRollRotateEnable", "0")
        b.w(p, "gimbalRollRotateAngle", "0")
        b.w(p, "gimbalYawRotateEnable", "1")
        b.w(p, "gimbalYawRotateAngle", _num(_signed(heading), 3))
        b.w(p, "gimbalRotateTimeEnable", "0")
        b.w(p, "gimbalRotateTime", "0")
        b.w(p, "payloadPositionIndex", pos)

        p = action("takePhoto")
        b.w(p, "payloadPositionIndex", pos)
        b.w(p, "fileSuffix", f"vp{shot.viewpoint_id}")
        b.w(p, "useGlobalPayloadLensIndex", "0")


def _placemarks(b: _Builder, folder: etree._Element, plan: MissionPlan, hts: dict,
                cfg: ExportConfig, template: bool) -> None:
    group_id = 0
    prev_heading = plan.points[0].heading_deg
    for i, pt in enumerate(plan.points):
        pm = b.kml(folder, "Placemark")
        point = b.kml(pm, "Point")
        b.kml(point, "coordinates", f"{pt.lon:.8f},{pt.lat:.8f}")
        b.w(pm, "index", str(i))
        if template:
            b.w(pm, "ellipsoidHeight", _num(hts["ell"][i], 3))
            b.w(pm, "height", _num(hts["tpl"][i], 3))
            b.w(pm, "useGlobalHeight", "0")
            b.w(pm, "useGlobalSpeed", "0")
            b.w(pm, "waypointSpeed", _num(pt.speed_mps, 2))
            b.w(pm, "useGlobalHeadingParam", "0")
            _heading_param(b, pm, pt.heading_deg, "waypointHeadingParam")
            b.w(pm, "useGlobalTurnParam", "0")
            _turn_param(b, pm)
            b.w(pm, "gimbalPitchAngle", _num(pt.pitch_deg, 3))
        else:
            b.w(pm, "executeHeight", _num(hts["exec"][i], 3))
            b.w(pm, "waypointSpeed", _num(pt.speed_mps, 2))
            _heading_param(b, pm, pt.heading_deg, "waypointHeadingParam")
            _turn_param(b, pm)
        if pt.photo:
            _action_group(b, pm, group_id, i, pt, prev_heading, cfg)
            group_id += 1
        prev_heading = pt.shots[-1].heading_deg if pt.shots else pt.heading_deg


def build_documents(plan: MissionPlan, cfg: ExportConfig) -> tuple[bytes, bytes]:
    """(template.kml, waylines.wpml) bytes of one plan."""
    b = _Builder(cfg.wpml_version)
    hts = _heights(plan, cfg)
    speed = _num(plan.speed_mps, 2)

    tkml, tdoc = b.root()
    b.w(tdoc, "author", "skyplan")
    _mission_config(b, tdoc, plan, cfg, template=True)
    tf = b.kml(tdoc, "Folder")
    b.w(tf, "templateType", "waypoint")
    b.w(tf, "templateId", "0")
    cs = b.w(tf, "waylineCoordinateSysParam")
    b.w(cs, "coordinateMode", "WGS84")
    b.w(cs, "heightMode", hts["tpl_mode"])
    b.w(cs, "positioningType", "GPS")
    b.w(tf, "autoFlightSpeed", speed)
    b.w(tf, "globalHeight", _num(hts["tpl"][0], 3))
    b.w(tf, "gimbalPitchMode", "usePointSetting")
    _heading_param(b, tf, plan.points[0].heading_deg, "globalWaypointHeadingParam")
    b.w(tf, "globalWaypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
    _placemarks(b, tf, plan, hts, cfg, template=True)

    wkml, wdoc = b.root()
    _mission_config(b, wdoc, plan, cfg, template=False)
    wf = b.kml(wdoc, "Folder")
    b.w(wf, "templateId", "0")
    b.w(wf, "executeHeightMode", hts["exec_mode"])
    b.w(wf, "waylineId", "0")
    b.w(wf, "autoFlightSpeed", speed)
    _placemarks(b, wf, plan, hts, cfg, template=False)

    def ser(el: etree._Element) -> bytes:
        return etree.tostring(el, xml_declaration=True, encoding="UTF-8", pretty_print=True)

    return ser(tkml), ser(wkml)


def write(plan: MissionPlan, cfg: ExportConfig, path: Path) -> None:
    """Write one KMZ (a zip with the two fixed inner names)."""
    template, waylines = build_documents(plan, cfg)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in ((TEMPLATE_NAME, template), (WAYLINES_NAME, waylines)):
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, data)


# reading ------------------------------------------------------------------------------------
def _ns(root: etree._Element, where: str) -> str:
    ns = root.nsmap.get("wpml")
    if ns is None or not WPML_NS_RE.match(ns):
        raise InputError(f"no DJI WPML 1.0.x namespace (found {ns!r})", where,
                         "is this a DJI WPML file?")
    return ns


def read_documents(path: Path) -> tuple[etree._Element, etree._Element]:
    """Parsed (template.kml, waylines.wpml) roots of a KMZ."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            missing = {TEMPLATE_NAME, WAYLINES_NAME} - names
            if missing:
                raise InputError(f"KMZ lacks {sorted(missing)}", str(path),
                                 "DJI KMZ files hold wpmz/template.kml and wpmz/waylines.wpml")
            parser = etree.XMLParser(resolve_entities=False, no_network=True)
            tpl = etree.parse(io.BytesIO(zf.read(TEMPLATE_NAME)), parser).getroot()
            wl = etree.parse(io.BytesIO(zf.read(WAYLINES_NAME)), parser).getroot()
    except (zipfile.BadZipFile, etree.XMLSyntaxError) as err:
        raise InputError(f"unreadable KMZ ({err})", str(path), "re-export the mission") from err
    return tpl, wl


def _f(el: etree._Element | None) -> float | None:
    return None if el is None or el.text is None else float(el.text.strip())


def read(path: Path) -> list[Mission]:
    """Read a DJI KMZ back (waylines.wpml executes; template.kml adds pitch of transit points)."""
    path = Path(path)
    tpl, wl = read_documents(path)
    ns = {"k": KML_NS, "w": _ns(wl, str(path))}
    tns = {"k": KML_NS, "w": _ns(tpl, str(path))}
    try:
        mode = wl.findtext(".//k:Folder/w:executeHeightMode", namespaces=ns)
        ref = {"relativeToStartPoint": TAKEOFF, "WGS84": ELLIPSOID}.get(mode)
        if ref is None:
            raise InputError(f"unsupported executeHeightMode {mode!r}", str(path),
                             "skyplan reads relativeToStartPoint and WGS84 waylines")
        tpl_pitch = {}
        for pm in tpl.iterfind(".//k:Folder/k:Placemark", namespaces=tns):
            tpl_pitch[int(pm.findtext("w:index", namespaces=tns))] = _f(
                pm.find("w:gimbalPitchAngle", namespaces=tns))
        home = None
        ref_pt = tpl.findtext(".//w:missionConfig/w:takeOffRefPoint", namespaces=tns)
        if ref_pt:
            lat, lon, alt = (float(v) for v in ref_pt.split(","))
            home = (lat, lon, 0.0 if ref == TAKEOFF else alt)
        items = []
        pms = sorted(wl.iterfind(".//k:Folder/k:Placemark", namespaces=ns),
                     key=lambda p: int(p.findtext("w:index", namespaces=ns)))
        for pm in pms:
            idx = int(pm.findtext("w:index", namespaces=ns))
            lon, lat = (float(v) for v in
                        pm.findtext("k:Point/k:coordinates", namespaces=ns).strip().split(",")[:2])
            item = MissionItem(kind="waypoint", lat=lat, lon=lon,
                               alt=float(pm.findtext("w:executeHeight", namespaces=ns)),
                               speed_mps=_f(pm.find("w:waypointSpeed", namespaces=ns)),
                               heading_deg=_f(pm.find("w:waypointHeadingParam/"
                                                      "w:waypointHeadingAngle", namespaces=ns)),
                               gimbal_pitch_deg=tpl_pitch.get(idx))
            for act in pm.iterfind("w:actionGroup/w:action", namespaces=ns):
                func = act.findtext("w:actionActuatorFunc", namespaces=ns)
                par = act.find("w:actionActuatorFuncParam", namespaces=ns)
                if func == "rotateYaw":
                    item.heading_deg = _f(par.find("w:aircraftHeading", namespaces=ns))
                elif func == "gimbalRotate":
                    if par.findtext("w:gimbalPitchRotateEnable", namespaces=ns) == "1":
                        item.gimbal_pitch_deg = _f(par.find("w:gimbalPitchRotateAngle",
                                                            namespaces=ns))
                    if (par.findtext("w:gimbalYawRotateEnable", namespaces=ns) == "1"
                            and not item.shots):  # the waypoint's gimbal yaw: first photo's
                        item.gimbal_yaw_deg = _f(par.find("w:gimbalYawRotateAngle",
                                                          namespaces=ns))
                elif func == "takePhoto":
                    suffix = par.findtext("w:fileSuffix", namespaces=ns) or ""
                    shot = item.add_shot(int(suffix[2:]) if re.fullmatch(r"vp\d+", suffix)
                                         else None)
                    shot.heading_deg = float(np.mod(shot.heading_deg, 360.0))
            if item.shots:  # the waypoint's own heading and gimbal: its first photo's
                item.heading_deg = item.shots[0].heading_deg
                item.gimbal_pitch_deg = item.shots[0].pitch_deg
            if item.heading_deg is not None:
                item.heading_deg = float(np.mod(item.heading_deg, 360.0))
            if item.gimbal_yaw_deg is not None:
                item.gimbal_yaw_deg = float(np.mod(item.gimbal_yaw_deg, 360.0))
            items.append(item)
        finish = FINISH_BACK.get(wl.findtext(".//w:missionConfig/w:finishAction",
                                             namespaces=ns) or "")
    except (TypeError, ValueError, AttributeError) as err:
        raise InputError(f"malformed DJI WPML ({err})", str(path), "re-export the mission") from err
    names = parse_name(path.stem)
    drone_enum = wl.findtext(".//w:droneInfo/w:droneEnumValue", namespaces=ns)
    return [Mission(format="dji-wpml", drone=names.get("drone"), sortie=names.get("sortie"),
                    n_sorties=names.get("n_sorties"), height_ref=ref, home=home, items=items,
                    finish=finish, meta={"drone_enum": drone_enum,
                                         "wpml_namespace": ns["w"]})]
