"""Route safety: the independent check of a flight plan against the voxel map, and the
planner's safe-space roadmap and take-off check that the check agrees with.

:func:`check_routes` returns every violation, each a ``kind``:

- ``nan``: every number of a sortie is finite;
- ``endpoint``: every sortie starts and ends at its drone's airport; known drone ids;
- ``clearance``: every segment (densely sampled, not only its ends) keeps the safety distance
  from occupied and unknown space. The take-off column (a vertical segment above the airport) is
  exempt from the clearance to the ground only: below ``safety + voxel`` above the airport it
  must run through FREE voxels within the safety distance sideways (and above), higher up it is
  checked like any segment;
- ``altitude``: waypoints within [min_altitude, max_altitude] (the airport and its take-off
  column excepted from the minimum); ``gimbal``: pitch within the gimbal limits;
- ``battery``: each sortie's flight time, recomputed from its waypoints, fits the battery
  minus reserve and matches the declared duration;
- ``coverage``: every viewpoint of the assignment visited exactly once, no unknown ids.

:func:`violation_summary` is the one way a verdict is told in one line.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.roadmap import EdgeTests
from skyplan.formats.routes import Routes, Sortie
from skyplan.formats.voxels import FREE, VoxelMap
from skyplan.geometry.flight import (
    DroneSpec,
    climb_height,
    ground_zone_m,
    resolve_fleet,
    sortie_time,
)
from skyplan.geometry.paths import FreeSpace

POS_TOL = 2e-3  # m: positions are stored to 0.1 mm
CLEAR_TOL = 1e-3  # m: clearance tolerance for that rounding (planned clearance ≥ safety exactly)
PLAN_MARGIN_M = 0.0  # planning clearance margin over the safety distance (validate has 1 mm)


def violation_summary(viol: list) -> str:
    """"N violation(s); first: KIND drone D sortie S: DETAIL" — the one way a verdict is told."""
    first = viol[0] if viol and isinstance(viol[0], dict) else {}
    text = f"{len(viol)} violation(s)"
    if first:
        text += (f"; first: {first.get('kind')} drone {first.get('drone')} sortie "
                 f"{first.get('sortie')}: {first.get('detail')}")
    return text


def _viol(kind: str, drone, sortie, detail: str, waypoint=None, segment=None) -> dict:
    v = {"kind": kind, "drone": drone, "sortie": sortie}
    if segment is not None:
        v["segment"] = int(segment)
    else:
        v["waypoint"] = None if waypoint is None else int(waypoint)
    v["detail"] = detail
    return v


def column_ok(vm: VoxelMap, airport: np.ndarray, z_top: float, safety: float,
              ground_zone: float, step: float) -> tuple[bool, str]:
    """Take-off column check from the airport up to ``z_top`` (see module docstring)."""
    a = np.asarray(airport, float)
    zg = a[2] + ground_zone
    v = vm.voxel_size
    # the fused ground is occupied in its own voxel and fuse stops carving about a voxel
    # before each surface, so the column is required free from two voxels above the pad
    lo = np.array([a[0] - safety, a[1] - safety, a[2] + 2 * v])
    hi = np.array([a[0] + safety, a[1] + safety, min(zg, z_top) + safety])
    st = vm.box_states(lo, hi)
    if st.size and np.any(st != FREE):
        return False, (f"take-off column at ({a[0]:.2f}, {a[1]:.2f}) is not free within "
                       f"{safety} m below {min(zg, z_top) + safety - a[2]:.2f} m above the airport")
    if z_top > zg:
        c = float(vm.segment_clearance(np.array([[a[0], a[1], zg]]),
                                       np.array([[a[0], a[1], z_top]]), step)[0])
        if c < safety - CLEAR_TOL:
            return False, f"take-off column clearance {c:.3f} m < {safety} m"
    return True, ""


def check_routes(routes: Routes, vm: VoxelMap, cfg: SkyplanConfig,
                 viewpoint_ids=None) -> list[dict]:
    """All violations of ``routes`` (empty list when safe). ``viewpoint_ids``: ids that must each
    be visited exactly once (None: only duplicates are checked)."""
    step = cfg.routing.check_step_m or 0.25 * vm.voxel_size
    specs = {s.id: s for s in resolve_fleet(cfg, max(1, len(routes.drones)))}
    out: list[dict] = []
    seen: Counter = Counter()
    where: dict[int, tuple[str, int, int]] = {}
    for d in routes.drones:
        spec = specs.get(d.id)
        if spec is None:
            out.append(_viol("endpoint", d.id, None, f"drone {d.id} is not in the fleet"))
            continue
        ap = np.asarray(d.airport, float)
        if not np.all(np.isfinite(ap)):
            out.append(_viol("nan", d.id, None, "airport is not finite"))
            continue
        if np.linalg.norm(ap - spec.airport) > POS_TOL:
            out.append(_viol("endpoint", d.id, None,
                             f"airport {ap.tolist()} differs from the fleet's "
                             f"{spec.airport.tolist()}"))
        for k, s in enumerate(d.sorties):
            viol, complete = sortie_violations(s, d.id, k, ap, spec, vm, cfg, step,
                                               k > 0 or d.initial_swap)
            out += viol
            if not complete:
                continue
            for i, w in enumerate(s.waypoints):
                if w.viewpoint_id is not None:
                    seen[w.viewpoint_id] += 1
                    where.setdefault(w.viewpoint_id, (d.id, k, i))
    return out + coverage_violations(seen, where, viewpoint_ids)


def sortie_violations(s: Sortie, drone: str, k: int, ap: np.ndarray, spec: DroneSpec,
                      vm: VoxelMap, cfg: SkyplanConfig, step: float, full_battery: bool
                      ) -> tuple[list[dict], bool]:
    """Violations of sortie ``k`` of ``drone``, and whether it was checked to the end (a
    sortie with a non-finite number or under two waypoints is not)."""
    dc = cfg.drone
    safety = dc.safety_distance_m
    wps = s.waypoints
    P = np.array([w.position for w in wps], float).reshape(-1, 3)
    yaw = np.array([w.yaw_deg for w in wps], float)
    pitch = np.array([w.pitch_deg for w in wps], float)
    bad = ~(np.isfinite(P).all(axis=1) & np.isfinite(yaw) & np.isfinite(pitch))
    if bad.any() or not (np.isfinite(s.length_m) and np.isfinite(s.duration_s)):
        i = int(np.nonzero(bad)[0][0]) if bad.any() else None
        return [_viol("nan", drone, k, "non-finite number in sortie", waypoint=i)], False
    if len(P) < 2:
        return [_viol("endpoint", drone, k, "sortie has fewer than 2 waypoints")], False
    out = []
    for i in (0, len(P) - 1):
        if np.linalg.norm(P[i] - ap) > POS_TOL:
            out.append(_viol("endpoint", drone, k, f"waypoint {i} at {P[i].tolist()} is "
                             "not the airport; sorties start and end there", waypoint=i))
    at_ap = np.linalg.norm(P[:, :2] - ap[:2], axis=1) <= POS_TOL
    in_col = at_ap & (P[:, 2] >= ap[2] - POS_TOL)
    # segments
    a, b = P[:-1], P[1:]
    col_seg = in_col[:-1] & in_col[1:]
    other = np.nonzero(~col_seg)[0]
    if len(other):
        cl = vm.segment_clearance(a[other], b[other], step)
        for j in np.nonzero(cl < safety - CLEAR_TOL)[0]:
            out.append(_viol("clearance", drone, k, f"segment clearance {cl[j]:.3f} m < "
                             f"safety {safety} m", segment=other[j]))
    gz = ground_zone_m(dc, vm.voxel_size)
    for j in np.nonzero(col_seg)[0]:
        ok, why = column_ok(vm, ap, float(max(a[j, 2], b[j, 2])), safety, gz, step)
        if not ok:
            out.append(_viol("clearance", drone, k, why, segment=j))
    # altitudes and gimbal
    z = P[:, 2]
    low = (z < dc.min_altitude_m - 1e-6) & ~in_col
    high = z > dc.max_altitude_m + 1e-6
    for i in np.nonzero(low | high)[0]:
        out.append(_viol("altitude", drone, k, f"altitude {z[i]:.2f} m outside "
                         f"[{dc.min_altitude_m}, {dc.max_altitude_m}]", waypoint=i))
    gb = (pitch < dc.gimbal_pitch_min_deg - 1e-6) | (pitch > dc.gimbal_pitch_max_deg + 1e-6)
    for i in np.nonzero(gb)[0]:
        out.append(_viol("gimbal", drone, k, f"pitch {pitch[i]:.1f}° outside the gimbal "
                         "limits", waypoint=i))
    # battery
    photos = [w.viewpoint_id for w in wps if w.viewpoint_id is not None]
    length, dur = sortie_time(P, yaw, pitch, len(photos), spec.speed_mps, dc)
    budget = spec.budget_full_s if full_battery else spec.budget_first_s
    if dur > budget + 1e-6:
        out.append(_viol("battery", drone, k, f"flight time {dur:.1f} s exceeds the "
                         f"battery minus reserve ({budget:.1f} s)"))
    if abs(dur - s.duration_s) > 0.5 or abs(length - s.length_m) > 0.05:
        out.append(_viol("battery", drone, k, f"declared {s.duration_s:.1f} s / "
                         f"{s.length_m:.1f} m, recomputed {dur:.1f} s / {length:.1f} m"))
    return out, True


def coverage_violations(seen: Counter, where: dict[int, tuple[str, int, int]],
                        viewpoint_ids=None) -> list[dict]:
    """Viewpoints visited more than once, never, or not in ``viewpoint_ids`` (when given);
    ``seen``: visits per viewpoint id, ``where``: its first (drone, sortie, waypoint)."""
    out = []
    for vid, c in sorted(seen.items()):
        if c > 1:
            dr, k, i = where[vid]
            out.append(_viol("coverage", dr, k, f"viewpoint {vid} visited {c} times",
                             waypoint=i))
    if viewpoint_ids is not None:
        want = {int(i) for i in viewpoint_ids}
        for vid in sorted(want - set(seen)):
            out.append(_viol("coverage", None, None, f"viewpoint {vid} is never visited"))
        for vid in sorted(set(seen) - want):
            dr, k, i = where[vid]
            out.append(_viol("coverage", dr, k, f"viewpoint {vid} is not in the assignment",
                             waypoint=i))
    return out


def checked_counts(routes: Routes) -> dict:
    n_wp = sum(len(s.waypoints) for d in routes.drones for s in d.sorties)
    n_seg = sum(max(0, len(s.waypoints) - 1) for d in routes.drones for s in d.sorties)
    n_vp = sum(1 for d in routes.drones for s in d.sorties for w in s.waypoints
               if w.viewpoint_id is not None)
    return {"drones": len(routes.drones), "sorties": sum(len(d.sorties) for d in routes.drones),
            "waypoints": n_wp, "segments": n_seg, "viewpoints": n_vp}


def make_freespace(vm: VoxelMap, cfg: SkyplanConfig, reuse: EdgeTests | None = None
                   ) -> FreeSpace:
    dc, rc = cfg.drone, cfg.routing
    return FreeSpace(vm, dc.safety_distance_m + PLAN_MARGIN_M, dc.min_altitude_m,
                     dc.max_altitude_m, rc.path_stride_voxels, rc.path_max_nodes,
                     rc.check_step_m, reuse)


def check_airport(spec: DroneSpec, vm: VoxelMap, cfg: SkyplanConfig, fs: FreeSpace) -> float:
    """Height of the take-off column; raises when the airport or its column is not safe."""
    h = climb_height(spec.airport, cfg, vm.voxel_size)
    a = spec.airport
    ok, why = column_ok(vm, a, a[2] + h, fs.safety, ground_zone_m(cfg.drone, vm.voxel_size),
                        fs.step)
    if not ok or not fs.point_ok(a + [0.0, 0.0, h])[0]:
        raise InputError(f"airport of drone {spec.id} at ({a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f}) is "
                         f"inside an obstacle or unknown space ({why or 'column top not safe'})",
                         "config: fleet.drones", "move the airport to open, scanned ground")
    return h
