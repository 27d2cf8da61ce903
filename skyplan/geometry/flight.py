"""Drone flight model shared by assign, route and validate: fleet resolution, battery budgets,
flight time of a waypoint sequence, the take-off column above an airport.

Time model of one sortie: ``takeoff_landing_s`` + path length / speed + ``capture_s`` per
photo waypoint + for every pair of consecutive waypoints the turning time
``max(|Δheading| / yaw_rate, |Δpitch| / gimbal_rate)`` (hovering; not overlapped with travel).
Budget of a sortie: ``E·(1 − reserve_frac)`` on a full battery; the first sortie of a drone
flies on its current charge, ``e_u − reserve_frac·E`` (unless the plan swaps first).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.config.core import DroneConfig
from skyplan.errors import ConfigError, InputError
from skyplan.geometry.angles import angle_diff_deg


@dataclass
class DroneSpec:
    """One drone as planned: airport, nominal endurance E, current endurance e_u, speed."""

    id: str
    airport: np.ndarray
    nominal_s: float
    current_s: float
    speed_mps: float
    reserve_frac: float

    @property
    def budget_full_s(self) -> float:
        return self.nominal_s * (1.0 - self.reserve_frac)

    @property
    def budget_first_s(self) -> float:
        return self.current_s - self.reserve_frac * self.nominal_s

    def as_dict(self) -> dict:
        return {"id": self.id, "airport": [float(x) for x in self.airport],
                "nominal_endurance_s": self.nominal_s, "endurance_s": self.current_s,
                "speed_mps": self.speed_mps}


def resolve_fleet(cfg: SkyplanConfig, n: int | None = None) -> list[DroneSpec]:
    """The drones of a plan: the first ``n`` of ``cfg.fleet`` or, for ``n`` larger than the fleet,
    the fleet pattern repeated: clone k ≥ 2 of drone ``A`` is ``A-k`` with A's airport, endurance
    and speed. ``n=None``: the whole fleet."""
    base = cfg.fleet.drones
    if n is None:
        n = len(base)
    if n <= 0:
        raise InputError(f"--drones {n}: a plan needs at least one drone", "assign",
                         "pass --drones 1 or more")
    if not base:
        raise ConfigError("fleet.drones is empty", "config: fleet.drones", "add a drone")
    out = []
    for k in range(n):
        d = base[k % len(base)]
        rep = k // len(base)
        did = d.id if rep == 0 else f"{d.id}-{rep + 1}"
        nominal = d.nominal_endurance_s or cfg.drone.endurance_s
        current = d.endurance_s or nominal
        spec = DroneSpec(id=did, airport=np.asarray(d.airport, float), nominal_s=nominal,
                         current_s=min(current, nominal), speed_mps=d.speed_mps or
                         cfg.drone.speed_mps, reserve_frac=cfg.drone.reserve_frac)
        if spec.budget_full_s <= cfg.drone.takeoff_landing_s:
            raise ConfigError(f"drone {did}: usable endurance {spec.budget_full_s:.0f} s does not "
                              f"exceed take-off/landing time {cfg.drone.takeoff_landing_s:.0f} s",
                              "config: fleet/drone", "raise endurance or lower reserve_frac")
        if spec.budget_first_s <= 0:
            raise ConfigError(f"drone {did}: current endurance {spec.current_s:.0f} s is not above "
                              f"the reserve {spec.reserve_frac * spec.nominal_s:.0f} s",
                              "config: fleet.drones", "charge the battery or lower reserve_frac")
        out.append(spec)
    return out


def turn_time(yaw_a, pitch_a, yaw_b, pitch_b, drone: DroneConfig) -> np.ndarray:
    """Hover time to turn from (yaw_a, pitch_a) to (yaw_b, pitch_b), element-wise (s)."""
    dy = np.abs(angle_diff_deg(np.asarray(yaw_b, float), np.asarray(yaw_a, float)))
    dp = np.abs(np.asarray(pitch_b, float) - np.asarray(pitch_a, float))
    return np.maximum(dy / drone.yaw_rate_dps, dp / drone.gimbal_rate_dps)


def sortie_time(positions: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, n_photos: int,
                speed_mps: float, drone: DroneConfig) -> tuple[float, float]:
    """(length m, duration s) of one sortie's waypoint sequence under the time model above."""
    p = np.asarray(positions, float)
    length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
    turns = float(turn_time(yaw[:-1], pitch[:-1], yaw[1:], pitch[1:], drone).sum()) \
        if len(p) > 1 else 0.0
    return length, drone.takeoff_landing_s + length / speed_mps + drone.capture_s * n_photos + turns


def ground_zone_m(drone: DroneConfig, voxel_size: float) -> float:
    """Height above the airport within which the take-off column is exempt from the clearance
    to the ground (only): safety distance plus three voxels — the fused ground's own voxel,
    the voxel fuse leaves uncarved before a surface, and the ESDF's half-voxel rounding."""
    return drone.safety_distance_m + 3 * voxel_size


def climb_height(airport: np.ndarray, cfg: SkyplanConfig, voxel_size: float) -> float:
    """Height of the top of the take-off column above the airport."""
    za = float(airport[2])
    return max(cfg.routing.takeoff_height_m, ground_zone_m(cfg.drone, voxel_size),
               cfg.drone.min_altitude_m - za)
