"""Cameras of the DJI payloads a mission may declare, so the planning camera can be checked.

The KMZ declares a payload (``export.dji_payload_enum``); the photos the pilot gets are that
payload's. Planning with another camera gives another GSD than planned, so export refuses a
``camera`` section that is not the declared payload's (sensor pixels, sensor size, a lens the
payload has). Enum values: DJI Cloud API "product support" enum table (payload domain 1);
camera data: DJI's published specifications (wide / main camera of each payload).
``PSDK`` (65534) is a third-party payload (e.g. a full-frame camera on a gimbal port): any
camera passes, and the flight card says which camera was planned.
"""

from __future__ import annotations

from dataclasses import dataclass

from skyplan.config import SkyplanConfig
from skyplan.errors import ConfigError

PSDK = 65534


@dataclass(frozen=True)
class PayloadCamera:
    name: str
    width_px: int
    height_px: int
    sensor_width_mm: float
    sensor_height_mm: float
    focal_mm: tuple[float, ...]  # the lenses the payload takes (one for fixed-lens cameras)


PAYLOADS: dict[int, PayloadCamera] = {
    50: PayloadCamera("Zenmuse P1", 8192, 5460, 35.9, 24.0, (24.0, 35.0, 50.0)),
    53: PayloadCamera("M30T wide camera", 4000, 3000, 6.4, 4.8, (4.5,)),
    52: PayloadCamera("M30 wide camera", 4000, 3000, 6.4, 4.8, (4.5,)),
    66: PayloadCamera("Mavic 3E wide camera", 5280, 3956, 17.3, 13.0, (12.29,)),
    88: PayloadCamera("Matrice 4E wide camera", 5280, 3956, 17.3, 13.0, (12.29,)),
}
SIZE_TOL_MM = 0.2
FOCAL_TOL_MM = 0.1


def check_payload(cfg: SkyplanConfig) -> None:
    """Refuse (ConfigError) a planning camera that is not the declared DJI payload's camera."""
    enum = cfg.export.dji_payload_enum
    if enum == PSDK:
        return
    pc = PAYLOADS.get(enum)
    if pc is None:
        raise ConfigError(f"payloadEnumValue {enum} is not a payload skyplan knows the camera of",
                          "export.dji_payload_enum",
                          f"use a rig preset, one of {sorted(PAYLOADS)} or {PSDK} (third-party "
                          "payload)")
    c = cfg.camera
    bad = []
    if (c.width_px, c.height_px) != (pc.width_px, pc.height_px):
        bad.append(f"{c.width_px}x{c.height_px} px, not {pc.width_px}x{pc.height_px}")
    if (abs(c.sensor_width_mm - pc.sensor_width_mm) > SIZE_TOL_MM
            or abs(c.sensor_height_mm - pc.sensor_height_mm) > SIZE_TOL_MM):
        bad.append(f"sensor {c.sensor_width_mm}x{c.sensor_height_mm} mm, not "
                   f"{pc.sensor_width_mm}x{pc.sensor_height_mm}")
    if min(abs(c.focal_mm - f) for f in pc.focal_mm) > FOCAL_TOL_MM:
        bad.append(f"focal {c.focal_mm:g} mm, not one of {list(pc.focal_mm)}")
    if bad:
        raise ConfigError(f"the planning camera '{c.name}' is not the declared payload "
                          f"{pc.name} (payloadEnumValue {enum}): {'; '.join(bad)}", "camera",
                          "choose the rig preset of your drone (rig: NAME) so camera and "
                          "payload match, or set export.dji_payload_enum "
                          f"{PSDK} for a third-party camera")
