"""Config of `skyplan export-missions`."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section

MissionFormat = Literal["dji-wpml", "qgc-plan", "mavlink-wpl", "litchi-csv", "kml", "geojson"]
ALL_FORMATS: tuple[str, ...] = ("dji-wpml", "qgc-plan", "mavlink-wpl", "litchi-csv", "kml",
                                "geojson")


class ExportConfig(Section):
    """Mission export settings (formats, heights, per-format limits, DJI model enums)."""

    formats: list[MissionFormat] = Field(
        default_factory=lambda: list(ALL_FORMATS),
        description="mission formats to write per drone and sortie (fleet.kml and "
                    "fleet.geojson are always written)")
    height_mode: Literal["relative", "absolute"] = Field(
        "relative", description="heights relative to the take-off point (airport), or absolute "
                                "(ellipsoidal for DJI WGS84, AMSL for MAVLink/KML)")
    geoid_undulation_m: float | None = Field(
        None, ge=-120, le=120,
        description="geoid undulation N = ellipsoidal - AMSL height at the origin (from an "
                    "EGM96/EGM2008 calculator); only needed to convert between the two")
    speed_mps: float | None = Field(
        None, gt=0, le=30, description="waypoint speed; default: the drone's cruise speed")
    transitional_speed_mps: float = Field(
        5.0, gt=0, le=15, description="DJI globalTransitionalSpeed (flight to the first waypoint)")
    finish: Literal["auto", "rth"] = Field(
        "auto", description="end of a sortie: auto = land in place when the last waypoint is "
                            "above the airport, else return-to-home; rth = always return-to-home")
    takeoff_climb_m: float = Field(
        3.0, ge=1, le=50, description="MAVLink NAV_TAKEOFF climb when the first waypoint is not "
                                      "right above the airport")
    airport_tolerance_m: float = Field(
        1.0, gt=0, le=10, description="horizontal distance within which a waypoint counts as "
                                      "'at the airport' (take-off / landing point)")
    rc_lost_action: Literal["goBack", "landing", "hover"] = Field(
        "goBack", description="DJI executeRCLostAction when the RC link is lost")
    wpml_version: str = Field("1.0.6", pattern=r"^1\.0\.\d+$", description="DJI WPML version")
    dji_drone_enum: int = Field(89, ge=0, description="DJI droneEnumValue (89 M350 RTK, 60 M300 "
                                                      "RTK, 67 M30, 77 M3E/M3T/M3M, 91 M3D)")
    dji_drone_sub_enum: int = Field(0, ge=0, description="DJI droneSubEnumValue (M30/M3x series)")
    dji_payload_enum: int = Field(
        65534, ge=0, description="DJI payloadEnumValue (50 Zenmuse P1, 53 M30T, 66 M3E, 88 M4E "
                                 "camera; 65534 third-party PSDK payload); export checks the "
                                 "camera section is this payload's camera")
    dji_payload_position: int = Field(0, ge=0, le=2, description="DJI payloadPositionIndex")
    dji_max_waypoints: int = Field(
        65535, ge=2, le=65535, description="waypoints per DJI KMZ (WPML / Waypoint V2: 65535; "
                                           "set 99 for older apps); a longer sortie is refused")
    litchi_max_waypoints: int = Field(
        99, ge=2, le=10000, description="waypoints per Litchi CSV (DJI SDK missions: 99; Litchi "
                                        ">= 4.24 chains 99-point blocks up to 10000)")
    mavlink_max_waypoints: int = Field(
        1000, ge=2, le=100000, description="waypoints per .plan / WPL file (autopilot storage)")
    dji_min_spacing_m: float = Field(
        0.5, ge=0, description="closest allowed distance between consecutive DJI waypoints "
                               "(DJI SDK: 0.5 m); closer ones are merged into one waypoint")
    litchi_min_spacing_m: float = Field(
        0.6, ge=0, description="closest allowed distance between consecutive Litchi waypoints "
                               "(Litchi: 0.6 m); closer ones are merged into one waypoint")
    mavlink_min_spacing_m: float = Field(
        0.0, ge=0, description="closest allowed distance between consecutive MAVLink waypoints")
    geofence_margin_m: float = Field(
        10.0, ge=0, le=1000, description="QGC geofence: the site's bounding box (every waypoint "
                                         "and airport) grown by this margin")
    mavlink_firmware: Literal["px4", "ardupilot"] = Field(
        "px4", description="firmwareType written into the QGroundControl .plan")
