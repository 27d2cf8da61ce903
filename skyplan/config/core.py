"""Core config sections shared by every step: camera, scanner rig, drone, fleet, planning, geo."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from skyplan.config.base import Section


class CameraConfig(Section):
    """The photo camera on the gimbal (default: Sony 60 MP full frame, 35 mm lens, as the paper)."""

    name: str = Field("sony-a7r-iv-35mm", description="free-form camera name")
    width_px: int = Field(9504, gt=0, description="image width in pixels")
    height_px: int = Field(6336, gt=0, description="image height in pixels")
    focal_mm: float = Field(35.0, gt=0, description="lens focal length in mm")
    sensor_width_mm: float = Field(35.7, gt=0, description="sensor width in mm")
    sensor_height_mm: float = Field(23.8, gt=0, description="sensor height in mm")

    @property
    def pixel_pitch_m(self) -> float:
        """Size of one pixel on the sensor, in metres (horizontal)."""
        return self.sensor_width_mm / self.width_px * 1e-3

    @property
    def fx_px(self) -> float:
        return self.focal_mm / self.sensor_width_mm * self.width_px

    @property
    def fy_px(self) -> float:
        return self.focal_mm / self.sensor_height_mm * self.height_px

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan(self.sensor_width_mm / (2.0 * self.focal_mm))

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan(self.sensor_height_mm / (2.0 * self.focal_mm))

    def distance_for_gsd(self, gsd_m: float) -> float:
        """Stand-off distance d = GSD * f / pixel pitch."""
        return gsd_m * self.focal_mm * 1e-3 / self.pixel_pitch_m

    def gsd_at(self, distance_m: float) -> float:
        """Ground sampling distance at a given distance: GSD = d * pixel pitch / f."""
        return distance_m * self.pixel_pitch_m / (self.focal_mm * 1e-3)

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """Image footprint (width, height) on a fronto-parallel plane at ``distance_m``."""
        f = self.focal_mm
        return (distance_m * self.sensor_width_mm / f, distance_m * self.sensor_height_mm / f)


class ScannerConfig(Section):
    """The spherical depth scanner: four binocular pairs of wide-angle cameras (paper §3.1)."""

    pairs: int = Field(4, ge=1, le=8, description="number of binocular pairs around the drone")
    fisheye_fov_deg: float = Field(220.0, gt=0, le=270, description="field of view of each lens")
    baseline_m: float = Field(0.12, gt=0, le=2.0, description="stereo baseline of each pair")
    fisheye_image_px: int = Field(
        2160, ge=64, le=16384,
        description="pixels across each fisheye image circle (paper: 4K lenses); sets the stereo "
        "focal length f = fisheye_image_px / fov (equidistant model) of the noise model",
    )
    face_resolution_px: int = Field(
        128, ge=16, le=2048, description="pixels per side of each virtual pinhole depth face"
    )
    min_range_m: float = Field(0.5, ge=0, description="closest measurable depth")
    best_range_m: float = Field(6.0, gt=0, description="far end of the best sensing range")
    max_range_m: float = Field(
        15.0, gt=0, description="farthest depth kept (noise grows as z^2 beyond the best range)"
    )
    disparity_sigma_px: float = Field(
        0.15, ge=0, description="stereo matching noise in pixels; sigma_z = z^2 / (f b) * this"
    )
    dropout: float = Field(
        0.02, ge=0, lt=1, description="depth: model — fraction of pixels with no depth"
    )
    depth: Literal["model", "stereo"] = Field(
        "model", description="how depth is simulated: 'model' = true depth + the stereo noise "
        "model; 'stereo' = each binocular pair rendered (textured) and matched with OpenCV "
        "semi-global block matching, left-right checked",
    )
    stereo_match_px: int | None = Field(
        None, ge=32, le=4096, description="depth: stereo — pixels across each 90-degree face "
        "the pair is rendered and matched at (a multiple of face_resolution_px is used); "
        "default: twice the stereo focal length, the physical cameras' resolution",
    )
    stereo_block_px: int = Field(
        5, ge=3, le=15, description="depth: stereo — matching block size (odd)"
    )

    @property
    def stereo_focal_px(self) -> float:
        """Focal length in pixels of the physical fisheye stereo cameras (equidistant model)."""
        return self.fisheye_image_px / math.radians(self.fisheye_fov_deg)

    @model_validator(mode="after")
    def _ranges(self) -> ScannerConfig:
        if not self.min_range_m < self.best_range_m <= self.max_range_m:
            raise ValueError("need min_range_m < best_range_m <= max_range_m")
        return self


class DroneConfig(Section):
    """One drone type (paper §5: 50 min endurance at 5 m/s, i.e. 15 km per flight)."""

    model: str = Field("generic-quad", description="free-form model name")
    endurance_s: float = Field(3000.0, gt=0, description="nominal endurance E on a full battery")
    speed_mps: float = Field(5.0, gt=0, le=30, description="cruise speed")
    reserve_frac: float = Field(
        0.15, ge=0, lt=1, description="battery fraction kept in reserve on every sortie"
    )
    max_altitude_m: float = Field(120.0, gt=0, description="highest allowed altitude above origin")
    min_altitude_m: float = Field(1.5, ge=0, description="lowest allowed altitude above origin")
    safety_distance_m: float = Field(
        1.5, gt=0, description="minimum clearance from occupied and unknown space"
    )
    takeoff_landing_s: float = Field(60.0, ge=0, description="time for one take-off plus landing")
    capture_s: float = Field(2.0, ge=0, description="hover time per photo")
    yaw_rate_dps: float = Field(60.0, gt=0, description="heading change rate")
    gimbal_rate_dps: float = Field(90.0, gt=0, description="gimbal pitch rate")
    gimbal_pitch_min_deg: float = Field(-90.0, ge=-120, le=0, description="lowest gimbal pitch")
    gimbal_pitch_max_deg: float = Field(30.0, ge=0, le=90, description="highest gimbal pitch")

    @model_validator(mode="after")
    def _altitudes(self) -> DroneConfig:
        if self.min_altitude_m >= self.max_altitude_m:
            raise ValueError("min_altitude_m must be below max_altitude_m")
        return self

    @property
    def usable_s(self) -> float:
        """Flight time available per sortie on a full battery (endurance minus reserve)."""
        return self.endurance_s * (1.0 - self.reserve_frac)


class FleetDrone(Section):
    """One drone of the fleet, with its airport and current battery state."""

    id: str = Field(..., min_length=1, description="drone name, used in file names")
    airport: tuple[float, float, float] = Field(..., description="airport position, local ENU m")
    endurance_s: float | None = Field(
        None, gt=0, description="current endurance e_u; default: the drone type's nominal"
    )
    nominal_endurance_s: float | None = Field(
        None, gt=0, description="nominal endurance E of this drone; default: drone.endurance_s"
    )
    speed_mps: float | None = Field(None, gt=0, description="cruise speed; default: drone's")


class FleetConfig(Section):
    """The drones available for a mission."""

    drones: list[FleetDrone] = Field(
        default_factory=lambda: [
            FleetDrone(id="A", airport=(-25.0, -25.0, 0.0)),
            FleetDrone(id="B", airport=(25.0, -25.0, 0.0)),
        ]
    )

    @model_validator(mode="after")
    def _unique(self) -> FleetConfig:
        ids = [d.id for d in self.drones]
        if len(set(ids)) != len(ids):
            raise ValueError(f"drone ids must be unique, got {ids}")
        return self


class PlanningConfig(Section):
    """What the model must achieve: resolution, overlaps, map resolution."""

    gsd_m: float = Field(0.001, gt=0, description="target ground sampling distance")
    gsd_max_factor: float = Field(1.5, ge=1, description="a view counts if GSD <= this x target")
    overlap_front: float = Field(0.8, gt=0, lt=1, description="forward overlap between photos")
    overlap_side: float = Field(0.7, gt=0, lt=1, description="side overlap between photos")
    voxel_size_m: float = Field(0.1, gt=0, le=5, description="TSDF voxel size")
    truncation_voxels: float = Field(4.0, gt=1, description="TSDF truncation in voxel sizes")
    occupancy_voxel_m: float = Field(0.25, gt=0, le=10, description="planning grid resolution")
    min_views: int = Field(3, ge=1, description="views each surface sample needs (k)")
    incidence_max_deg: float = Field(60.0, gt=0, lt=90, description="max angle to surface normal")
    method: Literal["tangent", "normal"] = Field(
        "tangent", description="shooting direction: paper's tangent circle or TSDF normal"
    )


class GeoConfig(Section):
    """Geodetic origin of the local ENU frame."""

    lat_deg: float = Field(22.5431, ge=-90, le=90, description="origin latitude (WGS84)")
    lon_deg: float = Field(114.0579, ge=-180, le=180, description="origin longitude (WGS84)")
    height_m: float = Field(0.0, description="origin height")
    height_ref: Literal["ellipsoid", "amsl"] = Field("ellipsoid", description="what height_m is")
