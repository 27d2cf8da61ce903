"""Config of `skyplan capture`: the simulated photo camera."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class CaptureConfig(Section):
    """Rendering settings of the simulated camera (geometry comes from `camera`)."""

    scale: float = Field(
        0.125, gt=0, le=1,
        description="render at this fraction of the camera's pixel counts (FOV unchanged, "
                    "GSD per rendered pixel = full-size GSD / scale)")
    jpeg_quality: int = Field(92, ge=50, le=100, description="JPEG quality")
    supersample: int = Field(
        1, ge=1, le=4, description="rays per pixel side (1 = one ray; 2 = 2x2 box filter)")
    sun_azimuth_deg: float = Field(135.0, ge=0, lt=360, description="sun heading (0 = north)")
    sun_elevation_deg: float = Field(50.0, gt=0, le=90, description="sun height above horizon")
    ambient: float = Field(0.35, ge=0, le=1, description="ambient share of the lighting")
    sky_rgb: tuple[float, float, float] = Field(
        (0.62, 0.74, 0.90), description="colour where a ray hits nothing (0..1)")
    make: str = Field("skyplan", description="EXIF Make")
    start_time_utc: str = Field(
        "2026-01-01T10:00:00", description="EXIF DateTime of the first photo (UTC); each "
                                           "photo adds drone.capture_s")
